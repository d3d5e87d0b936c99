"""The three console entry points exist, answer --help with their commands, and refuse nonsense in one line."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module, prog, words", [
    ("supervisor.cli", "supervisor", ["run", "status", "fly", "abort", "land"]),
    ("mission.cli", "mission", ["validate", "show", "convert", "upload", "download"]),
    ("sim_bridge.cli", "sim-bridge", ["--listen", "--wind", "--speedup", "--lockstep", "--seed"]),
])  # fmt: skip
def test_cli_help(module: str, prog: str, words: list[str]) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {prog} ")
    missing = [w for w in words if w not in out.stdout]
    assert not missing, (missing, out.stdout)
    bad = subprocess.run([sys.executable, "-m", module, "--no-such-option"], capture_output=True, text=True,
                         timeout=60)
    last = bad.stderr.strip().splitlines()[-1]
    assert bad.returncode == 2 and last.startswith(f"{prog}: error: "), bad
    assert "--no-such-option" in last, last  # the bad option is named (not "COMMAND is required")
