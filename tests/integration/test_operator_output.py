"""What the operator reads, from the real processes on loopback: `supervisor fly` waits for preflight and
take-off and exits 1 with the reason, `supervisor status` prints `name: value` lines, and the daemon's log says
the policy's gains and the end-of-flight summary in words and units, not as Python lists and dicts."""

from __future__ import annotations

import json
import re
from pathlib import Path

from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, mission_upload, run_cli
from tests.simproc import SimBridge, free_port

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
POLICY = REPO / "supervisor" / "policies" / "td3.npz"


def _words(text: str) -> list[str]:
    return [" ".join(line.split()) for line in text.splitlines()]


def test_fly_waits_for_preflight_and_takeoff_and_says_why_it_failed(tmp_path: Path) -> None:
    cfg = {"link": {"url": ""}, "policy": {"path": str(POLICY)},
           "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, wind="5@90", seed=1) as sim:
        cfg["link"]["url"] = sim.client_url(0)
        with DaemonProc(cfg, workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 20, "telemetry at the daemon")
            # no mission on the vehicle: `fly` said "flight started", rc 0, and the refusal showed only in status
            res = run_cli("fly", "--socket", d.socket, "--config", str(d.config_path), timeout_s=60)
            assert res.returncode == 1, res.stdout + res.stderr
            assert res.stdout.strip() == "flight started", res.stdout
            assert res.stderr.strip() == ("supervisor fly: flight refused: preflight: the autopilot holds no mission "
                                          "(upload one with `mission upload`)"), res.stderr
            # --no-wait: the old behaviour, for scripts that follow the flight themselves
            res = run_cli("fly", "--socket", d.socket, "--no-wait")
            assert res.returncode == 0 and res.stdout.strip() == "flight started", res.stdout + res.stderr
            d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 2, 20, "the second refusal")

            assert mission_upload(SQUARE, sim.client_url(1)).returncode == 0
            res = run_cli("fly", "--socket", d.socket, timeout_s=90)
            assert res.returncode == 0, res.stdout + res.stderr
            said = res.stdout.splitlines()
            assert said[0] == "flight started" and re.fullmatch(r"flying: leg [1-5]/5, policy on", said[1]), said
            st = d.status()
            assert st["flights"] == 3 and st["state"] in ("flying", "ending", "idle"), st
            d.wait_status(lambda s: s["state"] == "idle", 60, "the flight to end")

            res = run_cli("status", "--socket", d.socket)
            assert res.returncode == 0, res.stderr
            words = _words(res.stdout)
            assert {"state: idle", "leg: 5/5", "policy: on", "last flight: completed"} <= set(words), res.stdout
            values_at = {line.index(":") + len(line.split(":", 1)[1]) - len(line.split(":", 1)[1].lstrip())
                         for line in res.stdout.splitlines()}
            assert len(values_at) == 1, res.stdout  # one column of values
            assert json.loads(run_cli("status", "--socket", d.socket, "--json").stdout)["status"]["state"] == "idle"
        lines = d.lines
    loaded = next(line for line in lines if "policy " in line and " loaded: " in line)
    # it listed all 58 gain names: the preflight check names those that differ on the autopilot
    assert loaded.endswith("58 trained gains (compared at preflight)") and len(loaded) < 200, loaded
    ended = [line for line in lines if " ended: " in line]
    assert len(ended) == 3, lines
    assert "{" not in ended[-1] and "'" not in ended[-1], ended[-1]
    assert re.search(r"flight 3 ended: completed; legs flown 5, legs 5, setpoints \d+, latency p50 \d+\.\d\d ms, "
                     r"latency p99 \d+\.\d\d ms, completed yes, path deviation mean \d\.\d\d m, ", ended[-1]), ended[-1]
    assert "latency p50" not in ended[0] and "flight 1 ended: preflight_failed; legs flown 0" in ended[0], ended[0]


def test_fly_without_a_daemon_and_a_bad_timeout_are_one_line(tmp_path: Path) -> None:
    res = run_cli("fly", "--socket", str(tmp_path / "none.sock"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "no control socket" in res.stderr, res.stderr
    res = run_cli("fly", "--socket", str(tmp_path / "none.sock"), "--timeout", "soon")
    assert res.returncode == 2 and "--timeout: expected a number, got 'soon'" in res.stderr, res.stderr


def test_fly_gives_up_waiting_at_its_deadline_and_says_the_flight_goes_on(tmp_path: Path) -> None:
    """No autopilot on the link: preflight waits up to flight.preflight_timeout_s for a HEARTBEAT; `fly
    --timeout` stops waiting first, exit 1, and says how to see and stop the flight it leaves running."""
    with DaemonProc({"link": {"url": f"udpout:127.0.0.1:{free_port('udp')}"},
                     "flight": {"preflight_timeout_s": 30.0}}, args=["--no-policy"], workdir=tmp_path) as d:
        res = run_cli("fly", "--socket", d.socket, "--timeout", "0.5")
        assert res.returncode == 1, res.stdout + res.stderr
        assert res.stderr.strip() == ("supervisor fly: not flying after 0.5 s (state preflight); the flight goes on: "
                                      "`supervisor status` shows it, `supervisor abort` stops it"), res.stderr
        assert d.status()["state"] == "preflight"
