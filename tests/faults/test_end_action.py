"""Issue 17, defect 0: how a flight ends when nobody is at the sticks.

On a real ArduCopter (4.6 SITL, no pilot: throttle at RC3_MIN) every flight that ended in LOITER came down
at 2.5 m/s and hit the ground, because LOITER follows the throttle stick. These probes fly the real daemon
against a real sim-bridge that models the stick as ArduPilot does (sim_bridge/endpoint/rc.py), check the
simulator's RC input over MAVLink, and check that a parameter ArduPilot learns in flight is not compared as a
trained gain. Everything runs over loopback sockets with real processes.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from supervisor.flightlog import read_log
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, square_mission_items, start_flight
from tests.integration.test_daemon_peer import config as peer_config
from tests.integration.test_daemon_peer import fly, make_policy
from tests.interop.mavdriver import GUIDED, LOITER, MAV_RESULT_ACCEPTED, MAV_RESULT_FAILED, Driver
from tests.simproc import SimBridge, command_long, recv_match_deadline
from tests.unit.supervisor_peer import AutopilotPeer

RC_RELEASE, RC_KEEP = 0, 0xFFFF
SHORT = """version: 1
name: short-hop
settings: {bounding_box_m: 20.0, default_alt_m: 10.0, speed_mps: 3.0, acceptance_radius_m: 0.635}
items:
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: 4, east_m: 0, alt_m: 10}
"""


def _daemon_config(url: str, **flight) -> dict:
    return {"link": {"url": url}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S, **flight}}


def _fly_short_hop(sim: SimBridge, d: DaemonProc, tmp_path: Path) -> dict:
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT)
    start_flight(sim, mission, d)
    st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 60, "the flight to end")
    assert st["last_outcome"] == "completed", st
    return st


def _watch(sim: SimBridge, sim_s: float) -> list:
    """LOCAL_POSITION_NED and HEARTBEATs for ``sim_s`` simulated seconds, seen from a second ground station."""
    gcs = sim.connect(1)
    assert command_long(gcs, 511, [32, 1e5]).result == MAV_RESULT_ACCEPTED  # LOCAL_POSITION_NED at 10 Hz
    first = recv_match_deadline(gcs, "LOCAL_POSITION_NED", 5.0)
    seen = [first]
    deadline = time.monotonic() + 10.0 + sim_s
    while seen[-1].get_type() != "LOCAL_POSITION_NED" or seen[-1].time_boot_ms - first.time_boot_ms < sim_s * 1000:
        assert time.monotonic() < deadline, f"{sim_s} simulated s of telemetry not seen"
        msg = gcs.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=1.0)
        if msg is not None and msg.get_srcComponent() == 1:
            seen.append(msg)
    return seen


def test_default_end_action_holds_altitude_without_rc(tmp_path):
    """The default configuration ends the flight holding in GUIDED at the last waypoint: no descent with the
    throttle at its minimum (the old default, LOITER, came down at PILOT_SPEED_DN)."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=11) as sim:
        with DaemonProc(_daemon_config(sim.client_url(0)), args=["--no-policy"], workdir=tmp_path) as d:
            st = _fly_short_hop(sim, d, tmp_path)
            seen = _watch(sim, 12.0)
            records = read_log(d.flight_logs()[-1])
    positions = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    z0 = positions[0].z
    assert max(abs(p.z - z0) for p in positions) < 0.3, [round(p.z, 2) for p in positions[::10]]
    assert st["mode"] == "GUIDED", st
    beats = [m for m in seen if m.get_type() == "HEARTBEAT"]
    assert beats and all(m.custom_mode == GUIDED and m.base_mode & 0x80 for m in beats)
    ends = [r for r in records if r["kind"] == "event" and r.get("event") == "end_action"]
    assert len(ends) == 1 and ends[0]["mode"] == "GUIDED", ends
    # held over the waypoint once the arrival (inside the 0.635 m capture radius, still moving) has settled
    hold_n, hold_e = ends[0]["hold_ned_m"][:2]
    settled = [p for p in positions if p.time_boot_ms - positions[0].time_boot_ms >= 4000]
    off = [math.hypot(p.x - hold_n, p.y - hold_e) for p in settled]
    assert len(settled) > 50 and max(off) < 0.3, [round(v, 2) for v in off[::10]]


