"""What the item protocols (mission, fence, rally) share: the timeout clock, one upload's state, the item checks.

MissionItemProtocol's base state machine in ArduPilot; ``mission_server.py`` and ``geo_items.py`` run it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

REQUEST_RETRY_S = 1.0
UPLOAD_TIMEOUT_S = 8.0

Send = Callable[[Any, Any], None]  # (channel, message)
StatusText = Callable[[int, str], None]


def item_refusal(up: Any, msg: Any) -> int | None:
    """MissionItemProtocol::handle_mission_item's checks of an item, in its order: outside an upload (ERROR),
    the seq (INVALID_SEQUENCE; the upload goes on), then the sender (DENIED). None when it may be stored."""
    if up is None:
        return mavlink.MAV_MISSION_ERROR
    if msg.seq != up.next_seq:
        return mavlink.MAV_MISSION_INVALID_SEQUENCE
    if msg.get_srcSystem() != up.sysid or msg.get_srcComponent() != up.compid:
        return mavlink.MAV_MISSION_DENIED
    return None


class TransferClock:
    """Elapsed time for transfer timeouts: wall seconds, or the larger of wall and simulated in lock-step.

    :param sim_time: returns simulated seconds
    :param lockstep: whether simulated time only moves on request
    """

    def __init__(self, sim_time: Callable[[], float], lockstep: bool) -> None:
        self.sim_time = sim_time
        self.lockstep = lockstep

    def stamp(self) -> tuple[float, float]:
        return time.monotonic(), self.sim_time()

    def elapsed(self, stamp: tuple[float, float]) -> float:
        wall = time.monotonic() - stamp[0]
        return max(wall, self.sim_time() - stamp[1]) if self.lockstep else wall


@dataclass
class Upload:
    """One upload in progress: who sends, how many items, the next seq, when we last heard and asked."""

    channel: Any
    sysid: int
    compid: int
    count: int
    next_seq: int
    last_receive: tuple[float, float]
    last_request: tuple[float, float]
