"""`supervisor fly` while an autopilot failsafe is active, end to end: a real `sim-bridge`, the real
`supervisor run`, a ground station (sysid 255) that goes quiet, and a loopback UDP relay.

A GCS failsafe (FS_GCS_ENABLE 1: RTL) takes the vehicle out of GUIDED mid-leg and the daemon stands down
(tested in test_daemon_faults_sim.py). A `fly` after that used to switch the vehicle from the failsafe's RTL
back to GUIDED and fly the mission again, the ground station still lost.
"""

from __future__ import annotations

import time
from pathlib import Path

from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, run_cli, start_flight
from tests.simproc import SimBridge, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
GUIDED, RTL = 4, 6


def test_fly_during_a_failsafe_is_refused_and_the_failsafe_rtl_left_alone(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=26) as sim:
        cfg = {"link": {"url": ""}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            cfg["link"]["url"] = relay.url_for_daemon
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d, until_leg=2)
                gcs = sim.connect(1)  # heard as SYSID_MYGCS: from now on its silence is a GCS failsafe
                gcs.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 1, 2)  # then it goes quiet: RTL
                st = d.wait_status(lambda s: s["state"] == "idle", 15, "the daemon to stand down")
                assert st["mode"] == "RTL" and st["last_outcome"] == "override", st
                asked = time.monotonic()
                res = run_cli("fly", "--socket", d.socket)  # waits for preflight: refused, exit 1 with the reason
                assert res.returncode == 1, res.stderr + res.stdout
                assert res.stderr.startswith("supervisor fly: flight refused: preflight: the autopilot reports a "
                                             "failsafe"), res.stderr
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 2, 10, "the second flight")
                assert st["last_outcome"] == "preflight_failed", st
                assert ("preflight: the autopilot reports a failsafe (HEARTBEAT system_status CRITICAL, latest: "
                        "'GCS Failsafe'); not taking the vehicle out of RTL") in st["last_error"], st
                wait_for(lambda: relay.autopilot_s_to_daemon(asked) >= 2.0, 5, "2 s of telemetry after the fly")
                modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
                assert modes == [GUIDED], modes  # only the first flight's: the failsafe's RTL is never undone
                assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=asked) == []
                assert d.status()["mode"] == "RTL"
