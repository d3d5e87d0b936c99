"""`supervisor abort` after a flight that stopped and left the vehicle holding in GUIDED, end to end: a real
`sim-bridge`, the real `supervisor run`, the real control CLI and a loopback UDP relay.

A leg timeout ends the flight, and the daemon tells the ground station `RL supervisor off (leg_timeout):
GUIDED holds`. The operator's `supervisor abort` then answered `mode left as GUIDED` with exit code 0 and
asked for nothing: the daemon was idle, so abort did not count the vehicle it had just left hovering.
"""

from __future__ import annotations

import time
from pathlib import Path

from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, run_cli, start_flight
from tests.simproc import SimBridge, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
GUIDED, BRAKE = 4, 17


def test_abort_after_a_flight_left_guided_holding_asks_for_brake_once(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=29) as sim:
        cfg = {"link": {"url": ""},
               "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S, "leg_timeout_s": 2.0}}
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            cfg["link"]["url"] = relay.url_for_daemon
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "the leg timeout")
                assert st["last_outcome"] == "leg_timeout" and st["mode"] == "GUIDED", st
                told = wait_for(lambda: [m.text for _, m in relay.sent_to_sim("STATUSTEXT")], 3, "the STATUSTEXT")
                assert told == ["RL supervisor off (leg_timeout): GUIDED holds"], told
                asked = time.monotonic()
                res = run_cli("abort", "--socket", d.socket)
                assert res.returncode == 0, res.stderr
                assert "BRAKE accepted" in res.stdout, res.stdout
                wait_for(lambda: d.status()["mode"] == "BRAKE", 5, "BRAKE at the daemon")
                res = run_cli("abort", "--socket", d.socket)  # once is enough: the vehicle is braking now
                assert res.returncode == 0 and "mode left as BRAKE" in res.stdout, res.stdout
                modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG", after=asked) if m.command == 176]
                assert modes == [BRAKE], modes
