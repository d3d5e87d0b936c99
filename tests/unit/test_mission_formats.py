"""Mission formats: MAVLink item mapping, YAML, QGC .plan and QGC WPL 110, on real-world-shaped files."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mission.formats import dumps_mission, load_mission, loads_mission, save_mission
from mission.geodesy import meridian_radius_m
from mission.mavlink_items import (
    WireItem,
    mavlink_seqs,
    mission_to_wire,
    wire_to_mission,
)
from mission.mavlink_vocab import CARRIED_COMMANDS, XY_NOT_LAT_LON
from mission.model import AltFrame, ItemKind, Mission, MissionError, MissionItem, MissionSettings, Origin
from tests.unit.mavlink_wire import over_mavlink

DATA = Path(__file__).parent / "data" / "mission"
EXAMPLES = Path(__file__).resolve().parents[2] / "mission" / "examples"
HOME = Origin(-35.3632621, 149.1652374, 584.09)


def full_mission() -> Mission:
    """Every kind and every optional field the model holds, local and global, relative and AMSL."""
    return Mission(
        name="all fields",
        origin=HOME,
        settings=MissionSettings(bounding_box_m=15.0, default_alt_m=12.0, speed_mps=2.5, acceptance_radius_m=0.8),
        items=[
            MissionItem(ItemKind.TAKEOFF, alt_m=12.0),
            MissionItem.from_local_ned(ItemKind.WAYPOINT, (10.5, -3.25, -12.0), hold_s=2.0, acceptance_radius_m=1.5),
            MissionItem(ItemKind.WAYPOINT, lat_deg=-35.36317, lon_deg=149.16531, alt_m=15.0, speed_mps=4.0),
            MissionItem(ItemKind.WAYPOINT, lat_deg=-35.36310, lon_deg=149.16540, alt_m=600.5,
                        alt_frame=AltFrame.AMSL),
            MissionItem(ItemKind.LOITER_TIME, lat_deg=-35.3631, lon_deg=149.1655, alt_m=15.0, hold_s=5.0,
                        loiter_radius_m=3.0),
            MissionItem(ItemKind.LOITER_TURNS, ned_m=(0.0, 20.0, -15.0), turns=2.0, loiter_radius_m=5.0),
            MissionItem(ItemKind.LOITER_UNLIM, alt_m=15.0),
            MissionItem(ItemKind.LAND, lat_deg=-35.3632, lon_deg=149.1652, alt_m=0.0),
            MissionItem(ItemKind.RTL),
        ],
    )


# --- MAVLink mapping -------------------------------------------------------------------------------------

def test_mission_to_mavlink_follows_ardupilot() -> None:
    mission = full_mission()
    items = mission_to_wire(mission)
    assert [i.seq for i in items] == list(range(len(items)))
    home = items[0]
    assert (home.frame, home.command, *home.xy_int(), home.z) == (0, 16, -353632621, 1491652374, 584.09)
    assert sum(i.current for i in items) == 1 and items[1].current == 1
    by_command = {i.command for i in items}
    assert {16, 17, 18, 19, 20, 21, 22, 178} == by_command
    speed = items[3]
    assert (speed.command, speed.param1, speed.param2, speed.param3) == (178, 1.0, 4.0, -1.0)
    assert items[4].frame == 6  # the waypoint after it, relative to home
    assert items[5].frame == 5 and items[5].z == 600.5  # AMSL
    assert items[2].param1 == 2.0 and items[2].param2 == 1.5  # hold, acceptance radius
    assert [items[s].seq for s in mavlink_seqs(mission)] == mavlink_seqs(mission)
    assert [items[s].command for s in mavlink_seqs(mission)] == [22, 16, 16, 16, 19, 18, 17, 21, 20]


def test_mavlink_round_trip_keeps_the_model_within_degE7() -> None:
    mission = full_mission()
    back = wire_to_mission(over_mavlink(mission_to_wire(mission)))
    local = mission.to_local_ned()
    back_local = back.to_local_ned()
    for a, b in zip(local.items, back_local.items, strict=True):
        assert a.kind == b.kind
        if a.ned_m is not None:
            np.testing.assert_allclose(b.ned_m, a.ned_m, atol=0.012)  # 1e-7 deg is ~1.1 cm
        for name in ("hold_s", "acceptance_radius_m", "speed_mps", "turns", "loiter_radius_m", "alt_m"):
            assert getattr(a, name) == getattr(b, name)


def test_local_mission_needs_a_home_to_upload() -> None:
    mission = Mission(items=[MissionItem.from_local_ned(ItemKind.WAYPOINT, (10, 0, -10))])
    with pytest.raises(MissionError, match="needs the vehicle's home"):
        mission_to_wire(mission)
    items = mission_to_wire(mission, home=HOME)
    assert items[1].frame == 6 and items[1].z == 10.0
    north_deg = math.degrees(10.0 / meridian_radius_m(math.radians(HOME.lat_deg)))
    assert items[1].xy_int() == (round((HOME.lat_deg + north_deg) * 1e7), round(HOME.lon_deg * 1e7))


def test_ardupilot_sitl_download_reads_back() -> None:
    """The items a real ArduPilot SITL sent in the reference session (frames 0 and 3, home AMSL)."""
    lines = [json.loads(line) for line in (DATA / "ardupilot_sitl_mission_session.jsonl").read_text().splitlines()]
    downloaded = [m["msg"] for m in lines if m["dir"] == "in" and m["msg"]["mavpackettype"] == "MISSION_ITEM_INT"]
    items = [WireItem.from_int(**{k: v for k, v in m.items() if k not in ("mavpackettype", "target_system",
                                                                      "target_component")}) for m in downloaded]
    mission = wire_to_mission(items)
    assert (mission.origin.lat_deg, mission.origin.lon_deg) == (-35.3632621, 149.1652374)
    assert mission.origin.alt_amsl_m == pytest.approx(584.08, abs=1e-3)
    assert [i.kind for i in mission.items] == [ItemKind.WAYPOINT] * 4
    local = np.array([p for _, p in mission.path_ned_m()])
    # the uploaded square: 1e-5 deg north (~11.1 m) and 1e-5 deg east (~9.1 m) at 10 m
    np.testing.assert_allclose(local[:, 2], -10.0)
    assert local[0, 0] == pytest.approx(11.09, abs=0.02)
    assert local[1, 1] == pytest.approx(9.08, abs=0.02)
    uploaded = [m["msg"] for m in lines if m["dir"] == "out" and m["msg"]["mavpackettype"] == "MISSION_ITEM_INT"]
    ours = mission_to_wire(mission)
    for mine, theirs in zip(ours[1:], uploaded[1:], strict=True):  # what a GCS sent: frame 6, same x/y/z
        assert (mine.frame, mine.command, *mine.xy_int(), mine.z) == (theirs["frame"], theirs["command"],
                                                                      theirs["x"], theirs["y"], theirs["z"])


@pytest.mark.parametrize(
    ("frame", "command", "message"),
    [
        (10, 16, "in frame 10 \\(altitude above terrain\\) cannot be flown"),
        (11, 16, "MAV_CMD_NAV_WAYPOINT \\(16\\) in frame 11 \\(altitude above terrain\\)"),
        (1, 16, "frame 1 is not supported"),
        (3, 218, "MAV_CMD_DO_AUX_FUNCTION \\(218\\) is not supported"),
        (3, 177, "seq 1: MAV_CMD_DO_JUMP \\(177\\) cannot be flown by the supervisor: it jumps back"),
    ],
)
def test_unsupported_items_are_named(frame: int, command: int, message: str) -> None:
    wire = [WireItem(0, 0, 16, 0, 1, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m),
            WireItem(1, frame, command, 0, 1, 0, 0, 0, 0, -35.36, 149.16, 10.0)]
    with pytest.raises(MissionError, match=message):
        wire_to_mission(wire)


def test_zero_lat_lon_means_here_and_speed_merges() -> None:
    wire = [WireItem(0, 0, 16, 0, 1, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m),
            WireItem(1, 3, 22, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 20.0),
            WireItem(2, 2, 178, 0, 1, 1, 3.5, -1, 0, 0, 0, 0),
            WireItem(3, 3, 16, 0, 1, 0, 0, 0, 0, -35.36, 149.16, 20.0),
            WireItem(4, 3, 21, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)]
    mission = wire_to_mission(wire)
    takeoff, waypoint, land = mission.items
    assert not takeoff.has_horizontal and takeoff.alt_m == 20.0
    assert waypoint.speed_mps == 3.5
    assert land.alt_m is None and not land.has_horizontal
    # a speed change at the very end has nothing to fly at: carried as a command item, seq kept (it refused the
    # whole mission, though ArduCopter executes it as a no-op)
    ended = wire_to_mission(wire[:3])
    assert [item.kind.value for item in ended.items] == ["takeoff", "command"]
    assert ended.items[1].command == 178 and ended.items[1].params[1] == 3.5
    assert mavlink_seqs(ended) == [1, 2]
    with pytest.raises(MissionError, match="expected seq 1"):
        wire_to_mission([wire[0], dataclasses.replace(wire[1], seq=5)])


# --- YAML ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["square.yaml", "langley.yaml"])
def test_examples_round_trip_exactly(name: str, tmp_path: Path) -> None:
    mission = load_mission(EXAMPLES / name)
    save_mission(mission, tmp_path / name)
    assert load_mission(tmp_path / name) == mission


def test_yaml_round_trip_loses_nothing(tmp_path: Path) -> None:
    mission = full_mission()
    save_mission(mission, tmp_path / "m.yaml")
    assert load_mission(tmp_path / "m.yaml") == mission
    text = (tmp_path / "m.yaml").read_text()
    assert "alt_frame: amsl" in text and "north_m: 10.5" in text


def test_yaml_defaults_apply() -> None:
    text = """
