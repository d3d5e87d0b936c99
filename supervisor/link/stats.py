"""What the link counts (``LinkStats``, read by `supervisor status` and the tests) and its warning that a flood
cannot turn into a flood of journal lines (``RateLimitedWarning``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("supervisor.link")

RATE_LIMITED_LOG_S = 10.0  # at most one warning per kind this often (a flood must not flood the journal)


@dataclass
class LinkStats:
    """Counters, read by `supervisor status` and the tests."""

    connected: bool = False
    connects: int = 0
    rx_messages: int = 0
    rx_bad: int = 0
    rx_rejected_unsigned: int = 0  # unsigned, badly signed, or a replayed/old signing timestamp
    rx_foreign: int = 0  # udpin: datagrams from an address other than the pinned autopilot's (dropped)
    rx_unpinned: int = 0  # udpin: datagrams dropped before the autopilot's first HEARTBEAT pinned it
    peer: str = ""  # udpin: the pinned autopilot's address; udpout: the address we are connected to
    tx_messages: int = 0
    tx_dropped: int = 0
    last_rx_wall: float = 0.0  # time.monotonic() of the last decoded message, 0 = never
    last_error: str = ""


class RateLimitedWarning:
    """A warning logged at most every ``RATE_LIMITED_LOG_S``, with how many occurrences it stands for."""

    def __init__(self) -> None:
        self.last_s = -RATE_LIMITED_LOG_S
        self.pending = 0

    def __call__(self, fmt: str, *args: Any) -> None:
        self.pending += 1
        now = time.monotonic()
        if now - self.last_s >= RATE_LIMITED_LOG_S:
            log.warning(fmt + " (%d since the last such warning)", *args, self.pending)
            self.last_s = now
            self.pending = 0
