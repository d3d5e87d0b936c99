"""What the operator's manual (README and docs/) says the commands do, checked against the real processes.

Each test runs the real CLI (`supervisor`, `sim-bridge`) as a subprocess on loopback only; none needs the
simulator's physics to run for long, so each takes a few seconds at most.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.daemonproc import REPO_ROOT, run_cli


def _sim_bridge(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sim_bridge.cli", *args], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=timeout_s)


def test_bad_link_url_in_config_names_file_and_field(tmp_path: Path) -> None:
    """docs/configuration.md: an error names the file, the field and what was expected; a bad `link.url` said
    only "bad link URL 'bogus'" (neither the file nor the field)."""
    cfg = tmp_path / "config.yaml"
    cfg.write_text(f"link:\n  url: bogus\ncontrol:\n  socket: {tmp_path / 'c.sock'}\n"
                   f"log:\n  flight_dir: {tmp_path / 'flights'}\n")
    res = run_cli("run", "--config", str(cfg), timeout_s=30)
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"supervisor: {cfg}: link.url: "), res.stderr
    assert "'bogus'" in lines[0] and "udpout:HOST:PORT" in lines[0], res.stderr
    assert not (tmp_path / "c.sock").exists()


def test_bad_connect_url_names_the_flag(tmp_path: Path) -> None:
    """`supervisor run --connect URL` overrides link.url: a bad one is named as the flag's, not the file's."""
    cfg = tmp_path / "config.yaml"
    cfg.write_text(f"control:\n  socket: {tmp_path / 'c.sock'}\nlog:\n  flight_dir: {tmp_path / 'flights'}\n")
    res = run_cli("run", "--config", str(cfg), "--connect", "foo:1", timeout_s=30)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.strip() == ("supervisor: --connect: bad link URL 'foo:1': expected udpin:HOST:PORT, "
                                  "udpout:HOST:PORT, tcp:HOST:PORT or /dev/DEVICE:BAUD"), res.stderr


def test_sim_bridge_negative_seed_is_a_usage_error() -> None:
    """`sim-bridge --seed N` (docs/sitl-compatibility.md; --help: exit 2 on bad arguments): a negative seed ended
    in a numpy traceback ("ValueError: expected non-negative integer") with exit code 1 after start-up."""
    res = _sim_bridge("--listen", "tcp:127.0.0.1:0", "--seed", "-1")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    assert res.stderr.strip().splitlines()[-1] == ("sim-bridge: error: argument --seed: expected a whole number >= 0, "
                                                   "got '-1' (the gust generator's seed)"), res.stderr


def test_config_range_errors_state_the_upper_bound(tmp_path: Path) -> None:
    """docs/configuration.md: an error says what was expected. `log.telemetry_every: 5000` was refused with
    "expected an integer >= 1, got 5000" (5000 is >= 1: the check's upper bound, 1000, was not named); likewise
    policy.steps_u (at most 100000) and log.keep_flights (at most 1000000)."""
    cases = {("log", "telemetry_every", 5000): "log.telemetry_every: expected an integer >= 1 (at most 1000), got 5000",
             ("policy", "steps_u", 200000): "policy.steps_u: expected an integer >= 1 (at most 100000), got 200000",
             ("log", "keep_flights", 2000000):
                 "log.keep_flights: expected an integer >= 0 (at most 1000000), got 2000000"}
    for (section, key, value), expected in cases.items():
        cfg = tmp_path / f"{key}.yaml"
        cfg.write_text(f"{section}:\n  {key}: {value}\n")
        res = run_cli("run", "--config", str(cfg), timeout_s=30)
        assert res.returncode == 2, res.stdout + res.stderr
        assert res.stderr.strip() == f"supervisor: {cfg}: {expected}", res.stderr


def test_supervisor_help_names_arguments_as_the_readme_does() -> None:
    """docs/configuration.md: "`supervisor run` also takes `--connect URL`, `--policy FILE`, `--socket PATH`,
    `--flight-dir DIR`";
    the control commands take "`--socket PATH` or `--config FILE`". --help showed argparse's CONNECT, POLICY,
    SOCKET, FLIGHT_DIR and CONFIG instead."""
    run_help = run_cli("run", "--help")
    assert run_help.returncode == 0, run_help.stderr
    for text in ("--config FILE", "--connect URL", "--policy FILE", "--socket PATH", "--flight-dir DIR"):
        assert text in run_help.stdout, run_help.stdout
    for command in ("status", "fly", "abort", "land"):
        res = run_cli(command, "--help")
        assert res.returncode == 0, res.stderr
        assert "--config FILE" in res.stdout and "--socket PATH" in res.stdout, res.stdout
        assert "/etc/rl-supervisor/config.yaml" in res.stdout.replace("rl-\n", "rl-").replace(" ", ""), res.stdout
