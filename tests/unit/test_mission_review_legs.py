"""Leg planning against what ArduCopter's AUTO really flies (review findings)."""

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
    # no vertical leg down over the start: the first leg already heads for the waypoint
    assert legs[0].target_ned_m[0] > 0.0 and legs[0].item_seq == 2
    assert np.allclose(legs[-1].target_ned_m, [30.0, 0.0, -10.0])


def test_a_take_off_above_the_vehicle_still_climbs_to_its_altitude() -> None:
    mission = Mission(items=[MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
                             MissionItem(ItemKind.WAYPOINT, ned_m=(30.0, 0.0, -10.0))])
    legs = mission_legs(mission, box_m=20.0, start_ned_m=[0.0, 0.0, -4.0])
    assert legs[0].item_seq == 1 and np.allclose(legs[0].target_ned_m, [0.0, 0.0, -10.0])
