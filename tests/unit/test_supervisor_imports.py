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
