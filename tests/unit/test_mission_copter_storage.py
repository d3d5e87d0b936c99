"""What ArduCopter keeps of an uploaded item (AP_Mission's Mission_Command round trip), and what follows from it:
an upload verified by download accepts the stored form, and the operator is told what a file loses."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from mission.copter_storage import copter_losses, copter_stored
from mission.formats import load_mission
from mission.mavlink_items import WireItem, mission_to_wire
from mission.transfer import compare_uploaded


def item(command: int, *params: float, frame: int = 6, x: int = -353631620, y: int = 1491652374,
         z: float = 10.0, seq: int = 1) -> WireItem:
    p = (*params, 0.0, 0.0, 0.0, 0.0)[:4]
    return WireItem.from_int(seq, frame, command, 0, 1, *p, x, y, z)


def stored(it: WireItem) -> tuple:
    s = copter_stored(it)
    return s.frame, s.param1, s.param2, s.param3, s.param4, *s.xy_int(), round(s.z, 4)


# (item as uploaded, what mission_cmd_to_mavlink_int serves back), each from AP_Mission's two conversions
CASES = [
    # NAV_WAYPOINT: p1 = param1 (uint16); no acceptance radius, pass radius or yaw on Copter
    (item(16, 2.9, 1.5, 3.0, 90.0), (3, 2.0, 0.0, 0.0, 0.0, -353631620, 1491652374, 10.0)),
    # NAV_LOITER_UNLIM: p1 = |param3| (uint16), direction in loiter_ccw
    (item(17, 0.0, 0.0, -5.7), (3, 0.0, 0.0, -5.0, 0.0, -353631620, 1491652374, 10.0)),
    # NAV_LOITER_TURNS: turns in the low byte, radius in the high byte (tens of metres beyond 255 m), xtrack bit
    (item(18, 2.5, 0.0, 305.0, 0.5), (3, 2.0, 0.0, 300.0, 1.0, -353631620, 1491652374, 10.0)),
    # NAV_LOITER_TIME: time uint16; only the radius's direction is kept
    (item(19, 5.0, 0.0, -8.0), (3, 5.0, 0.0, -1.0, 0.0, -353631620, 1491652374, 10.0)),
    # NAV_LAND: param4 answers 1 unless a negative yaw direction was sent
    (item(21, 0.0, 0.0, 0.0, 0.0), (3, 0.0, 0.0, 0.0, 1.0, -353631620, 1491652374, 10.0)),
    # NAV_RETURN_TO_LAUNCH: no location stored, frame 0 and zeros
    (item(20, frame=6), (0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)),
    # DO_CHANGE_SPEED in frame 2 (MISSION): frame 0, param4 unused
    (item(178, 1.0, 2.5, -1.0, 7.0, frame=2, x=0, y=0, z=0.0), (0, 1.0, 2.5, -1.0, 0.0, 0, 0, 0.0)),
    # DO_DIGICAM_CONTROL keeps its x (shooting command) and y (command id), not z
    (item(203, 0.0, 0.0, 0.0, 0.0, frame=2, x=1, y=4, z=3.0), (0, 0.0, 0.0, 0.0, 0.0, 1, 4, 0.0)),
    # DO_MOUNT_CONTROL stores pitch, roll, yaw only; DO_SET_CAM_TRIGG_DIST its distance and trigger flag
    (item(205, -30.0, 1.0, 45.0, 2.0, frame=2, x=0, y=0, z=0.0), (0, -30.0, 1.0, 45.0, 0.0, 0, 0, 0.0)),
    (item(206, 25.0, 3.0, 1.0, 4.0, frame=2, x=0, y=0, z=0.0), (0, 25.0, 0.0, 1.0, 0.0, 0, 0, 0.0)),
    # altitudes in whole centimetres, truncated; *_INT frames answer as 0 / 3
    (item(16, frame=5, z=600.126), (0, 0.0, 0.0, 0.0, 0.0, -353631620, 1491652374, 600.12)),
]


@pytest.mark.parametrize(("sent", "served"), CASES)
def test_copter_stored_is_ap_missions_round_trip(sent: WireItem, served: tuple) -> None:
    assert stored(sent) == pytest.approx(served)


def test_home_is_served_as_sent() -> None:
    home = item(16, 0.0, frame=0, z=584.09, seq=0)
    assert copter_stored(home) == home


def test_an_upload_verified_by_download_accepts_what_arducopter_keeps() -> None:
    sent = [item(16, frame=0, seq=0)] + [dataclasses.replace(it, seq=n + 1) for n, (it, _) in enumerate(CASES)]
    got = [copter_stored(it) for it in sent]
    assert compare_uploaded(sent, got) is None
    # ... and still catches what storage does not explain
    moved = list(got)
    moved[1] = dataclasses.replace(got[1], x=got[1].x + 10e-7)  # 10 degE7
    assert compare_uploaded(sent, moved) == "seq 1: position differs"
    other_hold = list(got)
    other_hold[1] = dataclasses.replace(got[1], param1=7.0)
    assert "param1 7.0 on the vehicle, 2.9 sent" in compare_uploaded(sent, other_hold)
    other_command = list(got)
    other_command[6] = dataclasses.replace(got[6], command=21)
    assert "command/frame 21/0 on the vehicle, 20/6 sent" in compare_uploaded(sent, other_command)


def test_the_operator_is_told_what_a_file_loses_on_arducopter(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("version: 1\nitems:\n"
                    "  - {type: waypoint, north_m: 10, east_m: 0, acceptance_radius_m: 2, hold_s: 2.5}\n"
                    "  - {type: loiter_time, hold_s: 4, loiter_radius_m: -3}\n"
                    "  - {type: waypoint, north_m: 0, east_m: 0, hold_s: 3}\n")
    report = copter_losses(load_mission(path))
    assert report is not None and report.startswith("ArduCopter stores 3 values of this mission differently")
    assert "seq 1 MAV_CMD_NAV_WAYPOINT (16) param1 2.5 -> 2 (hold time: ArduCopter keeps whole seconds)" in report
    assert "param2 2 -> 0 (acceptance radius: ArduCopter keeps none; the daemon flies flight.acceptance_radius_m)" \
        in report
    assert "seq 2 MAV_CMD_NAV_LOITER_TIME (19) param3 -3 -> -1" in report
    assert "param1 4" not in report and "seq 3" not in report  # whole seconds and defaults lose nothing


def test_the_shipped_examples_lose_nothing() -> None:
    repo = Path(__file__).resolve().parents[2]
    for name in ("square.yaml", "langley.yaml"):
        mission = load_mission(repo / "mission" / "examples" / name)
        assert copter_losses(mission) is None
        sent = mission_to_wire(mission, home=None) if mission.origin else None
        if sent:
            assert compare_uploaded(sent, [copter_stored(it) for it in sent]) is None


def test_a_mission_too_long_to_upload_gets_no_loss_note_but_still_loads() -> None:
    """10 000 items with a speed change each need 20 001 MAVLink items: `show` must still work (the upload
    refuses it with its own message), so the note has nothing to say rather than raising."""
    from mission.model import ItemKind, Mission, MissionItem

    items = [MissionItem(ItemKind.WAYPOINT, ned_m=(float(n % 7), 0.0, -10.0), speed_mps=2.0) for n in range(10_000)]
    assert copter_losses(Mission(items=items)) is None
