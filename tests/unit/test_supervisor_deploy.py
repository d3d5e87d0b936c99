"""Deployment files: the systemd unit's required settings (and systemd's own verdict when it is installed),
and install.sh in --dry-run mode."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _unit() -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    for line in (DEPLOY / "rl-supervisor.service").read_text().splitlines():
        if "=" in line and not line.startswith("#"):
            key, _, value = line.partition("=")
            settings.setdefault(key.strip(), []).append(value.strip())
    return settings


def test_unit_has_notify_watchdog_restart_and_hardening():
    u = _unit()
    assert u["Type"] == ["notify"]
    assert int(u["WatchdogSec"][0]) > 0
    assert u["Restart"] == ["on-failure"]
    assert u["User"] == ["rl-supervisor"]
    assert u["ProtectSystem"] == ["strict"]
    assert u["NoNewPrivileges"] == ["yes"]
    assert u["RuntimeDirectory"] == ["rl-supervisor"]  # /run/rl-supervisor holds the control socket
    assert "supervisor run --config /etc/rl-supervisor/config.yaml" in u["ExecStart"][0]
    assert u["RestartPreventExitStatus"] == ["2"]  # refused at start-up: a restart loop cannot help
    assert "char-ttyTHS rw" in u["DeviceAllow"]  # Jetson UARTs


def test_systemd_accepts_the_unit(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed on this machine")
    unit = tmp_path / "rl-supervisor.service"
    unit.write_text((DEPLOY / "rl-supervisor.service").read_text().replace(
        "/opt/rl-supervisor/venv/bin/supervisor", "/bin/true"))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    problems = [line for line in res.stderr.splitlines() if "rl-supervisor.service" in line]
    assert res.returncode == 0 and not problems, res.stderr


def test_install_script_dry_run():
    res = subprocess.run(["bash", str(DEPLOY / "install.sh"), "--dry-run", "--serial", "/dev/ttyS0", "--baud", "57600"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "+ useradd --system" in out or "rl-supervisor" in out
    assert "/opt/rl-supervisor/venv/bin/pip install" in out
    assert "Device = /dev/ttyS0" in out and "Baud = 57600" in out
    assert "Address = 127.0.0.1" in out and "Port = 14550" in out
    assert "+ systemctl enable --now rl-supervisor.service" in out
    # the operator's commands on PATH, and the policies where the example config's comment points
    assert "+ ln -sf /opt/rl-supervisor/venv/bin/supervisor /usr/local/bin/supervisor" in out
    assert "/usr/share/rl-supervisor/policies/" in out and "wind_5n_90.npz" in out
    assert "SUDO_USER" not in out


def test_install_script_adds_the_invoking_operator_to_the_group():
    res = subprocess.run(["bash", str(DEPLOY / "install.sh"), "--dry-run"], capture_output=True, text=True,
                         timeout=60, env={**os.environ, "SUDO_USER": "pilot"})
    assert res.returncode == 0, res.stderr
    assert "+ usermod -aG rl-supervisor pilot" in res.stdout and "log in again" in res.stdout


def test_install_script_options_need_values():
    res = subprocess.run(["bash", str(DEPLOY / "install.sh"), "--dry-run", "--serial"], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and "--serial needs a value" in res.stderr


def test_install_script_refuses_unknown_options():
    res = subprocess.run(["bash", str(DEPLOY / "install.sh"), "--frobnicate"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "unknown option --frobnicate" in res.stderr


def test_readme_shows_the_mavlink_router_config_install_writes():
    """docs/deploying.md (moved out of the README) quotes the example mavlink-router config install.sh writes."""
    if Path("/etc/mavlink-router/main.conf").exists():
        pytest.skip("install.sh keeps an existing /etc/mavlink-router/main.conf and prints nothing of it")
    res = subprocess.run(["bash", str(DEPLOY / "install.sh"), "--dry-run"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    written = res.stdout.split("+ write /etc/mavlink-router/main.conf (mode 0644, owner root:root):\n", 1)[1]
    written = "\n".join(line.removeprefix("    ") for line in written.split("\n+ ", 1)[0].splitlines())
    readme = (DEPLOY.parent / "docs" / "deploying.md").read_text()
    section = readme[readme.index("# Deploying on a companion computer"):]
    quoted = section[section.index("```ini\n") + len("```ini\n"):]
    assert quoted[:quoted.index("```")].strip() == written.strip()
