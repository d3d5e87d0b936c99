"""Legs (the paper's Algorithm 2): properties over random paths, and the shipped example missions."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mission.formats import load_mission
from mission.legs import MIN_LEG_M, estimated_time_s, mission_legs, plan_legs, total_length_m
from mission.mavlink_items import mavlink_seqs
from mission.model import ItemKind, Mission, MissionItem

EXAMPLES = Path(__file__).resolve().parents[2] / "mission" / "examples"
LANGLEY_XYH = [(0, 0, 30), (164.015, -0.019, 30), (165.642, 111.535, 30), (127.334, 165.736, 30),
               (-187.282, 170.332, 45), (-192.031, 106.307, 45), (115.899, 100.864, 30), (114.819, 26.809, 30),
               (-21.460, 32.605, 30)]

coordinates = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
paths = arrays(np.float64, st.tuples(st.integers(1, 12), st.just(3)), elements=coordinates)
boxes = st.floats(1.0, 60.0)


def _distinct_points(points: np.ndarray) -> list[int]:
    """Indices of the points that differ from the previous kept one (those that end a leg)."""
    kept = [0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - points[kept[-1]]) > MIN_LEG_M:
            kept.append(i)
    return kept[1:]


@settings(max_examples=200, deadline=None)
@given(paths, boxes, st.booleans())
def test_leg_properties(points: np.ndarray, box_m: float, with_start: bool) -> None:
    start = np.array([1.0, -2.0, -3.0]) if with_start else None
    legs = plan_legs(points, box_m, start)
    full = np.vstack([start, points]) if with_start else points
    offset = 1 if with_start else 0  # full[i] is waypoint i - offset

    # no leg longer than the box
    assert all(leg.length_m <= box_m * (1 + 1e-9) for leg in legs)
    # legs chain: each starts where the previous ended, the first at the start
    for a, b in zip(legs, legs[1:], strict=False):
        assert np.array_equal(a.target_ned_m, b.start_ned_m)
    if legs:
        assert np.array_equal(legs[0].start_ned_m, full[0])
    # every original point is a leg target exactly, in order, flagged as the item's end
    ends = [leg for leg in legs if leg.is_item_end]
    expected = _distinct_points(full)
    assert len(ends) == len(expected)
    for leg, i in zip(ends, expected, strict=True):
        assert np.array_equal(leg.target_ned_m, full[i])  # bit for bit
        assert leg.item_seq == i - offset
    # total length preserved
    kept = full[[0] + expected]
    segments = float(np.sum(np.linalg.norm(np.diff(kept, axis=0), axis=1))) if len(kept) > 1 else 0.0
    assert total_length_m(legs) == pytest.approx(segments, rel=1e-9, abs=1e-9)
    # evenly spaced: within one original segment, every leg has the same length, and as few legs as possible
    for j, i in enumerate(expected):
        seg = [leg for leg in legs if leg.item_seq == i - offset]
        length = float(np.linalg.norm(full[i] - kept[j]))
        assert len(seg) == max(1, math.ceil(length / box_m - 1e-9))
        assert all(leg.length_m == pytest.approx(length / len(seg), rel=1e-9, abs=1e-9) for leg in seg)
        for leg in seg:  # intermediate targets lie on the segment
            assert leg.cross_track_m(leg.target_ned_m) == pytest.approx(0.0, abs=1e-9)
    assert [leg.index for leg in legs] == list(range(len(legs)))


def test_leg_points_are_read_only() -> None:
    legs = plan_legs([[0, 0, 0], [30, 0, 0]], 20.0)
    with pytest.raises(ValueError):
        legs[0].target_ned_m[0] = 99.0  # it is also legs[1].start_ned_m
    assert legs[1].start_ned_m is legs[0].target_ned_m


def test_exact_multiple_of_the_box_gives_that_many_legs() -> None:
    legs = plan_legs([[0, 0, 0], [60, 0, 0]], 20.0)
    assert [leg.length_m for leg in legs] == [20.0, 20.0, 20.0]
    np.testing.assert_array_equal(legs[0].target_ned_m, [20, 0, 0])
    assert [leg.is_item_end for leg in legs] == [False, False, True]


def test_corridor_acceptance_and_reached() -> None:
    (leg,) = plan_legs([[0, 0, -10], [10, 0, -10]], 20.0, acceptance_radius_m=0.5)
    assert leg.corridor_half_width_m == 10.0  # half the box by default
    assert leg.acceptance_radius_m == 0.5
    assert leg.in_corridor([5, 9.9, -10]) and not leg.in_corridor([5, 10.1, -10])
    assert leg.reached([10.3, 0.3, -10]) and not leg.reached([9, 0, -10])
    np.testing.assert_allclose(leg.direction_ned, [1, 0, 0])


@pytest.mark.parametrize("bad", [[[0, 0]], [[0, 0, math.nan]], [[0, 0, math.inf]]])
def test_bad_paths_are_refused(bad: list) -> None:
    with pytest.raises(ValueError):
        plan_legs(bad, 20.0)


@pytest.mark.parametrize("box", [0.0, -1.0, math.nan])
def test_bad_box_is_refused(box: float) -> None:
    with pytest.raises(ValueError, match="box_m"):
        plan_legs([[0, 0, 0], [1, 0, 0]], box)


def test_square_example_matches_the_paper() -> None:
    mission = load_mission(EXAMPLES / "square.yaml")
    legs = mission_legs(mission, start_ned_m=[0, 0, 0])
    # take-off climb from the ground, then the paper's four 10 m sides at 10 m
    assert [round(leg.length_m, 9) for leg in legs] == [10.0, 10.0, 10.0, 10.0, 10.0]
    targets = [leg.target_ned_m.tolist() for leg in legs]
    assert targets == [[0, 0, -10], [10, 0, -10], [10, 10, -10], [0, 10, -10], [0, 0, -10]]
    assert [leg.item_seq for leg in legs] == [1, 2, 3, 4, 5]  # MAVLink seq (0 is home)


def test_langley_example_holds_the_paper_path() -> None:
    mission = load_mission(EXAMPLES / "langley.yaml")
    waypoints = [item for item in mission.items if item.kind is ItemKind.WAYPOINT]
    assert [(w.ned_m[0], w.ned_m[1], -w.ned_m[2]) for w in waypoints] == LANGLEY_XYH
    legs = mission_legs(mission)
    assert max(leg.length_m for leg in legs) <= 20.0
    xyh = np.array(LANGLEY_XYH, dtype=float)
    ned = np.column_stack([xyh[:, 0], xyh[:, 1], -xyh[:, 2]])
    assert total_length_m(legs) == pytest.approx(np.sum(np.linalg.norm(np.diff(ned, axis=0), axis=1)))
    ends = [leg.target_ned_m for leg in legs if leg.is_item_end]
    np.testing.assert_array_equal(np.array(ends), ned[1:])
    assert len(legs) == 66
    assert estimated_time_s(legs) == pytest.approx(total_length_m(legs) / 3.0)


def test_mission_legs_carry_item_settings_and_seqs() -> None:
    mission = Mission(items=[
        MissionItem.from_local_ned(ItemKind.WAYPOINT, (0, 0, -10)),
        MissionItem.from_local_ned(ItemKind.WAYPOINT, (30, 0, -10), speed_mps=2.0, acceptance_radius_m=1.5,
                                   hold_s=4.0),
        MissionItem(ItemKind.RTL),
    ])
    legs = mission_legs(mission)
    assert mavlink_seqs(mission) == [1, 3, 4]  # a DO_CHANGE_SPEED takes seq 2
    assert [leg.item_seq for leg in legs] == [3, 3]
    assert [leg.speed_mps for leg in legs] == [2.0, 2.0]
    assert [leg.acceptance_radius_m for leg in legs] == [0.635, 1.5]
    assert [leg.hold_s for leg in legs] == [0.0, 4.0]
    assert estimated_time_s(legs) == pytest.approx(30 / 2.0 + 4.0)


def test_take_off_climbs_straight_up_whatever_position_it_carries():
    """ArduCopter's take-off uses only the item's altitude (QGC .plan take-offs always carry lat/lon)."""
    mission = Mission(items=[MissionItem(ItemKind.TAKEOFF, ned_m=(50.0, 0.0, -10.0)),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(50.0, 0.0, -10.0))])
    legs = mission_legs(mission, box_m=20.0, start_ned_m=[3.0, 4.0, 0.0])
    assert np.allclose(legs[0].start_ned_m, [3.0, 4.0, 0.0]) and np.allclose(legs[0].target_ned_m, [3.0, 4.0, -10.0])
    assert all(abs(leg.target_ned_m[2] + 10.0) < 1e-9 for leg in legs[1:])  # then level to the waypoint
    assert np.allclose(legs[-1].target_ned_m, [50.0, 0.0, -10.0])


def test_the_path_ends_at_the_first_land_or_rtl_and_that_item_is_the_path_end():
    wp = [MissionItem(ItemKind.WAYPOINT, ned_m=(n, 0.0, -10.0)) for n in (10.0, 20.0)]
    land, rtl = MissionItem(ItemKind.LAND), MissionItem(ItemKind.RTL)
    mission = Mission(items=[wp[0], land, wp[1], rtl])
    assert mission.path_end() is land
    assert [i for i, _ in mission.path_ned_m()] == [0]
    assert Mission(items=[wp[0], rtl, wp[1], land]).path_end() is rtl
    assert Mission(items=wp).path_end() is None


def test_position_less_items_fly_where_the_vehicle_is():
    """ArduCopter's loc_from_cmd / do_loiter_unlimited: lat/lon 0/0 is the current place (the point just
    reached); an altitude alone is a vertical leg there, no altitude keeps the current height."""
    mission = Mission(items=[
        MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
        MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0)),
        MissionItem(ItemKind.WAYPOINT, alt_m=25.0),  # climb over the last point
        MissionItem(ItemKind.LOITER_TIME, hold_s=5.0),  # "loiter here for 5 s"
        MissionItem(ItemKind.LOITER_TIME, alt_m=20.0, hold_s=3.0),
        MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 30.0, -20.0)),
        MissionItem(ItemKind.RTL),
    ])
    path = mission.path_ned_m()
    assert [i for i, _ in path] == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(path[2][1], [30.0, 0.0, -25.0])
    np.testing.assert_allclose(path[3][1], [30.0, 0.0, -25.0])
    np.testing.assert_allclose(path[4][1], [30.0, 0.0, -20.0])
    legs = mission_legs(mission, box_m=20.0, start_ned_m=[1.0, 2.0, 0.0])
    seqs = mavlink_seqs(mission)
    ends = [leg for leg in legs if leg.is_item_end]
    assert [leg.item_seq for leg in ends] == seqs[:6]
    hold_here = ends[3]
    assert hold_here.length_m == 0.0 and hold_here.hold_s == 5.0
    np.testing.assert_array_equal(hold_here.start_ned_m, hold_here.target_ned_m)
    np.testing.assert_allclose(hold_here.target_ned_m, [30.0, 0.0, -25.0])
    assert ends[4].hold_s == 3.0 and ends[4].length_m == pytest.approx(5.0)
    assert estimated_time_s(legs) == pytest.approx(total_length_m(legs) / 3.0 + 8.0)
    # the first item "here": over the vehicle's start
    first = Mission(items=[MissionItem(ItemKind.LOITER_TIME, alt_m=15.0, hold_s=2.0)])
    (leg,) = mission_legs(first, start_ned_m=[4.0, 5.0, -1.0])
    np.testing.assert_allclose(leg.target_ned_m, [4.0, 5.0, -15.0])
    assert leg.hold_s == 2.0


def test_a_repeated_point_with_a_hold_is_a_zero_length_leg_that_keeps_it():
    mission = Mission(items=[
        MissionItem(ItemKind.WAYPOINT, ned_m=(0.0, 0.0, -10.0)),
        MissionItem(ItemKind.WAYPOINT, ned_m=(10.0, 0.0, -10.0)),
        MissionItem(ItemKind.WAYPOINT, ned_m=(10.0, 0.0, -10.0), hold_s=30.0, acceptance_radius_m=2.0),
        MissionItem(ItemKind.WAYPOINT, ned_m=(10.0, 0.0, -10.0)),  # no hold: nothing to do, no leg
        MissionItem(ItemKind.WAYPOINT, ned_m=(20.0, 0.0, -10.0)),
    ])
    legs = mission_legs(mission)
    assert [(leg.item_seq, leg.length_m, leg.hold_s) for leg in legs] == [(2, 10.0, 0.0), (3, 0.0, 30.0),
                                                                            (5, 10.0, 0.0)]
    hold = legs[1]
    assert hold.is_item_end and hold.acceptance_radius_m == 2.0
    assert np.array_equal(hold.start_ned_m, legs[0].target_ned_m) and np.array_equal(hold.target_ned_m,
                                                                                        legs[2].start_ned_m)
    # what the supervisor's executor asks of a leg works for a zero-length one
    assert hold.reached(hold.target_ned_m + [0.5, 0.0, 0.0]) and not hold.reached([14.0, 0.0, -10.0])
    assert hold.cross_track_m([10.0, 3.0, -10.0]) == pytest.approx(3.0) and hold.in_corridor([10.0, 3.0, -10.0])
    np.testing.assert_array_equal(hold.direction_ned, np.zeros(3))
    # plan_legs alike, also for a start equal to the first waypoint
    legs = plan_legs([[0, 0, 0], [5, 0, 0]], 20.0, start_ned_m=[0, 0, 0], holds_s=[4.0, 0.0])
    assert [(leg.item_seq, leg.length_m, leg.hold_s) for leg in legs] == [(0, 0.0, 4.0), (1, 5.0, 0.0)]


def test_a_waypoint_at_altitude_zero_flies_at_the_current_height_as_in_arducopter():
    """ArduCopter's loc_from_cmd reads altitude 0 as "none given": the current altitude, not the ground
    (a GCS that leaves the altitude at 0 must not fly the vehicle into the ground)."""
    from mission.model import AltFrame, Origin

    home = Origin(47.397742, 8.545594, 488.0)
    north = 20.0 / 111_320.0
    items = [MissionItem(ItemKind.WAYPOINT, lat_deg=home.lat_deg + north, lon_deg=home.lon_deg, alt_m=15.0,
                         alt_frame=AltFrame.RELATIVE),
             MissionItem(ItemKind.WAYPOINT, lat_deg=home.lat_deg, lon_deg=home.lon_deg, alt_m=0.0,
                         alt_frame=AltFrame.RELATIVE),
             MissionItem(ItemKind.LOITER_TIME, lat_deg=home.lat_deg + north, lon_deg=home.lon_deg, alt_m=0.009,
                         alt_frame=AltFrame.RELATIVE, hold_s=2.0)]
    path = Mission(items=items, origin=home).path_ned_m(start_ned_m=[0.0, 0.0, -10.0])
    assert [round(p[2], 6) for _, p in path] == [-15.0, -15.0, -15.0]
    assert Mission(items=items[:1] + [dataclasses.replace(items[1], alt_m=0.5)],
                   origin=home).path_ned_m()[1][1][2] == pytest.approx(-0.5)


def test_a_waypoint_here_at_altitude_zero_holds_the_current_height():
    """lat/lon 0/0 and altitude 0 on the wire (a GCS's "here" left at 0): the current place and height, never a
    descent to the ground (the legs once flew it to home's height)."""
    from mission.mavlink_items import WireItem, wire_to_mission

    def item(seq, frame, command, x, y, z, p1=0.0):
        return WireItem.from_int(seq=seq, frame=frame, command=command, current=0, autocontinue=1, param1=p1,
                                 param2=0.0, param3=0.0, param4=0.0, x=x, y=y, z=z)

    home = (473977420, 85455940)
    north = 473977420 + int(20.0 / 111_320.0 * 1e7)
    wire = [item(0, 0, 16, *home, 488.0), item(1, 3, 22, 0, 0, 15.0), item(2, 3, 16, north, home[1], 15.0),
            item(3, 3, 16, 0, 0, 0.0, p1=5.0), item(4, 3, 16, *home, 15.0)]
    legs = mission_legs(wire_to_mission(wire), box_m=50.0, start_ned_m=[0.0, 0.0, 0.0])
    held = [leg for leg in legs if leg.hold_s == 5.0]
    assert len(held) == 1 and held[0].length_m == 0.0
    assert held[0].target_ned_m[2] == pytest.approx(-15.0) and held[0].target_ned_m[0] == pytest.approx(20.0, abs=0.1)
    assert all(leg.target_ned_m[2] == pytest.approx(-15.0) for leg in legs[1:])
