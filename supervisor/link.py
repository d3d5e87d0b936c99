"""The MAVLink link: transports (UDP, TCP, serial) with reconnect, the pymavlink codec, and signing.

Layers, bottom up:

* ``Endpoint`` / ``parse_url``: a URL as MAVProxy spells it (``udpin:H:P``, ``udpout:H:P``, ``tcp:H:P``,
  ``/dev/ttyAMA0:921600``).
* ``Transport`` subclasses: open/read/write/close one socket or serial port; no MAVLink knowledge.
* ``MavLink``: one I/O thread that owns the transport (opens it, reconnects with back-off, reads, writes)
  and decodes with its own pymavlink parser; decoded messages are handed to the asyncio loop with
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

from __future__ import annotations

import collections
import importlib.util
import logging
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from mission.link_url import LinkUrl, LinkUrlError, parse_link_url  # noqa: E402
from mission.signing import (  # noqa: E402
    SigningKeyError,
    SigningKeyUnreadableError,
    SigningStreams,
    install_signing,
    read_signing_key,
)
from supervisor.telemetry import is_vehicle_heartbeat  # noqa: E402

log = logging.getLogger("supervisor.link")

MAV_COMP_ID_ONBOARD_COMPUTER = 191
RATE_LIMITED_LOG_S = 10.0  # at most one warning per kind this often (a flood must not flood the journal)


class LinkError(RuntimeError):
    """A link that cannot be configured (bad URL, unusable signing key)."""


Endpoint = LinkUrl  # where the autopilot is: kind 'udpin' | 'udpout' | 'tcp' | 'serial'
_KINDS = ("udpin", "udpout", "udp", "tcp")  # udp: MAVProxy's spelling of udpin


def parse_url(url: str) -> Endpoint:
    """Parse a MAVProxy-style connection URL (``mission.link_url``) into what the daemon can open.

    :param url: ``udpin:HOST:PORT`` (we listen), ``udpout:HOST:PORT`` (we send first), ``tcp:HOST:PORT``
        (we connect), or a serial device ``/dev/ttyAMA0:921600`` (``DEVICE:BAUD`` or ``DEVICE,BAUD``).
    :raises LinkError: naming the URL and the expected forms.
    """
    expected = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/DEVICE:BAUD"
    try:
        ep = parse_link_url(url, schemes=_KINDS)
    except LinkUrlError:
        raise LinkError(f"bad link URL {url!r}: {expected}") from None
    if ep.kind == "serial" and not ep.device.startswith("/"):  # a Windows COMn: not on the companion computer
        raise LinkError(f"bad link URL {url!r}: {expected}")
    return replace(ep, kind="udpin") if ep.kind == "udp" else ep


# --- transports -------------------------------------------------------------------------------------------


class Transport:
    """One byte pipe. ``read`` returns b"" when nothing is waiting; errors raise OSError."""

    datagram = False
    pins = False  # True: many senders can reach it, and MavLink pins the autopilot's address (udpin)

    @property
    def wants_write(self) -> bool:
        """Bytes accepted by ``write`` are still waiting for the socket to take them."""
        return False

    def open(self) -> None:
        raise NotImplementedError

    def fileno(self) -> int:
        raise NotImplementedError

    def read(self) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpTransport(Transport):
    """udpout: a socket connected to the address (only its datagrams come in); udpin: bind, and answer only the
    pinned autopilot (``pin``), whose address ``MavLink`` chooses from what ``read`` saw (``source``)."""

    datagram = True

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.sock: socket.socket | None = None
        self.pins = endpoint.kind == "udpin"
        self.source: tuple[str, int] | None = None  # sender of the datagram ``read`` returned last
        self.peer: tuple[str, int] | None = None  # udpin: the pinned autopilot; udpout: unused (connected)

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            if self.endpoint.kind == "udpin":
                sock.bind((self.endpoint.host, self.endpoint.port))
            else:
                # a connected UDP socket takes datagrams from that address only (the kernel filters)
                sock.connect((self.endpoint.host, self.endpoint.port))
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        self.sock = sock

    def pin(self, addr: tuple[str, int]) -> None:
        self.peer = addr

    def fileno(self) -> int:
        assert self.sock is not None
        return self.sock.fileno()

    def read(self) -> bytes:
        assert self.sock is not None
        try:
            data, self.source = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:  # ICMP port unreachable from an earlier send: peer not up yet
            return b""
        return data

    def write(self, data: bytes) -> None:
        if self.sock is None:
            raise BlockingIOError("UDP socket closed")
        try:
            if self.endpoint.kind == "udpout":
                self.sock.send(data)
            elif self.peer is None:
                raise BlockingIOError("no autopilot pinned yet")
            else:
                self.sock.sendto(data, self.peer)
        except ConnectionRefusedError:
            pass  # the peer is not listening (yet); UDP is fire and forget

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class TcpTransport(Transport):
    """A TCP client (ArduPilot SITL and sim-bridge serve TCP)."""

    MAX_BACKLOG_BYTES = 1 << 16  # a peer that stopped reading: reconnect rather than queue without end

    @property
    def wants_write(self) -> bool:
        return bool(self._pending)

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.sock: socket.socket | None = None
        self._pending = bytearray()

    def open(self) -> None:
        sock = socket.create_connection((self.endpoint.host, self.endpoint.port), timeout=2.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.sock = sock
        self._pending = bytearray()

    def fileno(self) -> int:
        assert self.sock is not None
        return self.sock.fileno()

    def read(self) -> bytes:
        assert self.sock is not None
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        if not data:
            raise ConnectionResetError("TCP peer closed the connection")
        return data

    def write(self, data: bytes) -> None:
        """Send what the socket takes now and keep the rest for the next write: a stream must never lose the
        tail of a frame (the peer would misparse everything after it)."""
        assert self.sock is not None
        self._pending += data
        try:
            sent = self.sock.send(self._pending)
        except (BlockingIOError, InterruptedError):
            sent = 0
        del self._pending[:sent]
        if len(self._pending) > self.MAX_BACKLOG_BYTES:
            raise ConnectionResetError(f"TCP peer not reading ({len(self._pending)} bytes waiting)")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class SerialTransport(Transport):
    """A serial port (pyserial), e.g. the Raspberry Pi's /dev/ttyAMA0 wired to the autopilot's TELEM port."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.port: Any = None

    def open(self) -> None:
        import serial  # pyserial (a dependency of ours); imported only for serial links

        self.port = serial.Serial(self.endpoint.device, self.endpoint.baud, timeout=0, write_timeout=0.5)

    def fileno(self) -> int:
        return int(self.port.fileno())

    def read(self) -> bytes:
        n = self.port.in_waiting
        return bytes(self.port.read(n)) if n else b""

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None


