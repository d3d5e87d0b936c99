"""The daemon's flight path never imports torch, SB3, gymnasium, numba or sim_bridge (checked in a fresh
interpreter, after importing everything `supervisor run` uses and building its parser)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

FORBIDDEN = ("torch", "stable_baselines3", "gymnasium", "numba", "sim_bridge", "matplotlib")

SCRIPT = """
import json, sys
import supervisor.cli as cli
import supervisor.daemon, supervisor.executor, supervisor.link, supervisor.vehicle, supervisor.telemetry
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
print(json.dumps(sorted(m.split(".")[0] for m in sys.modules)))
"""


def test_daemon_path_imports_nothing_heavy():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout))
    assert not loaded & set(FORBIDDEN), f"daemon path imported {sorted(loaded & set(FORBIDDEN))}"


def test_run_with_a_missing_config_fails_with_one_line():
    out = subprocess.run([sys.executable, "-m", "supervisor.cli", "run", "--config", "/nonexistent.yaml"],
                         capture_output=True, text=True, timeout=60, cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 2
    assert out.stderr.strip() == "supervisor: /nonexistent.yaml: no such configuration file"