def test_loiter_end_action_without_rc_is_warned_and_comes_down(tmp_path):
    """end_action loiter stays possible, with a preflight warning when RC_CHANNELS shows no throttle held mid;
    and in the simulator, as on ArduPilot, LOITER with the throttle low descends at PILOT_SPEED_DN, lands and
    disarms."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=12) as sim:
        with DaemonProc(_daemon_config(sim.client_url(0), end_action="loiter"), args=["--no-policy"],
                        workdir=tmp_path) as d:
            st = _fly_short_hop(sim, d, tmp_path)
            d.wait_line("preflight warning: flight.end_action asks for LOITER, but RC3 (throttle) reads 1000")
            assert st["mode"] == "LOITER", st
            seen = _watch(sim, 18.0)
    positions = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    assert max(p.vz for p in positions) > 2.2, "LOITER with the throttle low should sink at ~2.5 m/s"
    assert positions[-1].z > -0.3, f"still {-positions[-1].z:.1f} m up"
    beats = [m for m in seen if m.get_type() == "HEARTBEAT"]
    assert not beats[-1].base_mode & 0x80, "not disarmed after landing"


def _override(conn, throttle_pwm: int) -> None:
    conn.mav.rc_channels_override_send(1, 1, RC_KEEP, RC_KEEP, throttle_pwm, *([RC_KEEP] * 5), *([0] * 10))


def test_rc_override_arming_check_and_loiter_hold_over_mavlink(tmp_path):
    """RC_CHANNELS_OVERRIDE from the GCS (SYSID_MYGCS 255): throttle mid refuses arming with ArduPilot's text,
    shows in RC_CHANNELS, and holds LOITER; the same override from a companion's sysid is dropped, as
    GCS_MAVLINK::handle_rc_channels_override drops it, and LOITER then sinks with the idle throttle."""
    with SimBridge(lockstep=True, seed=13) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        assert drv.set_interval(65, 2.0).result == MAV_RESULT_ACCEPTED  # RC_CHANNELS
        drv.run_until(drv.position, 90.0, "the position estimate")
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        _override(drv.conn, 1500)
        mark = drv.mark()
        drv.run_for(1.0)
        rc = drv.last("RC_CHANNELS", since=mark)
        assert rc is not None and (rc.chancount, rc.chan3_raw, rc.chan1_raw) == (16, 1500, 1500), rc
        mark = drv.mark()
        assert drv.arm().result == MAV_RESULT_FAILED
        drv.run_for(0.2)
        assert "Arm: Throttle (RC3) is not neutral" in [t for _, _, t in drv.texts(since=mark)]
        _override(drv.conn, RC_RELEASE)
        drv.run_for(0.2)
        drv.arm_when_ready()
        drv.takeoff(10.0)
        drv.wait_settled()
        assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
        z0 = drv.position().z
        for _ in range(16):  # 8 s with the GCS holding the stick mid, resent as a GCS does
            _override(drv.conn, 1500)
            drv.run_for(0.5)
            assert abs(drv.position().z - z0) < 0.3, f"LOITER left {z0:.1f} with the stick mid"
        companion = sim.connect(0, source_system=1, source_component=191, mav_type=18)
        for _ in range(16):  # a companion's override is not the GCS's: ignored
            _override(companion, 1500)
            drv.run_for(0.5)
        assert drv.position().z - z0 > 3.0, "LOITER should sink once only a companion 'holds' the stick"


def test_learned_hover_throttle_is_not_compared_as_a_gain(tmp_path):
    """MOT_THST_HOVER is learned in flight (0.39 → 0.36 within one SITL flight): gain_mismatch: refuse must not
    refuse a vehicle for it, and the daemon does not even read it; a real gain still counts."""
    policy = make_policy(tmp_path / "p.npz", gains={"MOT_THST_HOVER": 0.39, "PSC_VELXY_P": 2.0})
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0,
                       params={"MOT_THST_HOVER": 0.36, "PSC_VELXY_P": 2.0}) as peer:
        with DaemonProc(peer_config(peer, policy={"path": str(policy), "gain_mismatch": "refuse"}),
                        workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
        assert st["last_outcome"] == "completed", st
        asked = {r.msg.param_id for r in peer.of_type("PARAM_REQUEST_READ")}
        assert "PSC_VELXY_P" in asked and "MOT_THST_HOVER" not in asked, asked
    policy = make_policy(tmp_path / "q.npz", gains={"MOT_THST_HOVER": 0.39, "PSC_VELXY_P": 2.0})
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), params={"PSC_VELXY_P": 2.5}) as peer:
        with DaemonProc(peer_config(peer, policy={"path": str(policy), "gain_mismatch": "refuse"}),
                        workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 15, "preflight refusal")
        assert "PSC_VELXY_P=2.5 (trained 2)" in st["last_error"] and "MOT_THST_HOVER" not in st["last_error"], st


def test_brake_end_action_asks_for_brake(tmp_path):
    """end_action brake: the other stick-free end, BRAKE (it holds altitude without RC, as GUIDED does)."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0) as peer:
        with DaemonProc(peer_config(peer, flight={"end_action": "brake"}), args=["--no-policy"],
                        workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
        assert st["last_outcome"] == "completed", st
        modes = [int(r.msg.param2) for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176]
        assert modes[-1] == 17, modes  # BRAKE
        assert not d.has_line("preflight warning: flight.end_action")
