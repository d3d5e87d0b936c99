"""Every MAV_CMD a Copter mission can carry: flown as ArduCopter flies it, carried and reported as not executed,
or refused by seq and command (never dropped, never flown as something else)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mission.formats import loads_mission
from mission.gcs_formats import dumps_waypoints, loads_waypoints
from mission.legs import mission_legs
from mission.mavlink_items import (
    WireItem,
    mission_to_wire,
    unexecuted_items,
    unexecuted_report,
    wire_to_mission,
)
from mission.mavlink_vocab import CARRIED_COMMANDS, REFUSED_COMMANDS
from mission.model import ItemKind, MissionError, MissionItem
from mission.yaml_format import dumps_yaml, loads_yaml
from tests.unit.mavlink_wire import over_mavlink

HOME = (-35.3632621, 149.1652374, 584.09)
WP1 = (-35.3630, 149.1652374, 10.0)  # ~29 m north of home
WP2 = (-35.3630, 149.1655, 10.0)


def _w(seq: int, command: int, frame: int = 3, params: tuple = (0, 0, 0, 0), xyz: tuple = (0.0, 0.0, 0.0)) -> WireItem:
    return WireItem(seq, frame, command, 0, 1, *(float(p) for p in params), *(float(v) for v in xyz))


def _mission(*middle: tuple) -> list[WireItem]:
    """home, take-off to 10 m, WP1, the given (command, frame, params, xyz) items, WP2, RTL."""
    wire = [_w(0, 16, 0, xyz=HOME), _w(1, 22, 3, xyz=(0, 0, 10)), _w(2, 16, 3, xyz=WP1)]
    for command, frame, params, xyz in middle:
        wire.append(_w(len(wire), command, frame, params, xyz))
    wire += [_w(len(wire), 16, 3, xyz=WP2), _w(len(wire) + 1, 20, 3)]
    return wire


def _legs(wire: list[WireItem]) -> list[tuple[int, tuple, float, float | None]]:
    legs = mission_legs(wire_to_mission(wire), start_ned_m=[0.0, 0.0, 0.0])
    return [(leg.item_seq, tuple(np.round(leg.target_ned_m, 6)), leg.hold_s, leg.speed_mps) for leg in legs]


# --- carried DO/CONDITION items -----------------------------------------------------------------------------

CARRIED_CASES = [
    (112, 2, (5, 0, 0, 0), (0, 0, 0)),  # CONDITION_DELAY 5 s
    (114, 2, (10, 0, 0, 0), (0, 0, 0)),  # CONDITION_DISTANCE 10 m
    (115, 2, (90, 10, 1, 0), (0, 0, 0)),  # CONDITION_YAW 90 deg
    (181, 2, (0, 1, 0, 0), (0, 0, 0)),  # DO_SET_RELAY
    (182, 2, (0, 3, 2, 0), (0, 0, 0)),  # DO_REPEAT_RELAY
    (183, 2, (9, 1900, 0, 0), (0, 0, 0)),  # DO_SET_SERVO
    (184, 2, (9, 1900, 3, 1), (0, 0, 0)),  # DO_REPEAT_SERVO
    (189, 2, (0, 0, 0, 0), (0, 0, 0)),  # DO_LAND_START
    (195, 3, (0, 0, 0, 0), (-35.3631, 149.1653, 2)),  # DO_SET_ROI_LOCATION
    (197, 2, (0, 0, 0, 0), (0, 0, 0)),  # DO_SET_ROI_NONE
    (201, 3, (0, 0, 0, 0), (-35.3631, 149.1653, 2)),  # DO_SET_ROI
    (203, 2, (0, 0, 0, 0), (1, 0, 0)),  # DO_DIGICAM_CONTROL: x = 1 "shoot"
    (205, 2, (-45, 0, 0, 0), (0, 0, 2)),  # DO_MOUNT_CONTROL
    (206, 2, (25, 0, 1, 0), (0, 0, 0)),  # DO_SET_CAM_TRIGG_DIST
    (207, 2, (1, 0, 0, 0), (0, 0, 0)),  # DO_FENCE_ENABLE
    (211, 2, (1, 0, 0, 0), (0, 0, 0)),  # DO_GRIPPER release
    (600, 2, (7, 0, 0, 0), (0, 0, 0)),  # JUMP_TAG
    (1000, 2, (-30, 10, 0, 0), (0, 0, 0)),  # DO_GIMBAL_MANAGER_PITCHYAW
    (2000, 2, (0, 2, 10, 0), (0, 0, 0)),  # IMAGE_START_CAPTURE
]


@pytest.mark.parametrize("case", CARRIED_CASES, ids=[str(c[0]) for c in CARRIED_CASES])
def test_a_payload_item_is_kept_reported_and_leaves_the_path_alone(case: tuple) -> None:
    wire = _mission(case)
    mission = wire_to_mission(wire)
    item = mission.items[2]
    assert (item.kind, item.command, item.frame) == (ItemKind.COMMAND, case[0], case[1])
    assert unexecuted_items(mission) == [(3, case[0], CARRIED_COMMANDS[case[0]])]
    report = unexecuted_report(mission)
    assert report is not None and "seq 3 MAV_CMD_" in report and f"({case[0]})" in report
    path = [leg[1:] for leg in _legs(wire)]
    assert path == [leg[1:] for leg in _legs(_mission())]  # the same path (targets, holds, speeds) as without it
    # it goes up to the autopilot and comes back exactly as it was: wire, MISSION_ITEM_INT, YAML, .waypoints
    back = mission_to_wire(mission, upload=False)[3]
    assert (back.command, back.frame, back.param1, back.param2, back.param3, back.param4) == \
        (case[0], case[1], *map(float, case[2]))
    assert (back.x, back.y, back.z) == tuple(map(float, case[3]))
    assert wire_to_mission(over_mavlink(mission_to_wire(mission))) == mission
    assert loads_yaml(dumps_yaml(mission)) == mission
    assert loads_waypoints(dumps_waypoints(mission)) == mission


def test_x_y_that_are_not_a_location_go_unscaled_as_arducopter_reads_them() -> None:
    # AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT passes DIGICAM/GIMBAL x, y through; ROI x/y are degE7
    mission = wire_to_mission(_mission((203, 2, (0, 0, 0, 0), (1, 0, 0)),
                                       (201, 3, (0, 0, 0, 0), (-35.3631, 149.1653, 2))))
    ints = mission_to_wire(mission)
    assert (ints[3].command, *ints[3].xy_int()) == (203, 1, 0)
    assert (ints[4].command, *ints[4].xy_int()) == (201, -353631000, 1491653000)


def test_a_speed_change_before_a_camera_item_applies_to_the_next_leg_and_keeps_every_seq() -> None:
    wire = _mission((178, 2, (1, 4.5, -1, 0), (0, 0, 0)), (203, 2, (0, 0, 0, 0), (1, 0, 0)))
    mission = wire_to_mission(wire)
    assert [i.kind for i in mission.items][2:4] == [ItemKind.COMMAND, ItemKind.WAYPOINT]
    assert unexecuted_items(mission)[0][0] == 4  # the camera item's seq on the vehicle, after the speed change
    legs = _legs(wire)
    assert {speed for seq, _, _, speed in legs if seq == 5} == {4.5}  # WP2 is flown at the new speed
    assert [(w.seq, w.command) for w in mission_to_wire(mission)] == [(w.seq, w.command) for w in wire]


def test_two_speed_changes_in_a_row_are_both_kept() -> None:
    # before: the second overwrote the first, which vanished from the mission and shifted every later seq
    wire = _mission((178, 2, (1, 2.0, -1, 0), (0, 0, 0)), (178, 2, (1, 5.0, -1, 0), (0, 0, 0)))
    mission = wire_to_mission(wire)
    assert [(w.seq, w.command, w.param2) for w in mission_to_wire(mission)][3:6] == [(3, 178, 2.0), (4, 178, 5.0),
                                                                                   (5, 16, 0.0)]
    assert {speed for seq, _, _, speed in _legs(wire) if seq == 5} == {5.0}


def test_a_climb_speed_change_is_not_read_as_a_horizontal_speed() -> None:
    wire = _mission((178, 2, (2, 1.0, -1, 0), (0, 0, 0)))  # speed type 2: climb speed (ModeAuto::do_change_speed)
    mission = wire_to_mission(wire)
    assert mission.items[3].speed_mps is None and mission.items[2].command == 178
    assert {speed for seq, _, _, speed in _legs(wire) if seq == 4} == {3.0}  # the mission's speed, unchanged


# --- refused: they change the path in a way straight GUIDED legs cannot fly ---------------------------------

@pytest.mark.parametrize("command", sorted(REFUSED_COMMANDS))
def test_a_path_changing_item_is_refused_by_seq_and_command(command: int) -> None:
    with pytest.raises(MissionError, match=rf"^seq 3: MAV_CMD_\w+ \({command}\) cannot be flown by the supervisor: "):
        wire_to_mission(_mission((command, 3, (1, 2, 0, 0), WP2)))


@pytest.mark.parametrize("frame", [10, 11])
@pytest.mark.parametrize("command", [16, 17, 19, 21, 22])
def test_terrain_frames_are_refused_never_flown_as_relative(frame: int, command: int) -> None:
    wire = _mission()
    wire[2] = _w(2, command, frame, xyz=WP1)
    with pytest.raises(MissionError, match=rf"^seq 2: MAV_CMD_\w+ \({command}\) in frame {frame} \(altitude above "
                                           "terrain\\) cannot be flown"):
        wire_to_mission(wire)


def test_loiter_turns_is_refused_by_the_leg_planner_not_flown_to_its_centre() -> None:
    wire = _mission((18, 3, (2, 0, 5, 0), WP2))  # 2 turns, radius (param3) 5 m
    mission = wire_to_mission(wire)  # the file and the autopilot keep it (AUTO would circle) ...
    with pytest.raises(MissionError, match=r"^seq 3: MAV_CMD_NAV_LOITER_TURNS \(18\) circles its point \(2 turns at "
                                           "5 m\\)"):
        mission_legs(mission)  # ... but the supervisor's legs cannot fly a circle


def test_nothing_after_a_loiter_unlim_is_flown_so_such_a_mission_is_refused() -> None:
    # ModeAuto::verify_loiter_unlimited is always false: AUTO never reaches the items after it
    with pytest.raises(MissionError, match=r"^seq 3: MAV_CMD_NAV_LOITER_UNLIM \(17\) never completes .* seq 4 "
                                           r"\(MAV_CMD_NAV_WAYPOINT \(16\)\) after it would never be flown"):
        mission_legs(wire_to_mission(_mission((17, 3, (0, 0, 0, 0), WP2))))
    last = _mission()[:4] + [_w(4, 17, 3, xyz=WP1), _w(5, 203, 2, xyz=(1, 0, 0))]  # as the last nav item: flown
    assert _legs(last)[-1][0] == 4


# --- NAV_DELAY: a hold where the vehicle is -----------------------------------------------------------------

def test_nav_delay_seconds_is_a_hold_at_the_point_reached() -> None:
    wire = _mission((93, 2, (4.5, -1, -1, -1), (0, 0, 0)))
    mission = wire_to_mission(wire)
    assert (mission.items[2].kind, mission.items[2].hold_s) == (ItemKind.DELAY, 4.5)
    legs = _legs(wire)
    wp1_target = [t for seq, t, _, _ in legs if seq == 2][-1]
    assert [(t, hold) for seq, t, hold, _ in legs if seq == 3] == [(wp1_target, 4.5)]  # zero-length, held 4.5 s
    assert wire_to_mission(over_mavlink(mission_to_wire(mission))) == mission
    assert loads_yaml(dumps_yaml(mission)) == mission
    assert loads_waypoints(dumps_waypoints(mission)) == mission


def test_nav_delay_until_a_time_of_day_is_refused() -> None:
    with pytest.raises(MissionError, match=r"^seq 3: MAV_CMD_NAV_DELAY \(93\) until a UTC time of day"):
        wire_to_mission(_mission((93, 2, (-1, 14, 30, 0), (0, 0, 0))))


@pytest.mark.parametrize("fields", [{"hold_s": 0.0}, {"hold_s": 2.0, "alt_m": 5.0},
                                    {"hold_s": 2.0, "lat_deg": 1.0, "lon_deg": 2.0, "alt_m": 5.0}])
def test_a_delay_item_takes_a_positive_hold_and_no_position(fields: dict) -> None:
    with pytest.raises(MissionError, match="delay waits where the vehicle is"):
        MissionItem(kind=ItemKind.DELAY, **fields)


# --- bad command items ----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("fields", "message"), [
    ({"command": 16}, "not a command the mission carries"),
    ({"command": 177}, "not a command the mission carries"),
    ({"command": "203"}, "must be a MAV_CMD number"),
    ({"command": 203, "params": (1, 2, 3)}, "params needs 7 numbers"),
    ({"command": 203, "params": (1, 2, 3, 4, 5, 6, math.inf)}, "must be finite"),
    ({"command": 203, "frame": 300}, "frame must be a MAV_FRAME number"),
    ({"command": 203, "alt_m": 5.0}, "keeps its location in params"),
    ({"command": 203, "hold_s": 5.0}, "hold_s means nothing for a command item"),
])
def test_bad_command_items_are_refused(fields: dict, message: str) -> None:
    with pytest.raises(MissionError, match=message):
        MissionItem(kind=ItemKind.COMMAND, **fields)


def test_command_fields_on_a_waypoint_are_refused() -> None:
    with pytest.raises(MissionError, match="belong to 'command' items only"):
        MissionItem(kind=ItemKind.WAYPOINT, alt_m=10.0, command=203)
    with pytest.raises(MissionError, match="params belongs to 'command' items only"):
        loads_yaml("version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 2, params: [0, 0, 0, 0, 0, 0, 0]}\n")


def test_a_roi_whose_x_is_no_latitude_is_refused_as_arducopter_does() -> None:
    with pytest.raises(MissionError, match=r"seq 3: MAV_CMD_DO_SET_ROI \(201\): x/y 120.0, 10.0 are not a latitude"):
        wire_to_mission(_mission((201, 3, (0, 0, 0, 0), (120, 10, 0))))


def test_a_mission_item_message_of_a_camera_shot_keeps_x_unscaled() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    msg = mavlink.MAVLink_mission_item_message(1, 1, 3, 2, 203, 0, 1, 0, 0, 0, 0, 1.0, 0.0, 0.0)
    assert (WireItem.from_message(msg).x, WireItem.from_message(msg).y) == (1, 0)


# --- ground-station files as operators really have them -----------------------------------------------------

def _survey_plan() -> dict:
    simple = {"type": "SimpleItem", "autoContinue": True}
    return {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "geoFence": {"circles": [{"circle": {"center": [-35.363, 149.165], "radius": 50}, "inclusion": True}],
                     "polygons": [], "version": 2},
        "rallyPoints": {"points": [[-35.3631, 149.1651, 20], [-35.3632, 149.1651, 20]], "version": 2},
        "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "hoverSpeed": 5, "cruiseSpeed": 15,
                    "plannedHomePosition": list(HOME),
                    "items": [
                        {**simple, "command": 22, "frame": 3, "doJumpId": 1, "params": [0, 0, 0, None, 0, 0, 10]},
                        {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
                         "polygon": [[-35.3630, 149.1650], [-35.3630, 149.1653], [-35.3628, 149.1653]],
                         "TransectStyleComplexItem": {"version": 2, "CameraCalc": {}, "Items": [
                             {**simple, "command": 16, "frame": 3, "doJumpId": 2,
                              "params": [0, 0, 0, None, -35.3630, 149.1650, 20]},
                             {**simple, "command": 206, "frame": 2, "doJumpId": 3, "params": [5, 0, 1, 0, 0, 0, 0]},
                             {**simple, "command": 16, "frame": 3, "doJumpId": 4,
                              "params": [0, 0, 0, None, -35.3630, 149.1653, 20]},
                             {**simple, "command": 206, "frame": 2, "doJumpId": 5, "params": [0, 0, 1, 0, 0, 0, 0]},
                         ]}},
                        {**simple, "command": 20, "frame": 2, "doJumpId": 6, "params": [0, 0, 0, 0, 0, 0, 0]},
                    ]},
    }


def test_a_qgc_survey_is_read_as_the_items_qgc_saved_and_uploads() -> None:
    mission = loads_mission(json.dumps(_survey_plan()), "survey.plan")
    kinds = [(i.kind, i.command) for i in mission.items]
    assert kinds == [(ItemKind.TAKEOFF, None), (ItemKind.WAYPOINT, None), (ItemKind.COMMAND, 206),
                     (ItemKind.WAYPOINT, None), (ItemKind.COMMAND, 206), (ItemKind.RTL, None)]
    assert [seq for seq, _, _ in unexecuted_items(mission)] == [3, 5]
    assert mission.items[3].lon_deg == 149.1653
    assert mission.notes == ("the plan also holds a geofence (0 polygons, 1 circle) and 2 rally points: they are "
                             "not part of the mission, so the mission tools neither check nor upload them; upload "
                             "them with the ground station",)


def test_a_qgc_structure_scan_without_saved_items_is_refused_by_name() -> None:
    plan = _survey_plan()
    plan["mission"]["items"][1] = {"type": "ComplexItem", "complexItemType": "StructureScan", "version": 3}
    with pytest.raises(MissionError, match=r"mission.items\[1\]: complex item 'StructureScan' holds no saved"):
        loads_mission(json.dumps(plan), "scan.plan")


def test_a_mission_planner_file_with_bom_crlf_camera_and_trailing_blank_line() -> None:
    rows = ["0\t1\t0\t16\t0\t0\t0\t0\t-35.3632621\t149.1652374\t584.090000\t1",  # home, current = 1
            "1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t10.000000\t1",
            "2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363000\t149.165237\t10.000000\t1",
            "3\t0\t3\t203\t0.000000\t0.000000\t0.000000\t0.000000\t1.000000\t0.000000\t0.000000\t1",
            "4\t0\t3\t93\t3.000000\t-1.000000\t-1.000000\t-1.000000\t0.000000\t0.000000\t0.000000\t1",
            "5\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1"]
    data = b"\xef\xbb\xbf" + ("QGC WPL 110\r\n" + "\r\n".join(rows) + "\r\n\r\n").encode()
    mission = loads_mission(data, "mp.waypoints")
    assert [i.kind for i in mission.items] == [ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.COMMAND, ItemKind.DELAY,
                                               ItemKind.LAND]
    assert unexecuted_items(mission) == [(3, 203, "camera")]
    assert mission_legs(mission)[-1].hold_s == 3.0  # the delay: held over the waypoint before the landing


# --- holds and speeds as ArduCopter stores them --------------------------------------------------------------

def test_a_waypoint_hold_is_flown_in_whole_seconds_as_ardupilot_stores_it() -> None:
    wire = _mission()
    wire[2] = _w(2, 16, 3, (2.9, 0, 0, 0), WP1)  # AP_Mission: cmd.p1 (uint16) = param1 -> 2 s
    wire[3] = _w(3, 19, 3, (7.5, 0, 0, 0), WP2)  # LOITER_TIME likewise -> 7 s
    mission = wire_to_mission(wire)
    assert mission.items[1].hold_s == 2.9  # the file's value is kept ...
    holds = {seq: hold for seq, _, hold, _ in _legs(wire) if hold}
    assert holds == {2: 2.0, 3: 7.0}  # ... and the legs hold what ArduCopter holds
    assert wire_to_mission(over_mavlink(mission_to_wire(mission))).items[1].hold_s == 2.9


def test_a_hold_beyond_ardupilots_16_bit_field_is_refused() -> None:
    wire = _mission()
    wire[2] = _w(2, 16, 3, (70000, 0, 0, 0), WP1)
    with pytest.raises(MissionError, match=r"^seq 2: MAV_CMD_NAV_WAYPOINT \(16\) hold 70000 s does not fit"):
        mission_legs(wire_to_mission(wire))


def test_a_speed_change_of_minus_one_means_no_change_and_is_kept() -> None:
    wire = _mission((178, 2, (1, -1, -1, 0), (0, 0, 0)))  # MAVLink: -1 = no change; do_change_speed needs > 0
    mission = wire_to_mission(wire)
    assert (mission.items[2].kind, mission.items[2].command) == (ItemKind.COMMAND, 178)
    assert {speed for _, _, _, speed in _legs(wire)} == {3.0}
    assert wire_to_mission(over_mavlink(mission_to_wire(mission))) == mission


def test_the_cli_names_what_a_plan_holds_besides_the_flown_path(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from mission.cli import main

    plan = tmp_path / "survey.plan"
    plan.write_text(json.dumps(_survey_plan()))
    assert main(["--json", "show", str(plan)]) == 0
    out, err = capsys.readouterr()
    shown = json.loads(out)  # stdout stays one JSON object; the notes go to stderr
    assert [(row["seq"], row.get("command_name")) for row in shown["items"]][2:5] == [
        (3, "MAV_CMD_DO_SET_CAM_TRIGG_DIST (206)"), (4, None), (5, "MAV_CMD_DO_SET_CAM_TRIGG_DIST (206)")]
    notes = err.splitlines()
    assert len(notes) == 2 and all(line.startswith(f"mission: note: {plan}: ") for line in notes)
    assert "a geofence (0 polygons, 1 circle) and 2 rally points" in notes[0]
    assert "2 mission items are not executed by the supervisor" in notes[1]
    out_file = tmp_path / "survey.yaml"
    assert main(["convert", str(plan), str(out_file)]) == 0  # the command items survive a conversion
    assert [seq for seq, _, _ in unexecuted_items(loads_mission(out_file.read_bytes(), str(out_file)))] == [3, 5]
