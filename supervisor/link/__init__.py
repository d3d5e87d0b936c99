"""The daemon's MAVLink link to the autopilot: transports (UDP, TCP, serial) with reconnect, the pymavlink codec,
and signing. Importers take everything from here (``from supervisor.link import MavLink, parse_url, ...``).

Rooms, bottom up:

* ``transport``: ``Endpoint`` / ``parse_url``, a URL as MAVProxy spells it (``udpin:H:P``, ``udpout:H:P``,
  ``tcp:H:P``, ``/dev/ttyAMA0:921600``); ``Transport`` subclasses open/read/write/close one socket or serial
  port, with no MAVLink knowledge.
* ``receive``: ``Receiver``, the pymavlink parser of one connection, what it refuses and counts, udpin pinning.
* ``stats``: ``LinkStats``, the counters, and the rate-limited warning.
* ``connection``: ``MavLink``, one I/O thread that owns the transport (opens it, reconnects with back-off,
  reads, writes) and decodes with its ``Receiver``; decoded messages are handed to the asyncio loop with
  ``call_soon_threadsafe``. Encoding happens in the caller (the event loop) with a separate pymavlink
  encoder, so the event loop never blocks on I/O and the parser and encoder share no state.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html), by ``mission.signing`` (the one
implementation, sim-bridge's too) on every codec of the link, all sharing one ``SigningStreams``:

* an incoming signed frame's signature is checked first; only then its timestamp: it must be newer than the
  last one verified on its stream (link id, sysid, compid), and a stream seen for the first time may be at
  most 60 s behind the link's clock. Only then is the timestamp stored. (pymavlink stores it before checking
  the signature: one forged frame with a timestamp near 2^48 refused every genuine frame of its stream after.)
* the link's clock (``SigningStreams.now``) is the wall clock, never behind the newest verified received
  timestamp; every encoder signs with max(that clock, its own last timestamp + 1), so an autopilot whose
  clock is ahead of ours (GPS time) takes our frames, and an unverified frame moves nothing.
* a reconnect starts a fresh parser but keeps the streams' verified timestamps: they hold nothing a forger
  wrote, and dropping them would let anyone who recorded the link replay its last minute after forcing a
  reconnect (5 s of jamming). An autopilot that reboots with an older stored timestamp is refused only until
  it has taken our next signed HEARTBEAT, about a second: the MAVLink C library (ArduPilot's) moves its
  timestamp up to an accepted frame's, and ours is never behind the autopilot's last verified one.

Which UDP peer is the autopilot:

* ``udpout`` (we send to a fixed HOST:PORT): the socket is connected to that address, so the kernel drops
  datagrams from any other sender.
* ``udpin`` (we listen): nothing is taken or sent until a datagram holding the autopilot's own HEARTBEAT
  (its sysid/compid, a vehicle type; signed when signing is on) arrives; its sender is then pinned ("autopilot
  pinned at H:P" in the log) and datagrams from any other address are dropped and counted
  (``stats.rx_foreign``, logged at most every 10 s). Re-pinning happens only when the pinned address has sent
  nothing decodable for ``reconnect_after_s`` (the link reopens): then the first such HEARTBEAT from any
  address pins again.
* TCP and serial links have one peer by construction.

Nothing here knows about vehicles, modes or missions (see telemetry.py / executor.py), except which
HEARTBEAT is the autopilot's (``telemetry.is_vehicle_heartbeat``) for udpin pinning.
"""

from supervisor.link.connection import MAV_COMP_ID_ONBOARD_COMPUTER, MavLink, MessageSink, load_signing_key, mavlink2
from supervisor.link.receive import Receiver
from supervisor.link.stats import LinkStats
from supervisor.link.transport import Endpoint, LinkError, Transport, make_transport, parse_url

__all__ = [
    "MAV_COMP_ID_ONBOARD_COMPUTER",
    "Endpoint",
    "LinkError",
    "LinkStats",
    "MavLink",
    "MessageSink",
    "Receiver",
    "Transport",
    "load_signing_key",
    "make_transport",
    "mavlink2",
    "parse_url",
]
