"""The benchmark entry points answer --help (and refuse an unknown flag) instead of starting a measurement."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["supervisor.tools.bench", "supervisor.tools.learning_bench",
                                    "sim_bridge.tools.bench", "sim_bridge.tools.endpoint_bench",
                                    "mission.tools.bench"])
def test_bench_help_prints_usage_and_measures_nothing(module):
    res = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("usage:"), res
    res = subprocess.run([sys.executable, "-m", module, "--no-such-flag"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "unrecognized arguments" in res.stderr, res
