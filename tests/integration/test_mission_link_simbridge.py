"""The mission CLI's link (`mission.link`) against a real lock-step `sim-bridge`: how it finds home, and that
it never poses as the ground station ArduPilot's GCS failsafe watches.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from mission.link import VehicleLink
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]


def test_home_is_none_after_one_wait_then_found_once_the_origin_is_set() -> None:
    with SimBridge(lockstep=True, seed=2) as sim:
        conn = sim.connect()
        link = VehicleLink(conn, conn.target_system, 1)
        started = time.monotonic()
        assert link.home(timeout_s=1.5) is None  # simulated time is frozen at boot: no origin yet
        waited_s = time.monotonic() - started
        # asked for together: one window of 1.5 s (the earlier code waited 1.5 s for each message, 3 s)
        assert 1.5 <= waited_s < 2.7, waited_s

        sim.advance(conn, 2.0)  # the boot sets the EKF origin, and home with it, at 1.5 s
        home = link.home(timeout_s=10.0)
        assert home is not None
        assert (home.lat_deg, home.lon_deg) == pytest.approx((-35.363262, 149.165237), abs=1e-6)


def test_a_mission_upload_does_not_arm_the_gcs_failsafe(tmp_path: Path) -> None:
    """FS_GCS_ENABLE 1 watches HEARTBEATs from SYSID_MYGCS (255, the CLI's default id) once it has heard one:
    a CLI that sent them would, FS_GCS_TIMEOUT (5 s) after it exits, put the vehicle in GCS failsafe (RTL or
    LAND in flight; on the ground "PreArm: GCS failsafe on" until a GCS comes back)."""
    parm = tmp_path / "fs.parm"
    parm.write_text("FS_GCS_ENABLE,1\n")
    with SimBridge("--params", str(parm), lockstep=True, seed=3) as sim:
        conn = sim.connect(source_system=200)  # an observer that is not SYSID_MYGCS
        sim.advance(conn, 2.0)  # home is set at 1.5 s
        up = subprocess.run([sys.executable, "-m", "mission.cli", "upload", str(REPO / "mission/examples/square.yaml"),
                             "--connect", sim.client_url(0), "--heartbeat-timeout", "30"],
                            capture_output=True, text=True, timeout=90, cwd=REPO)
        assert up.returncode == 0, up.stderr
        messages = sim.advance(conn, 12.0)  # well past FS_GCS_TIMEOUT after the CLI's last message
        texts = [m.text for m in messages if m.get_type() == "STATUSTEXT"]
        assert not [t for t in texts if "Failsafe" in t], texts
        heartbeats = [m for m in messages if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        assert heartbeats and heartbeats[-1].system_status != 5, "the vehicle is in failsafe (system_status CRITICAL)"
        assert "GCS failsafe" not in sim.log_text()
