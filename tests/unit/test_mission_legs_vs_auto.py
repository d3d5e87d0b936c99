"""Leg planning against what ArduCopter's AUTO really flies."""

from __future__ import annotations

import numpy as np

from mission.legs import mission_legs
from mission.model import ItemKind, Mission, MissionItem


def test_a_take_off_below_the_vehicle_never_descends() -> None:
    """ModeAuto::takeoff_start flies to MAX(item altitude, current altitude): a vehicle already hovering at 25 m
    (the daemon's own take-off, a pilot) stays at 25 m for a 10 m take-off item, it is not sent 15 m down."""
    mission = Mission(items=[MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))])
    legs = mission_legs(mission, box_m=20.0, start_ned_m=[0.0, 0.0, -25.0])
    assert all(leg.target_ned_m[2] >= -25.0 - 1e-9 for leg in legs)
    # no vertical leg down over the start: the take-off ends at once (a zero-length leg, so it is still reported
    # reached, whether the vehicle is a centimetre or 15 m above it), then the legs head for the waypoint
    assert (legs[0].item_seq, legs[0].length_m, legs[0].is_item_end) == (1, 0.0, True)
    assert np.allclose(legs[0].target_ned_m, [0.0, 0.0, -25.0])
    assert legs[1].target_ned_m[0] > 0.0 and legs[1].item_seq == 2
    assert np.allclose(legs[-1].target_ned_m, [30.0, 0.0, -10.0])


def test_a_take_off_at_the_vehicles_height_still_ends_its_item() -> None:
    mission = Mission(items=[MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))])
    for height in (10.0, 10.02):  # exactly there, or a take-off that overshot by 2 cm
        legs = mission_legs(mission, box_m=20.0, start_ned_m=[0.0, 0.0, -height])
        assert [(leg.item_seq, leg.is_item_end) for leg in legs[:1]] == [(1, True)] and legs[0].length_m == 0.0


def test_a_take_off_above_the_vehicle_still_climbs_to_its_altitude() -> None:
    mission = Mission(items=[MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))])
    legs = mission_legs(mission, box_m=20.0, start_ned_m=[0.0, 0.0, -4.0])
    assert legs[0].item_seq == 1 and np.allclose(legs[0].target_ned_m, [0.0, 0.0, -10.0])


def test_a_hold_at_the_first_point_is_kept_when_the_plan_starts_there() -> None:
    """`mission show` plans from the first path point (no vehicle position): a first waypoint with hold_s 30, or a
    first loiter "here", lost its hold (no leg carried it), so the estimate was 30 s short."""
    from mission.legs import estimated_time_s, plan_legs

    mission = Mission(items=[MissionItem(ItemKind.WAYPOINT, ned_m=(0.0, 0.0, -10.0), hold_s=30.0),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))])
    legs = mission_legs(mission, box_m=20.0)
    assert (legs[0].item_seq, legs[0].length_m, legs[0].hold_s) == (1, 0.0, 30.0)
    assert estimated_time_s(legs, 3.0) == 30.0 + 30.0 / 3.0
    assert len(plan_legs([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], 20.0)) == 1  # no hold: the first point adds no leg
    assert plan_legs([[0.0, 0.0, 0.0]], 20.0, holds_s=[5.0])[0].hold_s == 5.0
