"""What the README (the operator's manual) says the commands do, checked against the real processes.

Each test runs the real CLI (`supervisor`, `sim-bridge`) as a subprocess on loopback only; none needs the
simulator's physics to run for long, so each takes a few seconds at most.
"""

from __future__ import annotations

import subprocess
import sys

from tests.daemonproc import REPO_ROOT


def _sim_bridge(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sim_bridge.cli", *args], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=timeout_s)


def test_sim_bridge_negative_seed_is_a_usage_error() -> None:
    """`sim-bridge --seed N` (README "Use it like SITL"; --help: exit 2 on bad arguments): a negative seed ended
    in a numpy traceback ("ValueError: expected non-negative integer") with exit code 1 after start-up."""
    res = _sim_bridge("--listen", "tcp:127.0.0.1:0", "--seed", "-1")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    assert res.stderr.strip().splitlines()[-1] == ("sim-bridge: error: argument --seed: '-1' must be >= 0 "
                                                   "(the gust generator's seed)"), res.stderr
