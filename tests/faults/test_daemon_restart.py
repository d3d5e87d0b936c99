"""The daemon killed mid-flight (kill -9) and restarted, against a real `sim-bridge` through a loopback UDP relay
(issue 17, defect 6).

The killed daemon leaves the vehicle hovering armed in GUIDED on its last target. The restarted one used to say
nothing (status idle, empty last outcome) and answer `supervisor abort` with "mode left as GUIDED". Now it
reports the vehicle it is not commanding (log, STATUSTEXT, status), never resumes the flight, and `abort` asks
for BRAKE, acknowledged, as it does for its own flights.
"""

from __future__ import annotations

import time
from pathlib import Path

from tests.daemonproc import DaemonProc, UdpRelay, run_cli, start_flight
from tests.simproc import SimBridge, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
GUIDED, BRAKE = 4, 17
ORPHAN_TEXT = "RL supervisor not commanding: GUIDED holds"


def _config(url: str) -> dict:
    return {"link": {"url": url}, "flight": {"takeoff": True, "telemetry_timeout_s": 1.0}}


def test_a_restarted_daemon_reports_the_vehicle_it_left_flying_and_abort_brakes_it(tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    with SimBridge(listen=["udpin", "tcp"], speedup=5.0, seed=17) as sim:
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            first = DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path / "a").start()
            try:
                start_flight(sim, SQUARE, first, until_leg=2)
                assert first.proc is not None
                first.proc.kill()  # SIGKILL: no clean stop, no STATUSTEXT, the vehicle holds its last target
                first.proc.wait(5)
            finally:
                first.stop(check=False)
            killed = time.monotonic()
            with DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path / "b") as d:
                st = d.wait_status(lambda s: s.get("orphan_guided"), 10, "the vehicle reported as not commanded")
                assert st["state"] == "idle" and st["mode"] == "GUIDED" and st["armed"], st
                assert st["last_outcome"] == "orphan_guided", st
                assert "armed in GUIDED and this daemon is not commanding it" in st["last_error"], st
                d.wait_line("WARNING supervisor.executor: the vehicle is armed in GUIDED")
                told = wait_for(lambda: [m.text for _, m in relay.sent_to_sim("STATUSTEXT", after=killed)
                                         if m.get_srcComponent() == 191], 3, "the daemon's STATUSTEXT")
                assert told == [ORPHAN_TEXT], told
                res = run_cli("status", "--socket", d.socket)
                assert res.returncode == 0 and "armed in GUIDED and not commanded" in res.stdout, res.stdout
                # it never resumes on its own: no setpoint, no mode asked for, while it watches for a while
                wait_for(lambda: time.monotonic() - killed >= 3.0, 5, "3 s after the kill")
                assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=killed) == []
                assert [m for _, m in relay.sent_to_sim("COMMAND_LONG", after=killed) if m.command == 176] == []
                res = run_cli("abort", "--socket", d.socket)
                assert res.returncode == 0, res.stderr + res.stdout
                assert "BRAKE accepted" in res.stdout, res.stdout
                st = d.wait_status(lambda s: s["mode"] == "BRAKE", 5, "the autopilot's HEARTBEAT showing BRAKE")
                assert not st["orphan_guided"], st
                asked = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG", after=killed) if m.command == 176]
                assert asked == [BRAKE], asked
                acks = [m for _, m in list(relay.to_daemon) if m.get_type() == "COMMAND_ACK" and m.command == 176]
                assert acks and acks[-1].result == 0, acks
                assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=killed) == []


def test_the_vehicle_heard_again_armed_in_guided_while_idle_is_reported_and_only_then(tmp_path):
    """With the scripted peer: a vehicle found in LOITER, or disarmed in GUIDED, is nobody's orphan; one put in
    GUIDED while the link is up is someone's (a GCS's) and not reported; one heard again after a silence,
    armed in GUIDED while the daemon is idle, is reported again; a pilot's mode change clears the report."""
    from tests.unit.supervisor_peer import LOITER, AutopilotPeer

    with AutopilotPeer(mode=LOITER) as peer:
        cfg = {"link": {"url": peer.url_for_daemon}, "flight": {"telemetry_timeout_s": 1.0}}
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["mode"] == "LOITER" and s["position_age_s"] is not None, 10, "telemetry")
            peer.set_mode(GUIDED)  # a GCS's GUIDED while the link is up: not an orphan of ours
            d.wait_status(lambda s: s["mode"] == "GUIDED", 3, "GUIDED")
            assert not d.status()["orphan_guided"] and not peer.of_type("STATUSTEXT")
            peer.blackout(3.5)  # longer than the 3 s heartbeat timeout: heard anew afterwards
            ends = peer.blackout_until
            st = d.wait_status(lambda s: s["orphan_guided"], 8, "the report after the silence")
            assert time.monotonic() >= ends and st["last_outcome"] == "orphan_guided", st
            assert [r.msg.text for r in peer.of_type("STATUSTEXT")] == [ORPHAN_TEXT]
            peer.set_mode(LOITER)  # the pilot took it: nothing to report any more, and abort leaves it alone
            st = d.wait_status(lambda s: not s["orphan_guided"], 3, "the report cleared")
            d.wait_line("the vehicle left armed GUIDED (now LOITER)")
            reply = d.control("abort")
            assert reply["ok"] and "mode left as LOITER" in reply["message"], reply
            assert not [r for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176]
    with AutopilotPeer(armed=False) as peer:  # disarmed in GUIDED (on the ground): nothing flies
        cfg = {"link": {"url": peer.url_for_daemon}, "flight": {"telemetry_timeout_s": 1.0}}
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["mode"] == "GUIDED" and s["position_age_s"] is not None, 10, "telemetry")
            wait_for(lambda: len(peer.heartbeats_sent) >= 3, 5, "three HEARTBEATs")
            assert not d.status()["orphan_guided"] and not peer.of_type("STATUSTEXT")


def test_a_flight_that_fails_preflight_leaves_the_orphan_for_abort_to_brake(tmp_path):
    """`fly` on the vehicle found armed in GUIDED, refused in preflight (no mission): nothing was commanded, the
    vehicle still holds nobody's GUIDED target, and `abort` must still ask for BRAKE."""
    from tests.unit.supervisor_peer import AutopilotPeer

    with AutopilotPeer(mission_items=[]) as peer:
        cfg = {"link": {"url": peer.url_for_daemon}, "flight": {"telemetry_timeout_s": 1.0, "preflight_timeout_s": 3.0}}
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["orphan_guided"] and s["position_age_s"] is not None, 10, "the orphan report")
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "the preflight refusal")
            assert st["last_outcome"] == "preflight_failed" and st["orphan_guided"], st
            reply = d.control("abort")
            assert reply["ok"] and "BRAKE accepted" in reply["message"], reply
            assert [int(r.msg.param2) for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176] == [BRAKE]
            assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")
