"""The receiving half of the link: one pymavlink parser per connection, refused and broken frames counted, and on
a udpin link the autopilot's address pinned from its HEARTBEAT and every other sender dropped unparsed.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from supervisor.link.stats import LinkStats, RateLimitedWarning  # noqa: E402
from supervisor.link.transport import Transport, UdpTransport  # noqa: E402
from supervisor.telemetry import is_vehicle_heartbeat  # noqa: E402

log = logging.getLogger("supervisor.link")


class Receiver:
    """Bytes from a transport in, the autopilot's decoded messages out (the rules: ``supervisor.link``'s docstring).

    :param make_parser: a new pymavlink parser (with signing installed when the link signs); one per connection.
    :param stats: the link's counters, updated here for what is refused, dropped or pinned.
    :param autopilot: the autopilot's (sysid, compid): a udpin link pins the sender of its HEARTBEAT.
    """

    def __init__(self, make_parser: Callable[[], Any], stats: LinkStats, autopilot: tuple[int, int]) -> None:
        self._make_parser = make_parser
        self.parser = make_parser()
        self.stats = stats
        self.autopilot = autopilot
        self._warn_foreign = RateLimitedWarning()
        self._warn_refused = RateLimitedWarning()
        self._last_pinned: tuple[str, int] | None = None

    def fresh_parser(self) -> None:
        """A new connection gets a new parser (no half frame or state from the last one); the streams'
        verified signing timestamps carry over (see ``supervisor.link``'s docstring)."""
        self.parser = self._make_parser()

    def read(self, transport: Transport) -> list[Any]:
        """The messages waiting on ``transport`` (at most 64 reads: do not starve writes), the autopilot's only."""
        batch: list[Any] = []
        for _ in range(64):
            data = transport.read()
            if not data:
                break
            source = getattr(transport, "source", None)
            if transport.pins and transport.peer is not None and source != transport.peer:
                self.stats.rx_foreign += 1  # dropped unparsed: another sender cannot touch parser or signing state
                self._warn_foreign("link: dropped datagrams from %s:%s, not the autopilot pinned at %s",
                                   *(source or ("?", 0)), self.stats.peer)
                continue
            msgs = self._decode(transport, data)
            if transport.pins and transport.peer is None:
                if not any(self._is_autopilot_heartbeat(m) for m in msgs):
                    self.stats.rx_unpinned += 1  # nobody's until the autopilot's HEARTBEAT names its sender
                    continue
                self._pin(transport, source)
            batch.extend(msgs)
        return batch

    def _decode(self, transport: Transport, data: bytes) -> list[Any]:
        """The messages in ``data``; refused and broken frames are counted, not returned."""
        rx = self.parser
        msgs = rx.parse_buffer(data) or []
        if transport.datagram and rx.buf_len() > 0:
            # one datagram is one unit: a truncated frame must not swallow the start of the next datagram
            self.stats.rx_bad += 1
            rx.buf = bytearray()
            rx.buf_index = 0
            rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    self.stats.rx_rejected_unsigned += 1
                    self._warn_refused("link: refused a frame: %s", rx.signing.last_refusal or reason)
                else:
                    self.stats.rx_bad += 1
                continue
            good.append(m)
        return good

    def _is_autopilot_heartbeat(self, msg: Any) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.autopilot and is_vehicle_heartbeat(msg)

    def _pin(self, transport: Transport, addr: Any) -> None:
        assert isinstance(transport, UdpTransport) and addr is not None
        transport.pin(addr)
        self.stats.peer = f"{addr[0]}:{addr[1]}"
        if self._last_pinned is None or self._last_pinned == addr:
            log.info("link: autopilot pinned at %s", self.stats.peer)
        else:  # only after the old address went silent for reconnect_after_s and the link reopened
            log.warning("link: autopilot pinned at %s (was %s:%s, silent until the link reopened)",
                        self.stats.peer, *self._last_pinned)
        self._last_pinned = addr
