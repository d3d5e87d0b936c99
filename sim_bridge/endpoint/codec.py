"""MAVLink 2 (ardupilotmega dialect) framing per peer, on pymavlink's generated ``MAVLink`` class.

Each :class:`Channel` owns one ``MAVLink`` object: its parser state (so a truncated message on one link
never corrupts another) and its outgoing sequence numbers, as each ArduPilot channel has its own. Parsing is
robust: bad CRCs, garbage, truncated frames and unknown message ids are counted and skipped, never raised.
"""

from __future__ import annotations

import logging
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint.transport import Peer

log = logging.getLogger("sim_bridge.endpoint")

BAD_DATA_LOG_EVERY = 100  # log the first bad packet of a link and then every Nth


class Channel:
    """A peer plus its MAVLink codec state.

    :param peer: the byte transport
    :param system_id: our MAVLink system id (SYSID_THISMAV)
    :param component_id: our component id (1, the autopilot)
    """

    def __init__(self, peer: Peer, system_id: int, component_id: int = 1) -> None:
        self.peer = peer
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.bad_packets = 0
        self.received = 0

    @property
    def name(self) -> str:
        return self.peer.name

    def set_system_id(self, system_id: int) -> None:
        self.mav.srcSystem = system_id

    def decode(self, data: bytes) -> list[Any]:
        """All complete, valid messages in ``data`` (partial frames are kept for the next call)."""
        out: list[Any] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - pymavlink raises assorted types on malformed input
            self._bad(f"parser error: {exc}")
            # the parser may be left mid-frame: start clean rather than resynchronise on garbage
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return out
        for msg in msgs:
            if msg.get_type() in ("BAD_DATA", "UNKNOWN") or msg.get_msgId() < 0:
                self._bad(getattr(msg, "reason", msg.get_type()))
                continue
            self.received += 1
            out.append(msg)
        return out

    def _bad(self, reason: str) -> None:
        self.bad_packets += 1
        if self.bad_packets == 1 or self.bad_packets % BAD_DATA_LOG_EVERY == 0:
            log.warning("%s: ignored malformed MAVLink data (%s); %d so far", self.name, reason, self.bad_packets)

    def send(self, msg: Any) -> None:
        """Encode with this channel's sequence number and hand to the transport."""
        if self.peer.closed:
            return
        self.peer.send(msg.pack(self.mav))
