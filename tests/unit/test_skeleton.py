"""The three console entry points exist and answer --help."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["supervisor.cli", "mission.cli", "sim_bridge.cli"])
def test_cli_help(module: str) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout
