"""Items as an upload and a download carry them: through MISSION_ITEM_INT's int32 degE7 x/y and back."""

from __future__ import annotations

from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.mavlink_items import WireItem

_MAV = mavlink.MAVLink(None)


def over_mavlink(items: Sequence[WireItem]) -> list[WireItem]:
    """The items encoded as MISSION_ITEM_INT messages and read back, as the vehicle receives and serves them."""
    return [WireItem.from_message(item.to_message(_MAV, 1, 1)) for item in items]
