"""The end-of-flight choices that do not depend on a pilot: RC_CHANNELS in the telemetry state, and the
preflight warning when the configuration may ask for LOITER (which follows the throttle stick) while the
autopilot's RC input shows no throttle held mid-stick."""

from __future__ import annotations

import pytest

from supervisor.config import validate
from supervisor.flight.preflight import THROTTLE_HOLD_MIN_PWM, check_sticks
from supervisor.link import mavlink2
from supervisor.telemetry import Telemetry


def _rc(chancount: int, throttle_pwm: int):
    msg = mavlink2.MAVLink_rc_channels_message(1000, chancount, 1500, 1500, throttle_pwm, 1500, *([0] * 14), 255)
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(codec))[0]


def _sticks_warning(flight: dict, rc=None) -> str:
    """Preflight's LOITER check for this flight configuration and RC_CHANNELS ('' = no warning)."""
    telemetry = Telemetry()
    if rc is not None:
        assert telemetry.update(rc, 5.0)
    return check_sticks(validate({"flight": flight}).settings.flight, telemetry)


def test_rc_channels_are_kept_from_the_autopilot_only():
    t = Telemetry()
    assert t.update(_rc(16, 1000), 3.0)
    assert (t.rc_chancount, t.rc_throttle_pwm, t.rc_rx) == (16, 1000, 3.0)
    codec = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)  # a GCS's own RC_CHANNELS: not the vehicle's
    gcs = mavlink2.MAVLink(None).parse_buffer(
        mavlink2.MAVLink_rc_channels_message(1, 8, *([1500] * 18), 255).pack(codec))[0]
    assert not t.update(gcs, 4.0) and t.rc_throttle_pwm == 1000


@pytest.mark.parametrize("flight, rc, said", [
    ({"end_action": "loiter"}, None, "no RC_CHANNELS from the autopilot"),
    ({"end_action": "loiter"}, _rc(0, 0), "no RC receiver (chancount 0)"),
    ({"end_action": "loiter"}, _rc(16, 1000), "RC3 (throttle) reads 1000 µs, below the mid-stick deadband"),
    ({"abort_mode": "loiter", "on_link_return": "loiter"}, _rc(16, THROTTLE_HOLD_MIN_PWM - 1), "below the"),
])  # fmt: skip
def test_loiter_without_a_throttle_held_mid_is_warned(flight, rc, said):
    warning = _sticks_warning(flight, rc)
    assert warning.startswith("preflight warning: flight."), warning
    assert said in warning and "descends at PILOT_SPEED_DN" in warning
    assert all(f"flight.{k}" in warning for k in flight)


@pytest.mark.parametrize("flight, rc", [
    ({}, None),  # the defaults (hold, brake) need no sticks
    ({"end_action": "brake", "on_corridor_breach": "brake"}, _rc(0, 0)),
    ({"end_action": "loiter"}, _rc(16, 1500)),  # a pilot holds the throttle mid
    ({"end_action": "loiter"}, _rc(16, THROTTLE_HOLD_MIN_PWM)),
])  # fmt: skip
def test_no_warning_without_loiter_or_with_the_throttle_mid(flight, rc):
    assert _sticks_warning(flight, rc) == ""
