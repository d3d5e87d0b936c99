"""The real `supervisor run` process against a scripted autopilot peer over loopback UDP.

The peer (tests/unit/supervisor_peer.py) makes exact situations cheap: a command without ACK, a mode change
at a known instant, a 5 s blackout, a spoofed unsigned packet, NaN attitude. Pilot override, link
blackout, garbage and SIGTERM are checked against the real simulator in test_daemon_sim.py.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest

from supervisor.config import validate
from supervisor.flightlog import read_log
from supervisor.link import mavlink2
from supervisor.policy import Contract, NumpyPolicy, PolicyMetadata
from tests.daemonproc import DaemonProc, run_cli, square_mission_items
from tests.unit.supervisor_peer import BRAKE, GUIDED, LOITER, AutopilotPeer

FAST = {"flight": {"telemetry_timeout_s": 1.0, "preflight_timeout_s": 8.0}}
KEY = bytes(range(100, 132))
CONFIGURED = validate({}).contract()  # the contract the daemon expects with the default configuration


def make_policy(path: Path, contract: Contract | None = None, gains: dict[str, float] | None = None,
                seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    weights = [rng.normal(0, 0.3, (16, 12)), rng.normal(0, 0.3, (3, 16))]
    biases = [np.zeros(16), np.zeros(3)]
    meta = PolicyMetadata(contract=contract or CONFIGURED, gains=gains or {}, command="test", seed=seed)
    NumpyPolicy(weights, biases, "tanh", meta).save(path)
    return path


def config(peer: AutopilotPeer, **sections: dict) -> dict:
    out = {"link": {"url": peer.url_for_daemon}, "flight": dict(FAST["flight"])}
    for name, body in sections.items():
        out.setdefault(name, {}).update(body)
    return out


def wait_for(pred, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def fly(d: DaemonProc, **fields) -> dict:
    d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry at the daemon")
    reply = d.control("fly", **fields)
    assert reply["ok"], reply
    return reply


def setpoints_after(peer: AutopilotPeer, t: float) -> int:
    return sum(1 for r in peer.of_type("SET_POSITION_TARGET_LOCAL_NED") if r.wall > t)


def mode_requests(peer: AutopilotPeer) -> list[int]:
    return [int(r.msg.param2) for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176]


def test_square_with_policy_completes_and_logs_everything(tmp_path):
    policy = make_policy(tmp_path / "p.npz", gains={"PSC_POSXY_P": 1.0})
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0,
                       params={"PSC_POSXY_P": 1.5}) as peer:
        with DaemonProc(config(peer, policy={"path": str(policy)}), workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st
            assert st["legs"] == 4 and st["leg"] == 4
            d.wait_line("gains differ")
            d.wait_line("PSC_POSXY_P=1.5 (trained 1)")
            logs = d.flight_logs()
        sps = peer.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert sps and all(r.msg.coordinate_frame == 1 and r.msg.type_mask == 0x09F8 for r in sps)
        assert all(r.mode == GUIDED for r in sps)
        assert mode_requests(peer)[-1] == GUIDED  # the end action (hold) asks for no other mode
        assert sps[-1].msg.x == pytest.approx(0.0, abs=1e-3) and sps[-1].msg.y == pytest.approx(0.0, abs=1e-3)
        hb = [r.msg for r in peer.of_type("HEARTBEAT")]
        assert hb and hb[0].type == 18 and hb[0].autopilot == 8 and hb[0].get_srcComponent() == 191
        intervals = {int(r.msg.param1): r.msg.param2 for r in peer.of_type("COMMAND_LONG") if r.msg.command == 511}
        assert intervals[32] == pytest.approx(50_000) and intervals[30] == pytest.approx(50_000)
    records = read_log(logs[0])
    kinds = {r["kind"] for r in records}
    assert {"start", "telemetry", "setpoint", "event", "end"} <= kinds
    setpoints = [r for r in records if r["kind"] == "setpoint"]
    reach = CONFIGURED.max_offset_m
    for r in setpoints:
        assert len(r["observation"]) == 12 and len(r["action"]) == 3
        assert np.all(np.abs(np.array(r["offset_ned_m"])) <= reach + 1e-6)
    # paced by the autopilot clock at f_RL (0.31 s), not by telemetry arrivals (0.05 s): within every leg
    gaps = [b["boot_s"] - a["boot_s"] for a, b in zip(setpoints, setpoints[1:], strict=False) if a["leg"] == b["leg"]]
    assert len(gaps) >= 4, [(r["leg"], r["boot_s"]) for r in setpoints]
    assert np.median(gaps) == pytest.approx(0.31, abs=0.06), gaps
    out = tmp_path / "flight.png"
    res = run_cli("plot", str(logs[0]), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize("make, fragment", [
    (lambda p: p.write_bytes(b"PK\x03\x04 definitely not a zip"), "unreadable policy file"),
    (lambda p: make_policy(p, contract=Contract.with_box(10.0, scaling_factor=CONFIGURED.scaling_factor)),
     "bounding_box_m 10 (config 20)"),
    (lambda p: make_policy(p, contract=dataclasses.replace(CONFIGURED, steps_u=10)), "steps_u 10 (config 31)"),
    (lambda p: None, "no such policy file"),
])  # fmt: skip
def test_bad_policy_files_are_refused_at_start(tmp_path, make, fragment):
    path = tmp_path / "policy.npz"
    make(path)
    cfg = tmp_path / "c.yaml"
    # the box and steps_u set in the configuration pin them (unset, the policy file's contract would win)
    pinned = {"bounding_box_m": CONFIGURED.bounding_box_m, "steps_u": CONFIGURED.steps_u}
    cfg.write_text(json.dumps({"link": {"url": "udpout:127.0.0.1:9"}, "policy": {"path": str(path), **pinned},
                               "control": {"socket": str(tmp_path / "s")},
                               "log": {"flight_dir": str(tmp_path / "f")}}))
    res = run_cli("run", "--config", str(cfg))
    assert res.returncode == 2
    assert "policy refused" in res.stderr and fragment in res.stderr, res.stderr
    # one line, once: it was also logged on stdout, so a terminal showed it twice
    assert (res.stdout + res.stderr).count(fragment) == 1 and len(res.stderr.splitlines()) == 1, res.stdout + res.stderr


def test_wrong_contract_version_is_refused(tmp_path):
    path = make_policy(tmp_path / "p.npz")
    import zipfile

    with zipfile.ZipFile(path) as z:
        meta = json.loads(np.load(path)["metadata"].item())
        arrays = {n[:-4]: np.load(path)[n[:-4]] for n in z.namelist()}
    meta["contract"]["version"] = 99
    arrays["metadata"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps({"policy": {"path": str(path)}, "control": {"socket": str(tmp_path / "s")},
                               "log": {"flight_dir": str(tmp_path / "f")}}))
    res = run_cli("run", "--config", str(cfg))
    assert res.returncode == 2 and "contract version 99" in res.stderr, res.stderr


def test_signing_on_unsigned_packets_are_ignored(tmp_path):
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o600)
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), signing_key=KEY) as peer:
        with DaemonProc(config(peer, link={"signing_key_file": str(key)}), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            # a spoofer with the autopilot's ids, unsigned: LOITER heartbeats and a disarm-looking mode
            for _ in range(5):
                peer.send_unsigned(mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, LOITER, 4, 3))
            st = d.wait_status(lambda s: s["link"]["rx_rejected_unsigned"] >= 5, 3, "unsigned packets refused")
            spoofed = time.monotonic()
            # the daemon goes on commanding (three more setpoints, ~1 s of flight) instead of standing down
            wait_for(lambda: setpoints_after(peer, spoofed) >= 3, 5, "setpoints after the spoofed packets")
            st = d.status()
            assert st["state"] == "flying" and st["mode"] == "GUIDED", st
            d.control("abort")
        # the peer refuses unsigned input, so everything it accepted from the daemon was signed with the key
        assert peer.received and peer.bad_packets == 0


def test_signing_key_with_loose_mode_is_refused(tmp_path):
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o644)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps({"link": {"signing_key_file": str(key)}, "control": {"socket": str(tmp_path / "s")},
                               "log": {"flight_dir": str(tmp_path / "f")}}))
    res = run_cli("run", "--config", str(cfg))
    assert res.returncode == 2 and "mode 0644; expected 0600" in res.stderr, res.stderr


def test_unacknowledged_and_refused_commands_are_reported(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(), mode=LOITER, command_results={176: None}) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 15, "flight refused")
            assert ("asking for GUIDED: DO_SET_MODE: no COMMAND_ACK within 0.50 s after 4 tries; the vehicle is in "
                    "LOITER") in st["last_error"], st
        assert len(mode_requests(peer)) == 4
        peer.command_results[176] = 4
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 15, "flight refused")
            # which mode was refused, and where that leaves the vehicle: it said only 'DO_SET_MODE refused: FAILED'
            assert "asking for GUIDED: DO_SET_MODE refused: FAILED; the vehicle is in LOITER" in st["last_error"], st
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_gain_mismatch_refuse(tmp_path):
    policy = make_policy(tmp_path / "p.npz", gains={"PSC_VELXY_P": 2.0, "ATC_RAT_RLL_P": 0.135})
    with AutopilotPeer(mission_items=square_mission_items(), params={"PSC_VELXY_P": 2.5}) as peer:
        with DaemonProc(config(peer, policy={"path": str(policy), "gain_mismatch": "refuse"}), workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 15, "preflight refusal")
        assert "PSC_VELXY_P=2.5 (trained 2)" in st["last_error"]
        assert "ATC_RAT_RLL_P: unreadable" in st["last_error"]
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_nan_observation_falls_back_to_plain_targets_and_garbage_is_survived(tmp_path):
    policy = make_policy(tmp_path / "p.npz")
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0, attitude_nan=True) as peer:
        with DaemonProc(config(peer, policy={"path": str(policy)}), workdir=tmp_path) as d:
            fly(d)
            for i in range(50):
                peer.send_garbage(bytes((i * 37 + k) % 256 for k in range(60)))
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st
            assert st["link"]["rx_bad"] > 0
            d.wait_line("policy failed")
            d.wait_line("flying the plain leg target")
            records = read_log(d.flight_logs()[0])
    targets = [(r["setpoint_ned_m"], r["target_ned_m"]) for r in records if r["kind"] == "setpoint"]
    assert targets and all(np.allclose(a, b) for a, b in targets)


def test_corridor_breach_brakes(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            wait_for(lambda: len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")) >= 2, 5, "setpoints")
            peer.teleport([5.0, 40.0, -10.0])
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "stand down")
            assert "corridor breach" in st["last_error"]
            records = read_log(d.flight_logs()[-1])
        assert mode_requests(peer)[-1] == BRAKE
        assert mode_requests(peer).count(BRAKE) == 1  # once: the flight is over, nothing flips back to GUIDED
        reports = [r["text"] for r in records if r["kind"] == "event" and r.get("event") == "report"]
        assert sum(text.startswith("corridor breach: vehicle") for text in reports) == 1, reports  # said once


def test_control_cli_status_json_and_text(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items()) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link_age_s"] is not None, 10, "link")
            res = run_cli("status", "--socket", d.socket, "--json")
            assert res.returncode == 0, res.stderr
            st = json.loads(res.stdout)["status"]
            assert st["state"] == "idle" and st["mode"] == "GUIDED"
            res = run_cli("status", "--socket", d.socket)
            words = [" ".join(line.split()) for line in res.stdout.splitlines()]
            assert "state: idle" in words and "link age:" in res.stdout, res.stdout  # `name: value` lines
            res = run_cli("abort", "--socket", d.socket)
            assert res.returncode == 0 and "aborted" in res.stdout
    res = run_cli("status", "--socket", str(tmp_path / "nothing.sock"))
    assert res.returncode == 2 and "no control socket" in res.stderr


def test_sd_notify_ready_status_watchdog_and_stopping(tmp_path):
    import os
    import socket

    notify = str(tmp_path / "notify.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as ns, AutopilotPeer() as peer:
        ns.bind(notify)
        ns.settimeout(5.0)
        old = {k: os.environ.get(k) for k in ("NOTIFY_SOCKET", "WATCHDOG_USEC")}
        os.environ.update(NOTIFY_SOCKET=notify, WATCHDOG_USEC="1000000")
        try:
            d = DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path).start()
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        got: list[bytes] = []
        try:
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and not (any(m.startswith(b"READY=1") for m in got)
                                                         and sum(m == b"WATCHDOG=1" for m in got) >= 2
                                                         and any(b"link ok" in m for m in got)):
                got.append(ns.recv(4096))
        finally:
            code = d.stop(check=False)  # never leave the daemon running, whatever failed above
        assert code == 0, d.log_tail()
        assert any(m.startswith(b"READY=1") for m in got), got
        assert sum(m == b"WATCHDOG=1" for m in got) >= 2, got
        assert any(m.startswith(b"STATUS=idle leg 0/0, mode GUIDED, link ok") for m in got), got
        rest = []
        ns.settimeout(0.5)
        try:
            while True:
                rest.append(ns.recv(4096))
        except TimeoutError:
            pass
        assert b"STOPPING=1" in rest, rest


def test_land_request_second_fly_refused_and_landed_without_takeoff(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            again = d.control("fly")
            assert again["ok"] is False and "a flight is in progress (state flying)" in again["error"]
            res = run_cli("land", "--socket", d.socket)
            assert res.returncode == 0 and "LAND accepted" in res.stdout, res.stderr
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "idle after LAND")
            assert "operator requested LAND" in st["last_error"]
        assert mode_requests(peer)[-1] == 9
    with AutopilotPeer(mission_items=square_mission_items(), armed=False) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "refusal")
            assert "vehicle is on the ground and flight.takeoff is false" in st["last_error"]
            assert st["last_outcome"] == "preflight_failed", st  # not the exception's name, PreflightError
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_first_leg_starts_at_the_take_off_altitude_not_on_the_ground(tmp_path):
    """A mission without a TAKEOFF item: the legs are checked on the ground but flown from where the take-off
    left the vehicle. Planned from the ground, the first leg would pass 15+ m below it: a corridor breach."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), armed=False, mode=LOITER,
                       position_ned_m=np.zeros(3), speed_mps=8.0, home_ned_after_arming_m=(0.5, -0.5, 0.0)) as peer:
        with DaemonProc(config(peer, flight={"takeoff": True, "takeoff_alt_m": 25.0}), args=["--no-policy"],
                        workdir=tmp_path) as d:
            fly(d)
            # the first two legs (take-off point -> first corner) flown without a breach; the rest of the
            # square tests nothing more here
            d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= 3, 30, "flying leg 3")
            assert d.control("abort")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "flight end")
            assert st["last_outcome"] == "abort" and "corridor breach" not in d.log_tail(200), st
            records = read_log(d.flight_logs()[0])
    start = next(r for r in records if r["kind"] == "start")
    assert [r["leg"] for r in records if r["kind"] == "event" and r.get("event") == "leg_reached"][:2] == [0, 1]
    assert np.allclose(start["legs"][0]["start_ned_m"], [0.0, 0.0, -25.0], atol=1.5)
    assert start["policy"] is None and start["config"]["flight"]["takeoff_alt_m"] == 25.0
    # planned in the frame of the home ArduPilot set at arming (the square's first corner is 30 m north of it)
    assert np.allclose(start["home_ned_m"], [0.5, -0.5, 0.0])
    assert np.allclose(start["legs"][1]["target_ned_m"], [30.5, -0.5, -10.0], atol=0.05)
    takeoff = next(r for r in records if r["kind"] == "event" and r["event"] == "takeoff_done")
    assert takeoff["t"] <= start["t"]


