"""NaN in the autopilot's telemetry, field by field, against the real `supervisor run` process and the scripted
autopilot peer (tests/unit/supervisor_peer.py) over loopback UDP (issue 17, defects 5 and 7).

Whatever field goes NaN, the daemon never sends a non-finite setpoint: an observation input falls back to the
plain leg target (named in the log), a yaw to hold falls back to a finite one, and a position that stays
unusable longer than the telemetry deadline is a lost position: commanding stops, the configured mode is asked
for once positions return, and nothing resumes by itself.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from supervisor.flightlog import read_log
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, square_mission_items, start_flight
from tests.integration.test_daemon_peer import config, fly, make_policy, mode_requests, setpoints_after, wait_for
from tests.unit.supervisor_peer import BRAKE, AutopilotPeer

TYPE_MASK_POSITION_YAW = 0x09F8
SQUARE = Path(__file__).resolve().parents[2] / "mission" / "examples" / "square.yaml"
GUIDED_MODE, BRAKE_MODE = 4, 17


class NanFieldRelay(UdpRelay):
    """Forwards the simulator's LOCAL_POSITION_NED and ATTITUDE to the daemon with the fields in ``nan``
    (changeable at any time) set to NaN, re-encoded as from the autopilot: a failing estimate."""

    nan: frozenset[str] = frozenset()

    def _rewrite(self, data, msgs, from_daemon):  # noqa: ANN001 - as UdpRelay._rewrite
        nan = self.nan
        if from_daemon or not nan:
            return data
        if not hasattr(self, "_encoder"):  # one encoder: its sequence numbers run on as the autopilot's do
            self._encoder = self._mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        out = b""
        for m in msgs:
            fields = [f for f in nan if hasattr(m, f)] if m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED") else []
            if fields and m.get_srcComponent() == 1:
                for f in fields:
                    setattr(m, f, math.nan)
                out += bytes(m.pack(self._encoder))
            else:
                out += bytes(m.get_msgbuf())
        return out


def _sim_non_finite(relay: UdpRelay) -> list:
    return [m for _, m in relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED")
            if not all(math.isfinite(v) for v in [m.x, m.y, m.z]
                       + ([m.yaw] if m.type_mask == TYPE_MASK_POSITION_YAW else []))]


def _non_finite_setpoints(peer: AutopilotPeer) -> list:
    """Every setpoint the peer received with a non-finite field the type_mask says is used."""
    bad = []
    for r in peer.of_type("SET_POSITION_TARGET_LOCAL_NED"):
        m = r.msg
        used = [m.x, m.y, m.z] + ([m.yaw] if m.type_mask == TYPE_MASK_POSITION_YAW else [])
        if not all(math.isfinite(v) for v in used):
            bad.append(m)
    return bad


@pytest.mark.parametrize("field", ["vx", "vy", "vz", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"])
def test_a_nan_observation_input_flies_the_plain_legs_naming_the_field_and_sends_only_finite_setpoints(
        tmp_path, field):
    """NaN from before the flight starts: every setpoint is the plain leg target with a finite position and
    yaw. A NaN yaw used to be taken as the yaw to hold and sent with every setpoint (ArduPilot and sim-bridge
    refuse a NaN target; the flight ended not_followed); the other fields were already fallbacks."""
    policy = make_policy(tmp_path / "p.npz")
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0, nan_fields={field}) as peer:
        with DaemonProc(config(peer, policy={"path": str(policy)}), workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st
            records = read_log(d.flight_logs()[0])
        message = "ATTITUDE" if field in ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed") \
            else "LOCAL_POSITION_NED"
        d.wait_line(f"non-finite observation input {message} {field}")
        d.wait_line("flying the plain leg target")
        sent = peer.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert sent and not _non_finite_setpoints(peer), _non_finite_setpoints(peer)[:3]
        assert all(r.msg.type_mask == TYPE_MASK_POSITION_YAW for r in sent)  # the yaw is held, not given up
        if field == "yaw":  # no finite yaw ever heard: the first leg's heading (north, give or take), said once
            said = [line for line in d.lines if "ATTITUDE yaw is nan as the legs begin: holding yaw" in line]
            assert len(said) == 1 and "rad, the heading of leg 1 (no finite yaw heard)" in said[0], said
            held = float(said[0].split("holding yaw ")[1].split(" rad")[0])
            assert abs(held) < 0.01 and all(abs(r.msg.yaw - held) < 1e-3 for r in sent), held
    targets = [(r["setpoint_ned_m"], r["target_ned_m"]) for r in records if r["kind"] == "setpoint"]
    assert targets and all(np.allclose(a, b) for a, b in targets)


def test_a_yaw_gone_nan_before_the_flight_holds_the_latest_finite_yaw(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0, yaw_rad=0.7) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            peer.nan_fields = {"yaw"}
            sent = peer.streamed.get(30, 0)
            wait_for(lambda: peer.streamed.get(30, 0) >= sent + 3, 2, "NaN-yaw ATTITUDEs out to the daemon")
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st
        d.wait_line("ATTITUDE yaw is nan as the legs begin: holding yaw 0.700 rad, the latest finite yaw")
        sent = peer.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert sent and all(abs(r.msg.yaw - 0.7) < 1e-6 for r in sent)


@pytest.mark.parametrize("field", ["x", "y", "z"])
def test_a_position_nan_for_longer_than_the_deadline_is_a_lost_position_and_nothing_resumes(tmp_path, field):
    """NaN positions for 3 s (deadline 1 s): the daemon used to send nothing, declare nothing, and fly on by
    itself when finite positions returned. Now: position_lost, BRAKE asked for once positions return, and no
    setpoint after the loss, before or after the return."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), speed_mps=3.0) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            wait_for(lambda: len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")) >= 3, 5, "setpoints")
            peer.nan_fields = {field}
            went = time.monotonic()
            st = d.wait_status(lambda s: s["state"] == "link_lost", 3, "the position declared lost")
            assert f"position lost: LOCAL_POSITION_NED with a non-finite position ({field})" in st["last_error"], st
            wait_for(lambda: time.monotonic() - went >= 3.0, 4, "3 s of NaN positions")
            assert setpoints_after(peer, went + 0.1) == 0
            peer.nan_fields = set()
            back = time.monotonic()
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 5, "the flight's end")
            assert st["last_outcome"] == "position_lost", st
            assert "link back, asked for BRAKE" in st["last_error"], st
            wait_for(lambda: peer.mode == BRAKE, 2, "BRAKE")
            wait_for(lambda: time.monotonic() - back >= 2.0, 3, "2 s of finite positions")
            assert setpoints_after(peer, went + 0.1) == 0  # no resume, ever
            assert st["state"] == "idle" and d.status()["state"] == "idle"
        assert mode_requests(peer)[-1] == BRAKE and mode_requests(peer).count(BRAKE) == 1
        assert not _non_finite_setpoints(peer)


