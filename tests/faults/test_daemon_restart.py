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
                assert d.has_line("WARNING supervisor.executor: the vehicle is armed in GUIDED")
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
