"""Ground-station files as operators really have them."""

from __future__ import annotations

import pytest

from mission.formats import loads_mission
from mission.model import ItemKind, MissionError

_HOME = "0\t1\t0\t16\t0\t0\t0\t0\t-35.3632621\t149.1652374\t584.09\t1"


def test_waypoints_fields_split_on_any_whitespace_as_mavproxy_reads_them() -> None:
    """pymavlink's mavwp (MAVProxy `wp load`) splits a line on any whitespace: a trailing tab, or a line edited by
    hand that mixes tabs and spaces, is still an item (it was refused as 13 or 11 'tab-separated fields')."""
    rows = [_HOME,
            "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\t",  # a trailing tab
            "2 0\t3\t16  0\t0\t0\t0\t-35.3631\t149.1652\t10\t1",  # spaces and tabs mixed
            "3\t0\t3\t16\t0\t0\t0\t0\t-35.3630\t149.1653\t12\t1 \t"]
    mission = loads_mission("QGC WPL 110\r\n" + "\r\n".join(rows) + "\r\n", "edited.waypoints")
    assert [i.kind for i in mission.items] == [ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.WAYPOINT]
    assert (mission.items[1].lat_deg, mission.items[1].lon_deg, mission.items[2].alt_m) == (-35.3631, 149.1652, 12.0)


def test_yaml_numbers_with_an_exponent_are_numbers() -> None:
    """YAML 1.2 and JSON write 1e3, 5e-1, 1.5e3; PyYAML's YAML 1.1 resolver reads them as text, so the operator
    got 'items[0].hold_s: expected a number, got text '1.5e3'' for a number."""
    from mission.yaml_format import loads_yaml

    mission = loads_yaml("version: 1\nitems:\n"
                         "  - {type: waypoint, north_m: 1e1, east_m: -2.5E-1, hold_s: 1.5e3, speed_mps: .5e1}\n"
                         "  - {type: command, command: 203, params: [0, 0, 0, 0, 1e0, 0, 0]}\n", "m.yaml")
    wp = mission.items[0]
    assert (wp.ned_m, wp.hold_s, wp.speed_mps) == ((10.0, -0.25, -10.0), 1500.0, 5.0)
    assert mission.items[1].params == (0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)


def test_a_files_waypoint_yaw_and_pass_radius_are_named_not_dropped_silently(tmp_path) -> None:
    """Mission Planner files often set a waypoint's yaw (param4); neither ArduCopter (AP_Mission keeps a waypoint's
    param1 alone) nor the mission keeps it, and docs/missions.md promises to name what ArduCopter will not keep: the
    reader dropped it without a word, so `mission convert`/`upload` lost it silently."""
    rows = [_HOME,
            "1\t0\t3\t22\t0\t0\t0\t45\t0\t0\t10\t1",
            "2\t0\t3\t16\t0\t0\t2\t90\t-35.3631\t149.1652\t10\t1",
            "3\t0\t3\t16\t0\t0\t0\tnan\t-35.3630\t149.1652\t10\t1"]  # NaN: QGC's "unset"
    mission = loads_mission("QGC WPL 110\n" + "\n".join(rows) + "\n", "mp.waypoints")
    assert mission.notes == ("3 values of the file are not kept (uploaded and written as 0): seq 1 "
                             "MAV_CMD_NAV_TAKEOFF (22) param4 45 (yaw: ArduCopter keeps none; it takes off on its "
                             "current heading); seq 2 MAV_CMD_NAV_WAYPOINT (16) param3 2 (pass radius: ArduCopter "
                             "keeps none); seq 2 MAV_CMD_NAV_WAYPOINT (16) param4 90 (yaw: ArduCopter keeps none; it "
                             "heads along the path by WP_YAW_BEHAVIOR)",)
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "plannedHomePosition": [-35.3632621, 149.1652374, 584.09], "items": [
                {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                 "params": [0, 0, 0, 180, -35.3631, 149.1652, 10]}]}}
    import json

    notes = loads_mission(json.dumps(plan), "qgc.plan").notes
    assert notes == ("1 value of the file is not kept (uploaded and written as 0): seq 1 MAV_CMD_NAV_WAYPOINT (16) "
                     "param4 180 (yaw: ArduCopter keeps none; it heads along the path by WP_YAW_BEHAVIOR)",)
    quiet = "QGC WPL 110\n" + _HOME + "\n" + rows[3].replace("3", "1", 1) + "\n"
    assert loads_mission(quiet, "q.waypoints").notes == ()


def test_a_name_that_looks_like_an_exponent_number_survives_a_yaml_round_trip() -> None:
    """Since 1e3 reads as a number, the writer must quote such a text (it wrote `name: 1e3`, which read back as
    'name: expected a string or null, got number 1000.0')."""
    from mission.model import ItemKind, Mission, MissionItem
    from mission.yaml_format import dumps_yaml, loads_yaml

    for name in ("1e3", "5e-1", ".5e1", "1_0e3", "x1e3", "1.0"):
        mission = Mission(items=[MissionItem.from_local_ned(ItemKind.WAYPOINT, (1.0, 2.0, -3.0))], name=name)
        assert loads_yaml(dumps_yaml(mission), "m.yaml") == mission


@pytest.mark.parametrize(("command", "what", "tool"), [(5001, "geofence", "fence"), (5003, "geofence", "fence"),
                                                       (5100, "rally point", "rally")])
def test_a_fence_or_rally_file_given_as_a_mission_is_named_as_such(command: int, what: str, tool: str) -> None:
    """MAVProxy's `fence save` and `rally save` write QGC WPL 110 files too; given to `mission upload`, such a file
    was answered 'command 5001 is not supported (navigation: ...)', as if it were a mission with a bad item."""
    rows = [f"{seq}\t0\t3\t{command}\t4\t0\t0\t0\t{-35.36 - seq * 1e-3}\t149.16\t0\t1" for seq in range(3)]
    with pytest.raises(MissionError) as info:
        loads_mission("QGC WPL 110\n" + "\n".join(rows) + "\n", "fence.waypoints")
    assert str(info.value).startswith("fence.waypoints: item 1: MAV_CMD_NAV_")
    assert f"({command}) is a {what} item" in str(info.value) and f"MAVProxy `{tool} load`" in str(info.value)