def test_abort_and_land_refused_by_the_autopilot_are_reported_as_failures(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            peer.command_results[176] = 4  # MAV_RESULT_FAILED
            res = run_cli("abort", "--socket", d.socket)
            assert res.returncode == 1, res.stdout
            assert "BRAKE was refused" in res.stderr and "FAILED" in res.stderr and "in GUIDED" in res.stderr
            assert d.status()["state"] == "idle"  # commanding stopped all the same
            assert setpoints_after(peer, time.monotonic() + 0.3) == 0
            peer.command_results[176] = None  # no ACK at all
            res = run_cli("land", "--socket", d.socket)
            assert res.returncode == 1 and "LAND refused" in res.stderr and "no COMMAND_ACK" in res.stderr, res


def test_gains_check_skips_simulator_only_settings_and_keeps_to_the_preflight_deadline(tmp_path):
    trained = {"PSC_VELXY_P": 2.0, "SIM_ATT_RATE_HZ": 100.0, "SIM_POS_RATE_HZ": 10.0}
    policy = make_policy(tmp_path / "p.npz", gains=trained)
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0,
                       params={"PSC_VELXY_P": 2.0}) as peer:
        with DaemonProc(config(peer, policy={"path": str(policy), "gain_mismatch": "refuse"}), workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st  # a real ArduPilot has no SIM_*: not a mismatch
            d.wait_line("simulator-only settings not on this autopilot (not compared): "
                        "SIM_ATT_RATE_HZ, SIM_POS_RATE_HZ")
    # forty gains the autopilot never answers cannot take 40 x 1.5 s: the preflight deadline bounds them
    unknown = {f"XX_GAIN_{k:02d}": 1.0 for k in range(40)}
    policy = make_policy(tmp_path / "q.npz", gains=unknown)
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0)) as peer:
        cfg = config(peer, policy={"path": str(policy), "gain_mismatch": "refuse"},
                     flight={"preflight_timeout_s": 3.0})
        with DaemonProc(cfg, workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 15, "preflight refusal")
        assert "not read within flight.preflight_timeout_s (3 s)" in st["last_error"], st
        asked = {r.msg.param_id for r in peer.of_type("PARAM_REQUEST_READ")}
        assert 0 < len(asked) < 40
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_a_late_position_sample_is_skipped_but_an_autopilot_reboot_stops_commanding(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=6.0), speed_mps=4.0) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            wait_for(lambda: len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")) >= 5, 5, "setpoints")
            for back_ms in (150, 300, 600):  # duplicated over a second route, arriving late
                late = mavlink2.MAVLink_local_position_ned_message(peer.boot_ms() - back_ms, 0, 0, -10, 0, 0, 0)
                peer.send_unsigned(late)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
            assert st["last_outcome"] == "completed", st
            fly(d)
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying again")
            wait_for(lambda: len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")) >= 5, 5, "setpoints")
            peer._t0 = time.monotonic()  # the autopilot rebooted: its clock starts again from 0
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 2, 10, "stand down")
            assert "the autopilot's clock went back" in st["last_error"] and "a reboot?" in st["last_error"], st
            assert st["last_outcome"] == "reboot", st
            stopped = time.monotonic()
        assert setpoints_after(peer, stopped + 0.1) == 0


def test_a_land_in_the_middle_ends_the_flight_with_land(tmp_path):
    """The path ends at the first LAND: the flight must end by landing there, not loiter because a later
    item is a plain waypoint."""
    from mission.mavlink_items import mission_to_wire
    from mission.model import ItemKind, Mission, MissionItem, Origin

    home = Origin(47.397742, 8.545594, 488.0)
    items = [MissionItem(ItemKind.WAYPOINT, ned_m=(4.0, 0.0, -10.0)), MissionItem(ItemKind.LAND),
             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))]
    with AutopilotPeer(mission_items=mission_to_wire(Mission(items=items, origin=home), home=home),
                       speed_mps=6.0) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 20, "flight end")
            assert st["last_outcome"] == "completed" and st["legs"] == 1, st
        assert mode_requests(peer)[-1] == 9  # LAND