def test_a_position_nan_shorter_than_the_deadline_is_ridden_out(tmp_path):
    """0.4 s of NaN positions (deadline 1 s): no setpoint from a NaN position, and the flight goes on."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=6.0), speed_mps=6.0) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            wait_for(lambda: len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")) >= 3, 5, "setpoints")
            peer.nan_fields = {"z"}
            went = time.monotonic()
            wait_for(lambda: time.monotonic() - went >= 0.4, 2, "0.4 s of NaN positions")
            peer.nan_fields = set()
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 30, "flight end")
            assert st["last_outcome"] == "completed", st
        assert not _non_finite_setpoints(peer)


def test_a_position_nan_before_the_flight_is_refused_at_preflight_naming_the_field(tmp_path):
    """NaN positions used to pass preflight as a fresh estimate and the legs were planned from NaN."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), nan_fields={"z"}) as peer:
        with DaemonProc(config(peer, flight={"preflight_timeout_s": 2.0}), args=["--no-policy"],
                        workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link_age_s"] is not None, 10, "the link")
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "preflight refusal")
        assert st["last_outcome"] == "preflight_failed", st
        assert ("position estimate (LOCAL_POSITION_NED and ATTITUDE) not available within 2.0 s: "
                "LOCAL_POSITION_NED comes with a non-finite position (z)") in st["last_error"], st
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED") and not mode_requests(peer)


def test_sim_bridge_a_yaw_nan_from_the_start_flies_the_square_with_a_finite_yaw(tmp_path):
    """The issue's flight, end to end: ATTITUDE yaw NaN from before the flight; sim-bridge refused every
    setpoint (yaw NaN) and the flight ended not_followed. Now it completes, every setpoint finite."""
    from tests.simproc import SimBridge

    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=51) as sim:
        with NanFieldRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            relay.nan = frozenset({"yaw"})
            cfg = {"link": {"url": relay.url_for_daemon},
                   "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 60, "the flight to end")
                assert st["last_outcome"] == "completed", st
            sent = relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED")
            assert len(sent) > 10 and not _sim_non_finite(relay), _sim_non_finite(relay)[:3]
    d.wait_line("ATTITUDE yaw is nan as the legs begin: holding yaw")


def test_sim_bridge_a_position_nan_for_3_s_is_a_lost_position_braked_when_it_returns_and_not_resumed(tmp_path):
    from tests.simproc import SimBridge

    with SimBridge(listen=["udpin", "tcp"], speedup=2.0, seed=52) as sim:
        with NanFieldRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            cfg = {"link": {"url": relay.url_for_daemon}, "flight": {"takeoff": True, "telemetry_timeout_s": 1.0}}
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d, until_leg=2)
                relay.nan = frozenset({"x"})
                went = time.monotonic()
                st = d.wait_status(lambda s: s["state"] == "link_lost", 4, "the position declared lost")
                assert "position lost: LOCAL_POSITION_NED with a non-finite position (x)" in st["last_error"], st
                wait_for(lambda: time.monotonic() - went >= 3.0, 4, "3 s of NaN positions")
                relay.nan = frozenset()
                back = time.monotonic()
                st = d.wait_status(lambda s: s["state"] == "idle" and s["mode"] == "BRAKE", 8, "BRAKE")
                assert st["last_outcome"] == "position_lost" and "link back, asked for BRAKE" in st["last_error"], st
                wait_for(lambda: time.monotonic() - back >= 2.0, 3, "2 s of finite positions")
                assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=went + 0.1) == []
                asked = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
                assert asked == [GUIDED_MODE, BRAKE_MODE], asked
            assert not _sim_non_finite(relay)
