"""One connected link's state as the server keeps it: its codec, its message rates, its parameter-list queue.

ArduPilot's rates and queues are per link (GCS_MAVLINK instance); so are these.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_bridge.endpoint.codec import Channel
from sim_bridge.endpoint.param_protocol import PARAM_LIST_BURST


@dataclass
class Stream:
    """One telemetry message's rate on one link (simulated seconds)."""

    interval_s: float
    next_due_s: float


@dataclass
class LinkState:
    """Per-channel state: the codec and this link's message rates (ArduPilot's rates are per link)."""

    channel: Channel
    streams: dict[int, Stream] = field(default_factory=dict)
    param_next: int | None = None  # index of the next PARAM_VALUE of a requested list, None when idle
    param_tokens: float = float(PARAM_LIST_BURST)
    param_refilled_wall_s: float = 0.0
    active: bool = False  # has received MAVLink (ArduPilot's mavlink_active): forwarded HEARTBEATs go to it
    link_id: int = 0  # our link id in this link's signatures