def test_mission_speed_changes_are_reported_as_not_flown(tmp_path):
    from mission.mavlink_items import mission_to_wire
    from mission.model import ItemKind, Mission, MissionItem, Origin

    home = Origin(47.397742, 8.545594, 488.0)
    items = [MissionItem(ItemKind.WAYPOINT, ned_m=(4.0, 0.0, -10.0)),
             MissionItem(ItemKind.WAYPOINT, ned_m=(4.0, 4.0, -10.0), speed_mps=1.5)]
    wire = mission_to_wire(Mission(items=items, origin=home), home=home)
    assert [m.command for m in wire] == [16, 16, 178, 16]  # home, wp, DO_CHANGE_SPEED, wp
    with AutopilotPeer(mission_items=wire, speed_mps=6.0) as peer:
        with DaemonProc(config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 20, "flight end")
            assert st["last_outcome"] == "completed", st
            d.wait_line("the mission's speed changes (before item 3) are not flown")


def test_unexecuted_items_are_reported_and_a_final_loiter_unlim_holds_there(tmp_path):
    """A camera item is named at preflight (AUTO would run it; the supervisor flies GUIDED and does not), and a
    mission ending in NAV_LOITER_UNLIM holds there without sticks as ArduCopter's AUTO would (in GUIDED, not in
    LOITER mode, which follows the throttle stick), whatever flight.end_action says."""
    from mission.mavlink_items import mission_to_wire
    from mission.model import ItemKind, Mission, MissionItem, Origin

    home = Origin(47.397742, 8.545594, 488.0)
    items = [MissionItem(ItemKind.WAYPOINT, ned_m=(4.0, 0.0, -10.0)),
             MissionItem(ItemKind.COMMAND, command=203, params=(0, 0, 0, 0, 1, 0, 0)),
             MissionItem(ItemKind.LOITER_UNLIM, ned_m=(4.0, 4.0, -10.0))]
    wire = mission_to_wire(Mission(items=items, origin=home), home=home)
    with AutopilotPeer(mission_items=wire, speed_mps=6.0) as peer:
        with DaemonProc(config(peer, flight={"end_action": "land"}), args=["--no-policy"], workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 20, "flight end")
            assert st["last_outcome"] == "completed" and st["legs"] == 2, st
            d.wait_line("preflight: 1 mission item is not executed by the supervisor")
            d.wait_line("seq 2 MAV_CMD_DO_DIGICAM_CONTROL (203): camera")
        assert mode_requests(peer)[-1] == GUIDED  # held in GUIDED, not the configured LAND
        last = peer.of_type("SET_POSITION_TARGET_LOCAL_NED")[-1].msg
        assert (last.x, last.y) == pytest.approx((4.0, 4.0), abs=0.05)  # at the NAV_LOITER_UNLIM's position


