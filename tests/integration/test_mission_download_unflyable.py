"""`mission download` of a vehicle mission the supervisor cannot fly, against a real sim-bridge over loopback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mission.mavlink_items import WireItem, degrees_to_e7
from mission.transfer import MissionClient
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]
HOME = (-35.3632621, 149.1652374, 584.09)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission.cli", *args, "--heartbeat-timeout", "30", "--retries", "10",
                           "--quiet"], capture_output=True, text=True, timeout=90, cwd=REPO)


def _wp(seq: int, north_deg: float) -> WireItem:
    return WireItem.from_int(seq, 6, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, degrees_to_e7(HOME[0] + north_deg),
                             degrees_to_e7(HOME[1]), 10.0)


def test_a_mission_with_a_loop_downloads_to_waypoints_as_the_vehicle_holds_it(tmp_path: Path) -> None:
    """A survey flown twice with DO_JUMP is a normal ArduPilot mission (uploaded by QGC or Mission Planner):
    `mission download -o backup.waypoints` refused to write it ('seq 3: MAV_CMD_DO_JUMP (177) cannot be flown by
    the supervisor'), so the vehicle's mission could not be saved at all. It is now written item for item, as
    MAVProxy's `wp save` does, with a note that the supervisor cannot fly it; a .yaml target is still refused."""
    items = [WireItem.from_int(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, degrees_to_e7(HOME[0]), degrees_to_e7(HOME[1]),
                               HOME[2]),
             _wp(1, 0.0001), _wp(2, 0.0002),
             WireItem.from_int(3, 2, 177, 0, 1, 1.0, 2.0, 0.0, 0.0, 0, 0, 0.0),  # DO_JUMP to seq 1, twice
             WireItem.from_int(4, 2, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)]
    items[1].current = 1
    with SimBridge(speedup=5.0, seed=21) as sim:
        conn = sim.connect(timeout_s=30.0)
        MissionClient(conn, item_timeout_s=1.0, retries=10, deadline_s=60).upload_items(items)
        url = sim.client_url(0)
        backup = tmp_path / "backup.waypoints"
        down = _cli("--json", "download", "--connect", url, "-o", str(backup))
        assert down.returncode == 0, down.stderr
        reply = json.loads(down.stdout)
        assert reply["ok"] and reply["item_count"] == 4 and reply["flyable"] is False
        assert "seq 3: MAV_CMD_DO_JUMP (177) cannot be flown by the supervisor" in reply["reason"]
        assert "written as the vehicle holds it, but the supervisor cannot fly it" in down.stderr
        rows = [line.split("\t") for line in backup.read_text().splitlines()[1:]]
        assert [int(r[3]) for r in rows] == [16, 16, 16, 177, 20]
        assert [float(v) for v in rows[3][4:6]] == [1.0, 2.0]  # the jump's target and repeat count
        assert float(rows[2][8]) == (degrees_to_e7(HOME[0] + 0.0002)) / 1e7

        as_yaml = tmp_path / "backup.yaml"
        refused = _cli("download", "--connect", url, "-o", str(as_yaml))
        assert refused.returncode == 1 and not as_yaml.exists()
        assert refused.stderr.strip().splitlines()[-1].startswith(
            "mission: error: system 1: seq 3: MAV_CMD_DO_JUMP (177) cannot be flown by the supervisor")
        assert "`mission download -o FILE.waypoints` (without --local) writes this mission" in refused.stderr


def test_clear_refused_while_flying_the_mission_in_auto_says_why() -> None:
    """AP_Mission::clear refuses while the mission runs, so MISSION_CLEAR_ALL in AUTO is answered
    MAV_MISSION_ERROR; `mission clear` said only 'clear refused by the vehicle: MAV_MISSION_ERROR'."""
    import pytest

    from mission.transfer import MissionTransferError
    from tests.interop.mavdriver import AUTO, GUIDED, MAV_RESULT_ACCEPTED, Driver

    with SimBridge(lockstep=True, seed=22) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        drv.run_until(lambda: drv.last("HOME_POSITION") and drv.position(), 90.0, "home and the position estimate")
        home = drv.last("HOME_POSITION")
        items = [WireItem.from_int(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, home.latitude, home.longitude, 0.0),
                 WireItem.from_int(1, 6, 22, 1, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 5.0),
                 WireItem.from_int(2, 6, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, home.latitude + 3000, home.longitude, 5.0)]
        client = MissionClient(drv.conn, item_timeout_s=1.0, retries=5, deadline_s=30)
        client.upload_items(items)
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.arm_when_ready()
        assert drv.set_mode(AUTO).result == MAV_RESULT_ACCEPTED
        drv.run_for(2.0)
        with pytest.raises(MissionTransferError) as info:
            client.clear()
        assert str(info.value) == (
            "clear refused by the vehicle: MAV_MISSION_ERROR (ArduPilot refuses MISSION_CLEAR_ALL while it flies the "
            "mission in AUTO, AP_Mission::clear, and while an upload is in progress: leave AUTO, or let the upload "
            "end, and clear again; the mission is unchanged)")
        assert len(client.download_items()) == 3  # unchanged, as the message says
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        client.clear()  # out of AUTO it clears
        assert len(client.download_items()) == 1
