"""The daemon's path never imports the research code (supervisor.learning), torch, SB3, gymnasium, numba,
matplotlib or sim_bridge: checked by full module name in fresh interpreters — after importing everything
`supervisor run` uses and building its parser, after `supervisor run --help`, and at the end of a whole
daemon flight against a real simulator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.daemonproc import DaemonProc, start_flight
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]
FORBIDDEN = ("supervisor.learning", "torch", "stable_baselines3", "gymnasium", "numba", "sim_bridge", "matplotlib")

SCRIPT = """
import json, sys
import supervisor.cli as cli
import supervisor.daemon, supervisor.flight, supervisor.link, supervisor.vehicle, supervisor.telemetry
import supervisor.guard, supervisor.control, supervisor.notify, supervisor.flightlog, supervisor.config
import mission.transfer, mission.legs, mission.model
parser = cli.build_parser()
args = parser.parse_args(["run", "--config", "/nonexistent.yaml"])
# what preflight runs: a downloaded mission turned into legs about the vehicle's home
from mission.legs import mission_legs
from mission.model import ItemKind, Mission, MissionItem, Origin
home = Origin(47.0, 8.0, 500.0)
m = Mission(items=[MissionItem(ItemKind.TAKEOFF, alt_m=10), MissionItem(ItemKind.WAYPOINT, ned_m=(30, 0, -10))],
            origin=home)
assert mission_legs(m, box_m=20.0, start_ned_m=[0, 0, 0], frame_origin=home)
print(json.dumps(sorted(sys.modules)))
"""

# runs the supervisor command as the console script does and writes the loaded modules' names at exit
DUMP_AT_EXIT = """
import atexit, json, sys
out = sys.argv.pop(1)
atexit.register(lambda: open(out, "w").write(json.dumps(sorted(sys.modules))))
from supervisor.cli import main
sys.exit(main())
"""


def forbidden(modules: list[str]) -> list[str]:
    """The names among ``modules`` that are, or are inside, a forbidden package (full dotted names)."""
    return sorted(m for m in modules if any(m == f or m.startswith(f + ".") for f in FORBIDDEN))


def test_forbidden_matches_full_names_only():
    assert forbidden(["supervisor.learning.cli", "supervisor.learning", "numba.core", "torch"]) == [
        "numba.core", "supervisor.learning", "supervisor.learning.cli", "torch"]
    assert forbidden(["supervisor.learningx", "supervisor.policy", "numbat", "mission.cli"]) == []


def test_daemon_path_imports_nothing_heavy():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert not forbidden(json.loads(out.stdout)), f"daemon path imported {forbidden(json.loads(out.stdout))}"


def test_run_help_imports_nothing_heavy(tmp_path):
    dump = tmp_path / "modules.json"
    out = subprocess.run([sys.executable, "-c", DUMP_AT_EXIT, str(dump), "run", "--help"], capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "--no-policy" in out.stdout
    loaded = json.loads(dump.read_text())
    assert "supervisor.cli" in loaded and not forbidden(loaded), forbidden(loaded)


def test_research_commands_are_stubs_with_the_real_help():
    """`supervisor --help` lists the research commands without importing them; their one-line help is the one
    supervisor.learning.cli registers, and `supervisor train --help` is the real parser's."""
    import argparse

    from supervisor import cli
    from supervisor.learning.cli import register

    real = argparse.ArgumentParser().add_subparsers()
    register(real)
    registered = {a.dest: a.help for a in real._choices_actions}
    assert registered == cli.RESEARCH_COMMANDS
    out = subprocess.run([sys.executable, "-m", "supervisor", "train", "--help"], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert out.returncode == 0 and "--timesteps" in out.stdout and out.stdout.startswith("usage: supervisor train")


def test_a_whole_daemon_flight_imports_nothing_heavy(tmp_path):
    """A real `supervisor run` flies the square with the shipped policy and exits on SIGTERM: no forbidden module
    was loaded at any point of it (the names are written at interpreter exit)."""
    dump = tmp_path / "modules.json"
    policy = REPO / "supervisor" / "policies" / "evolved.npz"
    cfg = {"link": {"url": ""}, "policy": {"path": str(policy), "scaling_factor": 0.12},
           "flight": {"takeoff": True, "telemetry_timeout_s": 1.0}}
    with SimBridge(listen=["udpin", "tcp"], speedup=20.0, seed=1) as sim:
        cfg["link"]["url"] = sim.client_url(0)
        d = DaemonProc(cfg, workdir=tmp_path)
        d.command = [sys.executable, "-c", DUMP_AT_EXIT, str(dump)]
        with d:
            start_flight(sim, REPO / "mission" / "examples" / "square.yaml", d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 60, "the flight to end")
            assert st["last_outcome"] == "completed", st
    loaded = json.loads(dump.read_text())
    assert "supervisor.flight.machine" in loaded and "supervisor.policy" in loaded
    assert not forbidden(loaded), f"the daemon imported {forbidden(loaded)}"


def test_run_with_a_missing_config_fails_with_one_line():
    out = subprocess.run([sys.executable, "-m", "supervisor.cli", "run", "--config", "/nonexistent.yaml"],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 2
    assert out.stderr.strip() == "supervisor: /nonexistent.yaml: no such configuration file"


def test_the_demo_imports_no_research_code():
    """`make demo` installs only the [sim] extra (no torch, SB3, gymnasium): the demo must not need them."""
    code = ("import json, sys, supervisor.tools.demo, supervisor.plot, supervisor.flightlog; "
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    heavy = [m for m in forbidden(json.loads(out.stdout)) if not m.startswith(("matplotlib", "numba", "sim_bridge"))]
    assert not heavy, heavy
