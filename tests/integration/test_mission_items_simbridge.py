"""Mission items an operator really uploads, through the `mission` CLI to a real `sim-bridge` and back:
camera, ROI, gimbal, speed and delay items go up and come back exactly; the CLI names the items the
supervisor does not execute; a path-changing item is refused before the vehicle is touched."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

from mission.copter_storage import STORED_IN_LOCATION
from mission.formats import load_mission
from mission.legs import mission_legs
from mission.link import VehicleLink
from mission.mavlink_items import unexecuted_items, wire_to_mission
from mission.model import ItemKind
from mission.transfer import MissionClient
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]

#: A Mission Planner file as saved on Windows: UTF-8 BOM, CRLF, home at seq 0 (current 1), a blank last line.
ROWS = [
    "0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.090000\t1",
    "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1",
    "2\t0\t3\t178\t1\t4\t-1\t0\t0\t0\t0\t1",  # DO_CHANGE_SPEED 4 m/s ...
    "3\t0\t3\t203\t0\t0\t0\t0\t1\t0\t0\t1",  # ... before a camera shot (x = 1: shoot)
    "4\t0\t3\t16\t2\t0\t0\t0\t-35.363100\t149.165237\t10\t1",
    "5\t0\t3\t201\t0\t0\t0\t0\t-35.363200\t149.165400\t2\t1",  # ROI
    "6\t0\t3\t93\t3\t-1\t-1\t-1\t0\t0\t0\t1",  # NAV_DELAY 3 s
    "7\t0\t2\t1000\t-30\t10\t0\t0\t0\t0\t0\t1",  # gimbal pitch/yaw
    "8\t0\t3\t16\t0\t0\t0\t0\t-35.363100\t149.165400\t12\t1",
    "9\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1",
]


def _run_cli(*args: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess[str]:
    link = ("--heartbeat-timeout", "30", "--retries", "10") if "--connect" in args else ()
    return subprocess.run([sys.executable, "-m", "mission.cli", *args, *link], capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO)


def test_payload_items_go_up_and_come_back_and_are_named_as_not_executed(tmp_path: Path) -> None:
    source = tmp_path / "survey.waypoints"
    source.write_bytes(b"\xef\xbb\xbf" + ("QGC WPL 110\r\n" + "\r\n".join(ROWS) + "\r\n\r\n").encode())
    mission = load_mission(source)
    with SimBridge(speedup=5.0, seed=11) as sim:
        url = sim.client_url(0)
        up = _run_cli("upload", str(source), "--connect", url)
        assert up.returncode == 0, up.stderr
        notes = [line for line in up.stderr.splitlines() if line.startswith("mission: note:")]
        assert len(notes) == 1 and "3 mission items are not executed by the supervisor" in notes[0]
        for named in ("seq 3 MAV_CMD_DO_DIGICAM_CONTROL (203): camera", "seq 5 MAV_CMD_DO_SET_ROI (201)",
                      "seq 7 MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (1000): gimbal"):
            assert named in notes[0]
        assert "uploaded" in up.stdout and "10 items" in up.stdout  # home + 9: nothing dropped

        conn = sim.connect(timeout_s=30.0)
        home = VehicleLink(conn, 1, 1).home(timeout_s=30.0)
        assert home is not None
        items = MissionClient(conn, item_timeout_s=1.0, retries=10, deadline_s=60).download_items()
        assert [(i.seq, i.command) for i in items] == [(n, int(row.split("\t")[3])) for n, row in enumerate(ROWS)]
        assert items[3].xy_int() == (1, 0)  # the camera's "shoot", not scaled as a latitude
        assert items[5].xy_int() == (-353632000, 1491654000)  # the ROI's location, degE7
        back = wire_to_mission(items)
        # what ArduCopter keeps (mission.copter_storage.copter_stored): the same items, the DO items (stored without
        # a location) served in frame 0; seq 0 is the vehicle's own home, as on ArduPilot
        kept = [dataclasses.replace(item, frame=0)
                if item.kind is ItemKind.COMMAND and item.command not in STORED_IN_LOCATION else item
                for item in mission.items]
        assert [item.frame for item in kept if item.kind is ItemKind.COMMAND] == [0, 3, 0]  # camera, ROI, gimbal
        assert back.items == kept
        assert unexecuted_items(back) == unexecuted_items(mission)
        start = [0.0, 0.0, 0.0]
        assert [(leg.item_seq, leg.hold_s, leg.speed_mps) for leg in mission_legs(back, start_ned_m=start)] == \
            [(1, 0.0, 3.0), (4, 2.0, 4.0), (6, 3.0, 4.0), (8, 0.0, 4.0)]

        out = tmp_path / "down.waypoints"
        down = _run_cli("download", "--connect", url, "-o", str(out), "--quiet")
        assert down.returncode == 0, down.stderr
        assert "3 mission items are not executed by the supervisor" in down.stderr
        assert load_mission(out).items == kept


def test_a_loop_is_refused_before_the_vehicle_is_touched(tmp_path: Path) -> None:
    looped = tmp_path / "loop.waypoints"
    rows = ROWS[:5] + ["5\t0\t2\t177\t4\t2\t0\t0\t0\t0\t0\t1", "6\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1"]
    looped.write_text("QGC WPL 110\n" + "\n".join(rows) + "\n")
    with SimBridge(speedup=5.0, seed=12) as sim:
        url = sim.client_url(0)
        up = _run_cli("upload", str(looped), "--connect", url)
        assert up.returncode == 1
        assert up.stderr.strip().splitlines()[-1] == (
            f"mission: error: {looped}: item 5: MAV_CMD_DO_JUMP (177) cannot be flown by the supervisor: it jumps "
            "back to repeat earlier items (a loop); write the repeated items out in order instead")
        conn = sim.connect(timeout_s=30.0)
        assert len(MissionClient(conn, item_timeout_s=1.0, retries=10, deadline_s=60).download_items()) == 1


def test_sim_bridge_keeps_of_an_item_what_arducopter_keeps() -> None:
    """AP_Mission's round trip, as a real ArduCopter downloads it: a waypoint keeps its hold in whole seconds and no
    acceptance radius or yaw, an RTL comes back in frame 0 with no position, a LOITER_TIME only its direction."""
    from mission.mavlink_items import WireItem

    home = WireItem.from_int(0, 0, 16, 0, 1, 0, 0, 0, 0, -353632621, 1491652374, 584.09)
    sent = [home,
            WireItem.from_int(1, 6, 16, 1, 1, 2.9, 1.5, 0.0, 90.0, -353631620, 1491652374, 10.0),
            WireItem.from_int(2, 6, 19, 0, 1, 4.0, 0.0, -6.0, 0.0, -353631620, 1491653374, 10.0),
            WireItem.from_int(3, 6, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)]
    with SimBridge(speedup=5.0, seed=3) as sim:
        client = MissionClient(sim.connect(timeout_s=30.0), item_timeout_s=1.0, retries=10, deadline_s=60)
        client.upload_items(sent)
        got = client.download_items()
    fields = [(i.frame, i.param1, i.param2, i.param3, i.param4, *i.xy_int(), round(i.z, 3)) for i in got[1:]]
    assert fields == [(3, 2.0, 0.0, 0.0, 0.0, -353631620, 1491652374, 10.0),
                      (3, 4.0, 0.0, -1.0, 0.0, -353631620, 1491653374, 10.0),
                      (0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)]
    assert wire_to_mission(got).items[0].acceptance_radius_m is None  # so the daemon flies its configured one