version: 1
settings: {default_alt_m: 7}
items:
  - {type: takeoff}
  - {type: waypoint, north_m: 1, east_m: 2}
  - {type: land}
"""
    mission = loads_mission(text, "d.yaml")
    assert mission.items[0].alt_m == 7 and mission.items[1].ned_m == (1.0, 2.0, -7.0)
    assert mission.items[2].alt_m is None


# --- QGC .plan -------------------------------------------------------------------------------------------

def test_qgc_plan_with_all_simple_fields() -> None:
    mission = load_mission(DATA / "qgc_simple.plan")
    assert mission.origin == HOME
    assert mission.settings.speed_mps == 5.0  # hoverSpeed
    kinds = [i.kind for i in mission.items]
    assert kinds == [ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.WAYPOINT, ItemKind.LOITER_TIME, ItemKind.RTL]
    takeoff, wp1, wp2, loiter, _ = mission.items
    assert takeoff.lat_deg == -35.36326208 and takeoff.alt_m == 15
    assert wp1.speed_mps == 4.0  # the DO_CHANGE_SPEED before it
    assert (wp2.hold_s, wp2.acceptance_radius_m, wp2.alt_m) == (2.0, 1.5, 20.0)
    assert loiter.alt_frame is AltFrame.AMSL and loiter.alt_m == 604.5 and loiter.hold_s == 10.0


def test_qgc_plan_complex_item_without_saved_items_is_refused_by_name() -> None:
    plan = json.loads((DATA / "qgc_simple.plan").read_text())
    plan["mission"]["items"].insert(2, {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
                                        "TransectStyleComplexItem": {}, "polygon": [[0, 0], [0, 1], [1, 1]]})
    with pytest.raises(MissionError, match=r"mission.items\[2\]: complex item 'survey' holds no saved mission items"):
        loads_mission(json.dumps(plan), "survey.plan")


def test_qgc_plan_to_waypoints_to_yaml_keeps_items(tmp_path: Path) -> None:
    mission = load_mission(DATA / "qgc_simple.plan")
    save_mission(mission, tmp_path / "a.waypoints")
    again = load_mission(tmp_path / "a.waypoints")
    assert again.items == mission.items and again.origin == mission.origin
    save_mission(again, tmp_path / "a.yaml")
    assert load_mission(tmp_path / "a.yaml").items == mission.items


# --- QGC WPL 110 -----------------------------------------------------------------------------------------

def test_mission_planner_waypoints_file() -> None:
    mission = load_mission(DATA / "mission_planner.waypoints")  # CRLF, 6/8 decimals, home marked current
    assert mission.origin == Origin(-35.363262, 149.165237, 584.09)
    kinds = [i.kind for i in mission.items]
    assert kinds == [ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.WAYPOINT, ItemKind.LOITER_UNLIM, ItemKind.LAND]
    assert mission.items[2].speed_mps == 5.0 and mission.items[2].hold_s == 3.0
    assert mission.items[2].acceptance_radius_m == 2.0
    assert mission.items[4].alt_m == 0.0 and mission.items[4].lat_deg == -35.3632621


def test_waypoints_round_trip_is_exact(tmp_path: Path) -> None:
    mission = load_mission(DATA / "mission_planner.waypoints")
    text = dumps_mission(mission, "waypoints")
    assert text.splitlines()[0] == "QGC WPL 110"
    assert all(len(line.split("\t")) == 12 for line in text.splitlines()[1:])
    back = loads_mission(text, "b.waypoints")
    assert back.items == mission.items and back.origin == mission.origin
    assert dumps_mission(back, "waypoints") == text


def test_full_mission_through_waypoints_keeps_every_number() -> None:
    mission = full_mission()
    back = loads_mission(dumps_mission(mission, "waypoints"), "f.waypoints")
    assert back.origin == mission.origin
    for a, b in zip(mission.items, back.items, strict=True):
        if a.ned_m is not None:  # local items come back as lat/lon, at the same place to well below a mm
            np.testing.assert_allclose(b.to_local_ned(back.origin), a.ned_m, atol=1e-6)
            assert dataclasses.replace(b, lat_deg=None, lon_deg=None, alt_m=None, ned_m=a.ned_m) == a
        else:
            assert a == b


def test_waypoints_writer_needs_lat_lon() -> None:
    with pytest.raises(MissionError, match="give the local mission an origin"):
        dumps_mission(load_mission(EXAMPLES / "square.yaml"), "waypoints")


def test_atomic_write_leaves_no_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "out.waypoints"
    target.write_text("previous content\n")
    with pytest.raises(MissionError):
        save_mission(load_mission(EXAMPLES / "square.yaml"), target)  # fails before anything is written
    assert target.read_text() == "previous content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.waypoints"]
    with pytest.raises(MissionError, match="cannot write"):
        save_mission(full_mission(), tmp_path / "missing-dir" / "x.yaml")


def test_nan_params_in_plan_are_yaw_only() -> None:
    plan = json.loads((DATA / "qgc_simple.plan").read_text())
    plan["mission"]["items"][2]["params"][0] = None  # hold time null: not a number we can fly
    with pytest.raises(MissionError, match="param1 is not a finite number"):
        loads_mission(json.dumps(plan), "n.plan")
    assert math.isnan(float("nan"))


# --- a third-party reader/writer of the same format: pymavlink's mavwp (what MAVProxy's wp module uses) ----

def test_pymavlink_mavwp_reads_what_we_write(tmp_path: Path) -> None:
    from pymavlink import mavwp

    mission = load_mission(DATA / "qgc_simple.plan")
    path = tmp_path / "ours.waypoints"
    save_mission(mission, path)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(mission_to_wire(mission))
    ours = [w for w in mission_to_wire(mission)]
    for mine, theirs in zip(ours, (loader.wp(i) for i in range(loader.count())), strict=True):
        assert (theirs.seq, theirs.command) == (mine.seq, mine.command)
        assert {5: 0, 6: 3}.get(mine.frame, mine.frame) == theirs.frame
        assert theirs.x == pytest.approx(mine.x, abs=1e-7) and theirs.y == pytest.approx(mine.y, abs=1e-7)
        assert theirs.z == pytest.approx(mine.z)


def test_we_read_what_pymavlink_mavwp_writes(tmp_path: Path) -> None:
    from pymavlink import mavwp
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    loader = mavwp.MAVWPLoader()
    rows = [(0, 0, 16, 0, 0, HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m), (1, 3, 22, 0, 0, 0, 0, 15.0),
            (2, 3, 16, 2.0, 1.0, -35.3629, 149.1653, 15.0), (3, 3, 19, 5.0, 0, -35.3628, 149.1659, 20.0),
            (4, 3, 20, 0, 0, 0, 0, 0)]
    for seq, frame, command, p1, p2, x, y, z in rows:
        loader.add(mavlink.MAVLink_mission_item_message(1, 1, seq, frame, command, 0, 1, p1, p2, 0, 0, x, y, z))
    path = tmp_path / "mavproxy.waypoints"
    loader.save(str(path))  # "%f" formatting: 6 decimals, as MAVProxy's `wp save` writes
    mission = load_mission(path)
    assert [i.kind for i in mission.items] == [ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.LOITER_TIME,
                                               ItemKind.RTL]
    assert mission.origin == Origin(round(HOME.lat_deg, 6), round(HOME.lon_deg, 6), 584.09)
    assert mission.items[1].hold_s == 2.0 and mission.items[1].acceptance_radius_m == 1.0
    assert mission.items[2].hold_s == 5.0 and mission.items[2].lat_deg == -35.3628
    text = path.read_text().replace("QGC WPL 110\n", "QGC WPL 110\n# saved by MAVProxy\n")
    assert loads_mission(text, "c.waypoints").items == mission.items  # comment lines are skipped


# --- property: any mission the model holds survives every writer ------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
_positive = st.floats(0.01, 1e3, allow_nan=False, allow_infinity=False)
_optional_positive = st.none() | _positive


@st.composite
def _items(draw: st.DrawFn, global_only: bool) -> MissionItem:
    kind = draw(st.sampled_from(list(ItemKind)))
    fields: dict = {"kind": kind}
    if kind is ItemKind.COMMAND:  # (a DO_CHANGE_SPEED command item may read back merged into the next item)
        command = draw(st.sampled_from(sorted(set(CARRIED_COMMANDS) - {178})))
        xy = ((float(draw(st.integers(-1000, 1000))), float(draw(st.integers(-1000, 1000))))
              if command in XY_NOT_LAT_LON else (draw(st.floats(-89, 89)), draw(st.floats(-179, 179))))
        return MissionItem(kind=kind, command=command, frame=draw(st.sampled_from([0, 2, 3])),
                           params=(*(draw(_finite) for _ in range(4)), *xy, draw(_finite)),
                           speed_mps=draw(_optional_positive))
    if kind is ItemKind.DELAY:
        return MissionItem(kind=kind, hold_s=draw(_positive), speed_mps=draw(_optional_positive))
    if kind is not ItemKind.RTL:
        where = draw(st.sampled_from(["global", "alt"] if global_only else ["local", "global", "alt", "none"]))
        if where == "none" and kind in (ItemKind.TAKEOFF, ItemKind.WAYPOINT):
            where = "alt"
        if where == "local":
            fields["ned_m"] = (draw(_finite), draw(_finite), draw(_finite))
        elif where == "global":
            fields.update(lat_deg=draw(st.floats(-89, 89).filter(lambda v: v != 0)), lon_deg=draw(st.floats(-179, 179)),
                          alt_m=draw(_finite), alt_frame=draw(st.sampled_from(list(AltFrame))))
        elif where == "alt":
            fields.update(alt_m=draw(_finite.filter(lambda v: v != 0)), alt_frame=draw(st.sampled_from(list(AltFrame))))
    if kind in (ItemKind.WAYPOINT, ItemKind.LOITER_TIME):
        fields["hold_s"] = draw(st.floats(0, 1e3))
    if kind is ItemKind.WAYPOINT:
        fields["acceptance_radius_m"] = draw(_optional_positive)
    if kind in (ItemKind.LOITER_TIME, ItemKind.LOITER_TURNS, ItemKind.LOITER_UNLIM):
        radius = draw(_optional_positive)  # negative = counter-clockwise: the sign must survive
        fields["loiter_radius_m"] = None if radius is None else radius * draw(st.sampled_from([1.0, -1.0]))
    if kind is ItemKind.LOITER_TURNS:
        fields["turns"] = draw(st.floats(0, 100))
    fields["speed_mps"] = draw(_optional_positive)
    return MissionItem(**fields)


@st.composite
def _missions(draw: st.DrawFn, global_only: bool = False) -> Mission:
    # (home at exactly 0/0 reads back as "no home yet", which is what ArduPilot's zeros mean)
    origin = Origin(draw(st.floats(-80, 80).filter(lambda v: v != 0)), draw(st.floats(-179, 179)),
                    draw(st.floats(-100, 3000)))
    name = draw(st.none() | st.text(max_size=30))
    box = draw(st.floats(1.0, 1e3))  # (MIN_BOUNDING_BOX_M)
    items = draw(st.lists(_items(global_only), min_size=1, max_size=8))
    return Mission(items=items, origin=origin, name=name,
                   settings=MissionSettings(bounding_box_m=box, default_alt_m=draw(_finite), speed_mps=draw(_positive),
                                            acceptance_radius_m=draw(_positive)))


@settings(max_examples=120, deadline=None)
@given(_missions())
def test_any_mission_survives_yaml(mission: Mission) -> None:
    from mission.yaml_format import dumps_yaml, loads_yaml

    assert loads_yaml(dumps_yaml(mission), "p.yaml") == mission


@settings(max_examples=120, deadline=None)
@given(_missions(global_only=True))
def test_any_global_mission_survives_waypoints(mission: Mission) -> None:
    from mission.gcs_formats import dumps_waypoints, loads_waypoints

    back = loads_waypoints(dumps_waypoints(mission), "p.waypoints")
    assert back.items == mission.items and back.origin == mission.origin


def test_loiter_direction_survives_every_format(tmp_path: Path) -> None:
    """MAVLink/ArduPilot: a negative loiter radius (param3) is counter-clockwise (Location::loiter_ccw)."""
    from mission.gcs_formats import dumps_waypoints, loads_waypoints
    from mission.yaml_format import dumps_yaml, loads_yaml

    text = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3632621\t149.1652374\t584.09\t1\n"
            "1\t0\t3\t18\t2\t0\t-5\t0\t-35.3631\t149.1655\t15\t1\n"
            "2\t0\t3\t17\t0\t0\t-7.5\t0\t-35.3632\t149.1655\t15\t1\n"
            "3\t0\t3\t19\t4\t0\t6\t0\t-35.3633\t149.1655\t15\t1\n")
    mission = loads_waypoints(text, "ccw.waypoints")
    assert [i.loiter_radius_m for i in mission.items] == [-5.0, -7.5, 6.0]
    assert dumps_waypoints(mission) == text.replace("\t1\t0\t16", "\t1\t0\t16")  # the same numbers back
    assert loads_yaml(dumps_yaml(mission), "ccw.yaml") == mission
    assert "loiter_radius_m: -5" in dumps_yaml(mission)
    assert [w.param3 for w in mission_to_wire(mission)[1:]] == [-5.0, -7.5, 6.0]
    with pytest.raises(MissionError, match=r"items\[0\].loiter_radius_m: expected a non-zero number"):
        loads_yaml("version: 1\nitems:\n  - {type: loiter_unlim, loiter_radius_m: 0}\n", "z.yaml")


@pytest.mark.parametrize(("item", "field"), [
    ("{type: waypoint, north_m: 1, east_m: 0, turns: 2}", "turns"),
    ("{type: waypoint, north_m: 1, east_m: 0, loiter_radius_m: 5}", "loiter_radius_m"),
    ("{type: takeoff, alt_m: 10, hold_s: 3}", "hold_s"),
    ("{type: loiter_turns, turns: 1, hold_s: 3}", "hold_s"),
    ("{type: loiter_time, hold_s: 3, acceptance_radius_m: 2}", "acceptance_radius_m"),
    ("{type: loiter_unlim, turns: 1}", "turns"),
    ("{type: land, acceptance_radius_m: 2}", "acceptance_radius_m"),
    ("{type: rtl, hold_s: 1}", "hold_s"),
])
def test_a_field_the_item_kind_cannot_carry_is_refused_by_name(item: str, field: str) -> None:
    from mission.yaml_format import loads_yaml

    kind = item.split(",")[0].split(": ")[1]
    with pytest.raises(MissionError, match=rf"m.yaml:4:5: items\[1\]: {kind}: {field} means nothing for a {kind}"):
        loads_yaml(f"version: 1\nitems:\n  - {{type: takeoff, alt_m: 5}}\n  - {item}\n", "m.yaml")
    with pytest.raises(MissionError, match=f"{field} means nothing"):
        MissionItem(ItemKind(kind), alt_m=10.0, **{field: 2.0})
