"""The flight core's rooms on their own, without a daemon: the end mode, one setpoint step, the GUIDED-target
verdict. Each is a function of its inputs that returns its answer (no callbacks into an executor)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from mission.legs import plan_legs
from mission.yaml_format import loads_yaml
from supervisor.config import validate
from supervisor.flight.endings import end_mode
from supervisor.flight.setpoint import guard_limits, step
from supervisor.flight.stops import FlightStop, PilotOverride
from supervisor.flight.target_watch import TargetWatch
from supervisor.policy import ACTION_SIZE, Contract
from supervisor.telemetry import Telemetry
from supervisor.vehicle import SentSetpoint

SQUARE = """version: 1
items:
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: 10, east_m: 0, alt_m: 10}
"""
POSITION_TARGET = 0x0DF8  # position used, velocity, acceleration, yaw ignored


def test_the_end_mode_is_the_missions_ending_else_the_configured_one():
    assert end_mode(None, "brake") == "BRAKE"
    assert end_mode(loads_yaml(SQUARE), "hold") == "HOLD"
    assert end_mode(loads_yaml(SQUARE + "  - {type: land}\n"), "hold") == "LAND"
    assert end_mode(loads_yaml(SQUARE + "  - {type: rtl}\n"), "brake") == "RTL"
    assert end_mode(loads_yaml(SQUARE + "  - {type: loiter_unlim}\n"), "brake") == "HOLD"


class _Raises:
    def act(self, obs):
        raise RuntimeError("broken")


def _telemetry() -> Telemetry:
    t = Telemetry()
    t.position_ned_m = np.array([0.0, 0.0, -10.0])
    t.velocity_ned_mps, t.euler_rad, t.rates_body_radps = np.zeros(3), np.zeros(3), np.zeros(3)
    return t


def test_a_failing_policy_flies_the_plain_leg_target_and_says_so():
    contract = Contract()
    legs = plan_legs([[10.0, 0.0, -10.0]], start_ned_m=[0.0, 0.0, -10.0])
    limits = guard_limits(contract, validate({}).settings.flight, legs[0])
    before = np.full(ACTION_SIZE, 0.5)
    s = step(contract, _Raises(), _telemetry(), legs, legs[0], limits, None, 0.0, 0.0, before)
    assert np.allclose(s.setpoint_ned_m, legs[0].target_ned_m) and s.yaw_rad == 0.0
    assert s.events == ("policy failed (RuntimeError: broken): flying the plain leg target",)
    assert not s.guarded and not s.breach and s.inference_us is None
    assert np.all(s.previous_action == 0.0)  # the failed action is not what the next observation sees
    plain = step(contract, None, _telemetry(), legs, legs[0], limits, None, 0.0, None, before)
    assert plain.events == () and plain.observation is None and plain.previous_action is before


def test_the_target_watch_returns_its_verdict():
    t = Telemetry()
    sent = [SentSetpoint(number=1, boot_ms=1000, sent_s=0.0, north_m=1.0, east_m=2.0, down_m=-10.0,
                         processed_ms=1000)]
    watch = TargetWatch(t, SimpleNamespace(recent_setpoints=sent), setpoints_at_start=0, usable=True)
    t.target_type_mask, t.target_ned_m, t.target_boot_ms = POSITION_TARGET, np.array([1.0, 2.0, -10.0]), 1100
    assert watch.verdict("leg 1/4") is None and watch.synced == 1  # ours
    t.target_ned_m = np.array([5.0, 2.0, -10.0])  # someone else's, once ours was shown
    stop = watch.verdict("leg 1/4")
    assert isinstance(stop, PilotOverride) and stop.kind == "override" and "during leg 1/4" in stop.reason
    fresh = TargetWatch(t, SimpleNamespace(recent_setpoints=sent), setpoints_at_start=0, usable=True)
    t.target_boot_ms = 2600  # never ours, 1.6 autopilot seconds after the autopilot had our first
    stop = fresh.verdict("leg 1/4")
    assert isinstance(stop, FlightStop) and stop.kind == "not_followed"
    assert TargetWatch(t, SimpleNamespace(recent_setpoints=sent)).verdict("leg 1/4") is None  # check off
