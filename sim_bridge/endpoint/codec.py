"""MAVLink 2 (ardupilotmega dialect) framing per peer, on pymavlink's generated ``MAVLink`` class.

Each :class:`Channel` owns one ``MAVLink`` object: its parser state (so a truncated message on one link
never corrupts another) and its outgoing sequence numbers, as each ArduPilot channel has its own. Parsing is
robust: bad CRCs, garbage, truncated frames and unknown message ids are counted and skipped, never raised.

With a signing key (GCS_Signing.cpp): everything sent is signed with the channel's link id, and of what
arrives only correctly signed frames are accepted, plus unsigned RADIO_STATUS and RADIO (ArduPilot's
``accept_unsigned_callback`` list; its exemption of MAVLINK_COMM_0, a USB port taken as secure, has no
counterpart here: every link of sim-bridge is a network socket). A refused frame is dropped without an
answer (no COMMAND_ACK), counted, and logged rate-limited.
"""

from __future__ import annotations

import logging
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.signing import SigningStreams, install_signing, remove_signing, stamp_outgoing
from sim_bridge.endpoint.transport import Peer

log = logging.getLogger("sim_bridge.endpoint")

BAD_DATA_LOG_EVERY = 100  # log the first bad packet of a link and then every Nth
# the only messages taken unsigned (or badly signed) while signing is on: GCS_Signing.cpp's accept_list
ACCEPT_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})


class Channel:
    """A peer plus its MAVLink codec state.

    :param peer: the byte transport
    :param system_id: our MAVLink system id (SYSID_THISMAV)
    :param component_id: our component id (1, the autopilot)
    :param datagrams: the peer delivers datagrams (UDP): a frame never spans two, so whatever a datagram
        leaves unfinished is dropped instead of swallowing the start of the next one
    """

    def __init__(self, peer: Peer, system_id: int, component_id: int = 1, datagrams: bool = False) -> None:
        self.peer = peer
        self.datagrams = datagrams
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.bad_packets = 0
        self.received = 0
        self.refused = 0  # frames refused for want of a valid signature
        self.verified = 0  # messages accepted with a verified signature
        self.signing = False

    @property
    def name(self) -> str:
        return self.peer.name

    def enable_signing(self, key: bytes, link_id: int, streams: SigningStreams,
                       initial_timestamp: int | None = None) -> None:
        """Sign what is sent and accept only correctly signed input (see the module docstring).

        :param link_id: this channel's link id in our signatures (ArduPilot: the channel number)
        :param streams: the stream table shared by all channels (a replay on another link is refused)
        """
        install_signing(self.mav, key, link_id=link_id % 256, streams=streams, accept_unsigned=ACCEPT_UNSIGNED,
                        initial_timestamp=initial_timestamp)
        self.signing = True

    def disable_signing(self) -> None:
        remove_signing(self.mav)
        self.signing = False

    def set_system_id(self, system_id: int) -> None:
        self.mav.srcSystem = system_id

    def decode(self, data: bytes) -> list[Any]:
        """All complete, valid messages in ``data`` (partial frames are kept for the next call)."""
        out: list[Any] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - pymavlink raises assorted types on malformed input
            self._bad(f"parser error: {exc}")
            self._reset_parser()  # the parser may be left mid-frame: start clean
            return out
        if self.datagrams and self.mav.buf_len() > 0:
            self._bad(f"{self.mav.buf_len()} bytes of an unfinished frame at the end of a datagram")
            self._reset_parser()
        for msg in msgs:
            if msg.get_type() in ("BAD_DATA", "UNKNOWN") or msg.get_msgId() < 0:
                reason = str(getattr(msg, "reason", msg.get_type()))
                if self.signing and "signature" in reason:
                    self._refuse(getattr(self.mav.signing, "last_refusal", "") or reason)
                else:
                    self._bad(reason)
                continue
            self.received += 1
            if msg.get_signed():
                self.verified += 1
            out.append(msg)
        return out

    def _refuse(self, why: str) -> None:
        self.refused += 1
        if self.refused == 1 or self.refused % BAD_DATA_LOG_EVERY == 0:
            log.warning("%s: refused a MAVLink message without a valid signature (%s); %d refused so far",
                        self.name, why, self.refused)

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def _bad(self, reason: str) -> None:
        self.bad_packets += 1
        if self.bad_packets == 1 or self.bad_packets % BAD_DATA_LOG_EVERY == 0:
            log.warning("%s: ignored malformed MAVLink data (%s); %d so far", self.name, reason, self.bad_packets)

    def send(self, msg: Any) -> None:
        """Encode with this channel's sequence number (then advance it) and hand to the transport."""
        if self.peer.closed:
            return
        if self.signing:  # never sign behind the wall clock (ArduPilot follows GPS time) nor a verified peer
            stamp_outgoing(self.mav)
        self.peer.send(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def forward(self, frame: bytes) -> None:
        """Hand another link's message to the transport as it was received (its sender, sequence number and
        any signature unchanged, as ArduPilot's _mavlink_resend_uart resends it); this channel's own
        sequence is not advanced."""
        if not self.peer.closed:
            self.peer.send(frame)
