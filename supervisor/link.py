"""The MAVLink link: transports (UDP, TCP, serial) with reconnect, the pymavlink codec, and signing.

Layers, bottom up:

* ``Endpoint`` / ``parse_url``: a URL as MAVProxy spells it (``udpin:H:P``, ``udpout:H:P``, ``tcp:H:P``,
  ``/dev/ttyAMA0:921600``).
* ``Transport`` subclasses: open/read/write/close one socket or serial port; no MAVLink knowledge.
* ``MavLink``: one I/O thread that owns the transport (opens it, reconnects with back-off, reads, writes)
  and decodes with its own pymavlink parser; decoded messages are handed to the asyncio loop with
  ``call_soon_threadsafe``. Encoding happens in the caller (the event loop) with a separate pymavlink
  encoder, so the event loop never blocks on I/O and the parser and encoder share no state.

Nothing here knows about vehicles, modes or missions (see telemetry.py / executor.py).
"""

from __future__ import annotations

import collections
import importlib.util
import logging
import os
import select
import socket
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

log = logging.getLogger("supervisor.link")

MAV_COMP_ID_ONBOARD_COMPUTER = 191
_EPOCH_2015_S = 1420070400


class LinkError(RuntimeError):
    """A link that cannot be configured (bad URL, unusable signing key)."""


@dataclass(frozen=True)
class Endpoint:
    """Where the autopilot is: kind 'udpin' | 'udpout' | 'tcp' | 'serial'."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str) -> Endpoint:
    """Parse a MAVProxy-style connection URL.

    :param url: ``udpin:HOST:PORT`` (we listen), ``udpout:HOST:PORT`` (we send first), ``tcp:HOST:PORT``
        (we connect), or a serial device ``/dev/ttyAMA0:921600`` (``DEVICE:BAUD`` or ``DEVICE,BAUD``).
    :raises LinkError: naming the URL and the expected forms.
    """
    expected = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/DEVICE:BAUD"
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpin", "udpout", "udp", "tcp"):
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host or not port_s.isdigit() or not 0 < int(port_s) < 65536:
            raise LinkError(f"bad link URL {url!r}: {expected}")
        kind = "udpin" if scheme == "udp" else scheme
        return Endpoint(kind=kind, host=host, port=int(port_s))
    if url.startswith("/"):
        for delim in (":", ","):
            device, sep3, baud_s = url.rpartition(delim)
            if sep3 and baud_s.isdigit() and device:
                return Endpoint(kind="serial", device=device, baud=int(baud_s))
        return Endpoint(kind="serial", device=url, baud=115200)
    raise LinkError(f"bad link URL {url!r}: {expected}")


# --- transports -------------------------------------------------------------------------------------------


class Transport:
    """One byte pipe. ``read`` returns b"" when nothing is waiting; errors raise OSError."""

    datagram = False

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
    """udpin: bind and answer whoever spoke last; udpout: send to the address, read its replies."""

    datagram = True

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.sock: socket.socket | None = None
        self.peer: tuple[str, int] | None = None if endpoint.kind == "udpin" else (endpoint.host, endpoint.port)

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if self.endpoint.kind == "udpin":
            sock.bind((self.endpoint.host, self.endpoint.port))
        sock.setblocking(False)
        self.sock = sock

    def fileno(self) -> int:
        assert self.sock is not None
        return self.sock.fileno()

    def read(self) -> bytes:
        assert self.sock is not None
        try:
            data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:  # ICMP port unreachable from an earlier send: peer not up yet
            return b""
        if self.endpoint.kind == "udpin":
            self.peer = addr
        return data

    def write(self, data: bytes) -> None:
        if self.sock is None or self.peer is None:
            raise BlockingIOError("no UDP peer yet")
        try:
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
    """Read a MAVLink 2 signing key: 32 raw bytes, or 64 hex digits (whitespace ignored).

    :raises LinkError: missing or unreadable file, a mode other than owner-only (0600/0400), the wrong length.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise LinkError(f"{path}: signing key file does not exist") from None
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise LinkError(f"{path}: signing key file has mode {stat.S_IMODE(st.st_mode):04o}; "
                        "expected 0600 (readable by its owner only)")
    try:
        raw = path.read_bytes()
    except OSError as exc:  # mode 0600 but another owner: the service user cannot read it
        raise LinkError(f"{path}: cannot read the signing key ({exc.strerror}); it must be owned by the user "
                        f"the daemon runs as (chown rl-supervisor: {path})") from None
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    raise LinkError(f"{path}: signing key must be 32 raw bytes or 64 hex digits, got {len(raw)} bytes")


def _signing_timestamp_now() -> int:
    """MAVLink signing timestamp: 10 µs units since 2015-01-01."""
    return int(max(time.time() - _EPOCH_2015_S, 0) * 100_000)


# --- the link ---------------------------------------------------------------------------------------------


@dataclass
class LinkStats:
    """Counters, read by `supervisor status` and the tests."""

    connected: bool = False
    connects: int = 0
    rx_messages: int = 0
    rx_bad: int = 0
    rx_rejected_unsigned: int = 0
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
    """

    def __init__(self, url: str, source_system: int = 1, source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None, reconnect_after_s: float = 5.0,
                 max_backoff_s: float = 5.0) -> None:
        self.endpoint = parse_url(url)
        if self.endpoint.kind == "serial" and importlib.util.find_spec("serial") is None:
            raise LinkError(f"link {url!r} is a serial port, which needs pyserial (pip install pyserial)")
        self.url = url
        self.source_system = source_system
        self.source_component = source_component
        self.signing_key = signing_key
        self.reconnect_after_s = reconnect_after_s
        self.max_backoff_s = max_backoff_s
        self.stats = LinkStats()
        self.mav = self._make_codec(self._tx_sink(), link_id=0, sign=True)
        self._rx = self._make_codec(None, link_id=0, sign=False)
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
            codec.signing.secret_key = self.signing_key
            codec.signing.link_id = link_id
            codec.signing.timestamp = _signing_timestamp_now()
            codec.signing.sign_outgoing = sign
            codec.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
        return codec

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
        self.stats.connected = True
        self.stats.connects += 1
        log.info("link: %s open (connection %d)", self.endpoint, self.stats.connects)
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
            self.stats.connected = True
            self.stats.connects += 1
            if transport.datagram:
                self._flush(transport, final=True)
                self._live_datagram = transport
            log.info("link: %s open (connection %d)", self.endpoint, self.stats.connects)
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
            msgs = self._rx.parse_buffer(data) or []
            if transport.datagram and self._rx.buf_len() > 0:
                # one datagram is one unit: a truncated frame must not swallow the start of the next datagram
                self.stats.rx_bad += 1
                self._rx.buf = bytearray()
                self._rx.buf_index = 0
                self._rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    reason = getattr(m, "reason", "")
                    if "signature" in str(reason):
                        self.stats.rx_rejected_unsigned += 1
                    else:
                        self.stats.rx_bad += 1
                    continue
                batch.append(m)
        if batch:
            self.stats.rx_messages += len(batch)
            self.stats.last_rx_wall = t_rx
            self._deliver(batch, t_rx)
