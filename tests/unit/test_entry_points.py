"""The commands as an installed package offers them: `python -m supervisor|mission|sim_bridge` work like the
console scripts, a missing optional dependency (numba, the simulator's) is one line and exit 2, and
pyproject.toml uses the license form setuptools does not warn about."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# an interpreter in which numba cannot be imported (as on a companion-computer install without the [sim] extra)
NO_NUMBA = "import runpy, sys; sys.modules['numba'] = None; sys.argv[0] = {prog!r}; runpy.run_module({mod!r}, " \
           "run_name='__main__', alter_sys=True)"


def _run(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout_s, cwd=REPO)


@pytest.mark.parametrize(("module", "prog"), [("supervisor", "supervisor"), ("mission", "mission"),
                                              ("sim_bridge", "sim-bridge")])
def test_python_dash_m_is_the_console_script(module: str, prog: str) -> None:
    res = _run("-m", module, "--help")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"usage: {prog} ")
    bad = _run("-m", module, "--no-such-flag")
    assert bad.returncode == 2 and f"{prog}: error:" in bad.stderr


@pytest.mark.parametrize("args", [["--help"], ["--listen", "tcp:127.0.0.1:9"]])
def test_sim_bridge_without_numba_is_one_line_and_exit_2(args: list[str]) -> None:
    res = _run("-c", NO_NUMBA.format(prog="sim-bridge", mod="sim_bridge"), *args)
    assert res.returncode == 2, res.stderr
    assert res.stderr == "sim-bridge: the simulator needs numba, which this install leaves out: " \
                         "pip install 'rl-supervisor[sim]'\n"
    assert "Traceback" not in res.stderr and res.stdout == ""


def test_the_daemon_and_mission_commands_need_no_numba() -> None:
    for mod, prog in (("supervisor", "supervisor"), ("mission", "mission")):
        res = _run("-c", NO_NUMBA.format(prog=prog, mod=mod), "--help")
        assert res.returncode == 0 and res.stdout.startswith(f"usage: {prog} "), res.stderr


def test_research_commands_without_torch_are_one_line_and_exit_2(tmp_path: Path) -> None:
    """On a daemon or demo install (no [train] extra) `supervisor train` says what to install, without a
    traceback; its --help still works."""
    hide = "import sys; sys.modules.update(dict.fromkeys(['torch', 'stable_baselines3', 'gymnasium'])); "
    run = hide + "sys.argv[0] = 'supervisor'; from supervisor.cli import main; sys.exit(main())"
    model = tmp_path / "m.zip"
    res = _run("-c", run, "train", "-o", str(model), "--timesteps", "10")
    assert res.returncode == 2, res.stderr
    assert res.stderr == "supervisor train: needs torch, which this install leaves out: " \
                         "pip install 'rl-supervisor[train]'\n"
    assert not model.exists()
    assert _run("-c", run, "train", "--help").returncode == 0


def test_license_is_an_spdx_string_with_a_setuptools_that_takes_it() -> None:
    """`project.license` as a TOML table makes setuptools warn on every install; the SPDX string needs 77+."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert project["project"]["license"] == "MIT"
    requires = project["build-system"]["requires"]
    assert any(r.replace(" ", "").startswith("setuptools>=") and int(r.split(">=")[1].split(".")[0]) >= 77
               for r in requires), requires
