"""A carried command item whose x/y MISSION_ITEM_INT cannot carry (an unscaled camera/gimbal x
beyond int32, a 'latitude' of 500 deg) is refused when the mission is built, not by struct.error from pymavlink
in the middle of an upload (after MISSION_COUNT went out)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.mavlink_items import mission_to_wire
from mission.model import Mission, MissionError, MissionItem, Origin


@pytest.mark.parametrize(("command", "x"), [(203, 3e9), (1000, -1e12), (201, 500.0), (195, -91.0)])
def test_command_item_xy_that_cannot_be_sent_is_refused_with_the_command(command, x):
    with pytest.raises(MissionError, match=f"\\({command}\\) x/y"):
        MissionItem(kind="command", command=command, params=(0, 0, 0, 0, x, 0, 0))


@pytest.mark.parametrize(("command", "x"), [(203, 1.0), (1000, 2**31 - 1), (201, -35.36), (183, 0.0)])
def test_command_item_xy_in_range_still_packs(command, x):
    item = MissionItem(kind="command", command=command, params=(0, 0, 0, 0, x, 0, 0))
    mission = Mission(items=[MissionItem(kind="waypoint", ned_m=(1.0, 0.0, -5.0)), item], origin=Origin(47, 8, 400))
    mav = mavlink.MAVLink(None)
    for wire in mission_to_wire(mission):
        wire.to_message(mav, 1, 1).pack(mav)