def make_transport(endpoint: Endpoint) -> Transport:
    if endpoint.kind in ("udpin", "udpout"):
        return UdpTransport(endpoint)
    if endpoint.kind == "tcp":
        return TcpTransport(endpoint)
    return SerialTransport(endpoint)


# --- signing ----------------------------------------------------------------------------------------------


def load_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key (``mission.signing.read_signing_key``: 32 raw bytes or 64 hex digits, mode
    0600/0400).

    :raises LinkError: missing or unreadable file (naming the owner it needs), a loose mode, the wrong length.
    """
    try:
        return read_signing_key(path)
    except SigningKeyUnreadableError as exc:  # mode 0600 but another owner: the service user cannot read it
        raise LinkError(f"{exc}; it must be owned by the user the daemon runs as "
                        f"(chown rl-supervisor: {Path(path)})") from None
    except SigningKeyError as exc:
        raise LinkError(str(exc)) from None


class _RateLimitedWarning:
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


# --- the link ---------------------------------------------------------------------------------------------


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


class _TxBuffer:
    """File-like sink for the pymavlink encoder: queues bytes for the I/O thread and wakes it."""

    def __init__(self, link: MavLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link._enqueue(bytes(data))


MessageSink = Callable[[list[Any], float], None]


class MavLink:
    """A MAVLink connection to one autopilot, owned by an I/O thread.

    :param url: connection URL (see ``parse_url``).
    :param source_system: our system id.
    :param source_component: our component id (191, MAV_COMP_ID_ONBOARD_COMPUTER).
    :param signing_key: 32-byte secret; when given, outgoing packets are signed and unsigned or badly
        signed incoming packets are refused (counted in ``stats.rx_rejected_unsigned``).
    :param reconnect_after_s: silence (no decodable message) after which the transport is reopened.
    :param max_backoff_s: longest wait between reconnect attempts (back-off doubles from 0.2 s).
    :param autopilot: the autopilot's (sysid, compid): a udpin link pins the sender of its HEARTBEAT.
    """

    def __init__(self, url: str, source_system: int = 1, source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None, reconnect_after_s: float = 5.0,
                 max_backoff_s: float = 5.0, autopilot: tuple[int, int] = (1, 1)) -> None:
        self.endpoint = parse_url(url)
        if self.endpoint.kind == "serial" and importlib.util.find_spec("serial") is None:
            raise LinkError(f"link {url!r} is a serial port, which needs pyserial (pip install pyserial)")
        self.url = url
        self.source_system = source_system
        self.source_component = source_component
        self.signing_key = signing_key
        self.reconnect_after_s = reconnect_after_s
        self.max_backoff_s = max_backoff_s
        self.autopilot = autopilot
        self.stats = LinkStats()
        # the verified stream timestamps and the signing clock, kept across reconnects (see the module docstring)
        self._streams = SigningStreams()
        self.mav = self._make_codec(self._tx_sink(), link_id=0, sign=True)
        self._rx = self._make_codec(None, link_id=0, sign=False)
        self._warn_foreign = _RateLimitedWarning()
        self._warn_refused = _RateLimitedWarning()
        self._last_pinned: tuple[str, int] | None = None
        self._tx_lock = threading.Lock()
        self._tx_queue: collections.deque[bytes] = collections.deque(maxlen=1000)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sink: MessageSink | None = None
        self._loop: Any = None
        self._next_link_id = 1
        self._live_datagram: Transport | None = None  # the open UDP transport, written to directly
        self._in_loop = False
        self._loop_transport: Transport | None = None
        self._loop_handle: Any = None

    # codec ---------------------------------------------------------------------------------------------
    def _tx_sink(self) -> _TxBuffer:
        return _TxBuffer(self)

    def _make_codec(self, file: Any, link_id: int, sign: bool) -> Any:
        codec = mavlink2.MAVLink(file, srcSystem=self.source_system, srcComponent=self.source_component)
        codec.robust_parsing = True
        if self.signing_key is not None:
            install_signing(codec, self.signing_key, link_id=link_id, streams=self._streams, sign_outgoing=sign)
        return codec

    def _fresh_parser(self) -> None:
        """A new connection gets a new parser (no half frame or state from the last one); the streams'
        verified signing timestamps carry over (see the module docstring). Called by the reading side."""
        self._rx = self._make_codec(None, link_id=0, sign=False)

    def _opened(self, transport: Transport) -> None:
        """Bookkeeping for a transport just opened, in either reading mode."""
        self._fresh_parser()
        self.stats.connected = True
        self.stats.connects += 1
        log.info("link: %s open (connection %d)", self.endpoint, self.stats.connects)
        if self.endpoint.kind == "udpout":
            self.stats.peer = f"{self.endpoint.host}:{self.endpoint.port}"
            if self.stats.connects == 1:
                log.info("link: udpout takes datagrams from %s only (connected socket)", self.stats.peer)
        elif transport.pins:
            self.stats.peer = ""

    def make_encoder(self) -> Any:
        """A second encoder (own sequence numbers and signing link id) for use from another thread."""
        link_id = self._next_link_id  # 1..255 in turn (0 is the main encoder's); a signing link id is a byte
        self._next_link_id = self._next_link_id % 255 + 1
        return self._make_codec(self._tx_sink(), link_id=link_id, sign=True)

    def send(self, msg: Any) -> None:
        """Encode and queue one message (never blocks on I/O). Call from the event loop thread only."""
        self.mav.send(msg)

    def _enqueue(self, data: bytes) -> None:
        transport = self._live_datagram
        if transport is not None:
            # UDP: a non-blocking sendto straight from the caller saves a thread hop (and a GIL hand-over);
            # it never blocks, and the queue below keeps order only matters for stream transports
            try:
                with self._tx_lock:
                    transport.write(data)
                self.stats.tx_messages += 1
                return
            except OSError:
                self.stats.tx_dropped += 1
                return
        with self._tx_lock:
            if len(self._tx_queue) == self._tx_queue.maxlen:
                self.stats.tx_dropped += 1
            self._tx_queue.append(data)
        try:
            os.write(self._wake_w, b"\0")
        except BlockingIOError:
            pass  # the pipe is full, so the thread is awake already

    # lifecycle -----------------------------------------------------------------------------------------
    def start(self, sink: MessageSink, loop: Any | None = None) -> None:
        """Start receiving; ``sink(messages, t_rx_monotonic)`` gets every decoded batch.

        With a ``loop``, UDP links are read by the loop itself (``add_reader`` on the non-blocking socket: no
        thread hand-over on the latency path) and other links by the I/O thread, which hands batches over
        with ``call_soon_threadsafe``. Without a loop, everything runs in the I/O thread and ``sink`` is
        called there.
        """
        self._sink = sink
        self._loop = loop
        if loop is not None and self.endpoint.kind in ("udpin", "udpout"):
            self._in_loop = True
            self._loop_backoff_s = 0.2
            self._open_in_loop()
            return
        self._thread = threading.Thread(target=self._run, name=f"mavlink-{self.endpoint.kind}", daemon=True)
        self._thread.start()

    # UDP read by the event loop --------------------------------------------------------------------------
    def _open_in_loop(self) -> None:
        self._loop_handle = None
        if self._stop.is_set():
            return
        transport = make_transport(self.endpoint)
        try:
            transport.open()  # non-blocking: socket() + bind()
        except OSError as exc:
            self.stats.last_error = f"cannot open {self.endpoint}: {exc}"
            log.warning("link: %s; retrying in %.1f s", self.stats.last_error, self._loop_backoff_s)
            self._loop_handle = self._loop.call_later(self._loop_backoff_s, self._open_in_loop)
            self._loop_backoff_s = min(self._loop_backoff_s * 2, self.max_backoff_s)
            return
        self._loop_transport = transport
        self._opened(transport)
        self._flush(transport, final=True)
        self._live_datagram = transport
        self._opened_at = time.monotonic()
        self._loop.add_reader(transport.fileno(), self._on_readable, transport)
        self._loop_handle = self._loop.call_later(0.2, self._watch_silence, transport)

    def _on_readable(self, transport: Transport) -> None:
        try:
            self._read(transport)
            self._loop_backoff_s = 0.2
        except OSError as exc:
            self._reopen_in_loop(transport, f"{self.endpoint}: {exc}")

    def _watch_silence(self, transport: Transport) -> None:
        last = max(self.stats.last_rx_wall, self._opened_at)
        if time.monotonic() - last > self.reconnect_after_s:
            self._reopen_in_loop(transport, f"{self.endpoint}: silent for {self.reconnect_after_s:.1f} s")
        else:
            self._loop_handle = self._loop.call_later(0.2, self._watch_silence, transport)

    def _reopen_in_loop(self, transport: Transport, why: str) -> None:
        self.stats.last_error = why
        log.warning("link: %s; reopening", why)
        self._close_loop_transport(transport)
        self._loop_handle = self._loop.call_later(self._loop_backoff_s, self._open_in_loop)
        self._loop_backoff_s = min(self._loop_backoff_s * 2, self.max_backoff_s)

    def _close_loop_transport(self, transport: Transport) -> None:
        try:
            self._loop.remove_reader(transport.fileno())
        except (OSError, ValueError, AssertionError):
            pass
        self._live_datagram = None
        self.stats.connected = False
        transport.close()
        self._loop_transport = None

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop receiving, flush what is queued, close the transport (call from the loop in loop mode)."""
        self._stop.set()
        if self._in_loop:
            if self._loop_handle is not None:
                self._loop_handle.cancel()
            if self._loop_transport is not None:
                self._close_loop_transport(self._loop_transport)
        try:
            os.write(self._wake_w, b"\0")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout_s)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    # the I/O thread ------------------------------------------------------------------------------------
    def _deliver(self, msgs: list[Any], t_rx: float) -> None:
        if self._sink is None:
            return
        if self._in_loop:
            self._sink(msgs, t_rx)
        elif self._loop is not None:
            try:
                self._loop.call_soon_threadsafe(self._sink, msgs, t_rx)
            except RuntimeError:  # loop closed during shutdown
                pass
        else:
            self._sink(msgs, t_rx)

    def _run(self) -> None:
        backoff_s = 0.2
        while not self._stop.is_set():
            transport = make_transport(self.endpoint)
            try:
                transport.open()
            except Exception as exc:  # OSError, or a driver's own error: log it and retry, never die silently
                self.stats.last_error = f"cannot open {self.endpoint}: {type(exc).__name__}: {exc}"
                log.warning("link: %s; retrying in %.1f s", self.stats.last_error, backoff_s)
                self._stop.wait(backoff_s)
                backoff_s = min(backoff_s * 2, self.max_backoff_s)
                continue
            self._opened(transport)
            if transport.datagram:
                self._flush(transport, final=True)
                self._live_datagram = transport
            opened = time.monotonic()
            try:
                self._pump(transport, opened)
                backoff_s = 0.2
            except Exception as exc:  # an OSError is the usual; anything else is logged whole, then reconnect
                self.stats.last_error = f"{self.endpoint}: {type(exc).__name__}: {exc}"
                if isinstance(exc, OSError):
                    log.warning("link: %s; reconnecting in %.1f s", self.stats.last_error, backoff_s)
                else:
                    log.exception("link: unexpected error; reconnecting in %.1f s", backoff_s)
                self._stop.wait(backoff_s)
                backoff_s = min(backoff_s * 2, self.max_backoff_s)
            finally:
                self._live_datagram = None
                self.stats.connected = False
                self._flush(transport, final=True)
                transport.close()

    def _pump(self, transport: Transport, opened: float) -> None:
        """Read/write until stop, an I/O error, or too long a silence (then return so the caller reopens)."""
        fd = transport.fileno()
        while not self._stop.is_set():
            # a stream's unsent tail goes out as soon as the socket takes it, not with the next message
            writable_wanted = [fd] if transport.wants_write else []
            readable, writable, _ = select.select([fd, self._wake_r], writable_wanted, [], 0.2)
            if writable:
                transport.write(b"")
            if self._wake_r in readable:
                try:
                    while os.read(self._wake_r, 4096):
                        pass
                except BlockingIOError:
                    pass
                self._flush(transport)
            if fd in readable:
                self._read(transport)
            last = max(self.stats.last_rx_wall, opened)
            if time.monotonic() - last > self.reconnect_after_s:
                self.stats.last_error = f"{self.endpoint}: silent for {self.reconnect_after_s:.1f} s"
                log.warning("link: %s; reopening", self.stats.last_error)
                return

    def _flush(self, transport: Transport, final: bool = False) -> None:
        while True:
            with self._tx_lock:
                if not self._tx_queue:
                    return
                data = self._tx_queue.popleft()
            try:
                transport.write(data)
                self.stats.tx_messages += 1
            except BlockingIOError:
                self.stats.tx_dropped += 1
            except OSError:
                self.stats.tx_dropped += 1
                if not final:
                    raise

    def _read(self, transport: Transport) -> None:
        t_rx = time.monotonic()
        batch: list[Any] = []
        for _ in range(64):  # bounded: do not starve writes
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
        if batch:
            self.stats.rx_messages += len(batch)
            self.stats.last_rx_wall = t_rx
            self._deliver(batch, t_rx)

    def _decode(self, transport: Transport, data: bytes) -> list[Any]:
        """The messages in ``data``; refused and broken frames are counted, not returned."""
        msgs = self._rx.parse_buffer(data) or []
        if transport.datagram and self._rx.buf_len() > 0:
            # one datagram is one unit: a truncated frame must not swallow the start of the next datagram
            self.stats.rx_bad += 1
            self._rx.buf = bytearray()
            self._rx.buf_index = 0
            self._rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    self.stats.rx_rejected_unsigned += 1
                    self._warn_refused("link: refused a frame: %s", self._rx.signing.last_refusal or reason)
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