def test_a_mission_download_that_goes_unanswered_ends_with_preflight(tmp_path):
    """The transfer (on the event loop since issue 18; in a worker thread the loop could not cancel before) must
    end with the preflight deadline, not keep asking the autopilot after the flight was refused."""
    with AutopilotPeer(mission_items=square_mission_items(), answers_mission=False) as peer:
        with DaemonProc(config(peer, flight={"preflight_timeout_s": 2.0}), args=["--no-policy"],
                        workdir=tmp_path) as d:
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "preflight refusal")
            refused = time.monotonic()
            assert "preflight: mission download" in st["last_error"], st
            time.sleep(1.5)  # a window in which a still-running transfer would ask again (every 0.5 s)
        asked_after = [r for r in peer.of_type("MISSION_REQUEST_LIST") if r.wall > refused + 0.2]
        assert asked_after == [], f"{len(asked_after)} MISSION_REQUEST_LIST after the flight was refused"
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_an_abort_during_an_unanswered_mission_download_ends_the_transfer(tmp_path):
    """`abort` while the preflight download waits on a silent autopilot: the flight ended, but the transfer's
    worker thread (which the event loop cannot cancel) went on asking the autopilot for its mission until its
    own deadline, `preflight_timeout_s` (here 60 s), beside the next flight's download. The transfer now runs on
    the event loop, and cancelling the download ends it where it waits."""
    with AutopilotPeer(mission_items=square_mission_items(), answers_mission=False) as peer:
        with DaemonProc(config(peer, flight={"preflight_timeout_s": 60.0}), args=["--no-policy"],
                        workdir=tmp_path) as d:
            fly(d)
            wait_for(lambda: peer.of_type("MISSION_REQUEST_LIST"), 10, "the mission download to start")
            assert d.control("abort")["ok"]
            d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 5, "the flight to end")
            ended = time.monotonic()
            time.sleep(1.5)  # a window in which a still-running transfer would ask again (every 0.5 s)
            asked_after = [r for r in peer.of_type("MISSION_REQUEST_LIST") if r.wall > ended + 0.2]
            assert asked_after == [], f"{len(asked_after)} MISSION_REQUEST_LIST after the flight ended"


def test_sighup_is_logged_and_ignored_and_flight_logs_are_pruned(tmp_path):
    import signal

    flights = tmp_path / "flights"
    flights.mkdir()
    for k in range(4):  # older flights than any this test writes
        (flights / f"flight-20200101T00000{k}Z.jsonl").write_text("{}\n")
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0) as peer:
        with DaemonProc(config(peer, log={"keep_flights": 3}), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link_age_s"] is not None, 10, "link")
            d.proc.send_signal(signal.SIGHUP)
            wait_for(lambda: d.has_line("SIGHUP ignored"), 5, "the SIGHUP log line")
            assert d.proc.poll() is None and d.status()["state"] == "idle"
            fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 30, "flight end")
            assert st["last_outcome"] == "completed", st
        assert d.returncode == 0
    kept = sorted(p.name for p in flights.glob("flight-*.jsonl"))
    assert len(kept) == 3 and kept[:2] == ["flight-20200101T000002Z.jsonl", "flight-20200101T000003Z.jsonl"], kept
