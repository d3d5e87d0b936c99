"""The MAVLink connection to one autopilot: an I/O thread (or, for UDP, the event loop) that owns the transport,
opens and reconnects it with back-off, writes what the encoders queued and hands decoded batches to the loop.
"""

from __future__ import annotations

import collections
import importlib.util
import logging
import os
import select
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from mission.signing import (  # noqa: E402
    SigningKeyError,
    SigningKeyUnreadableError,
    SigningStreams,
    install_signing,
    read_signing_key,
)
from supervisor.link.receive import Receiver  # noqa: E402
from supervisor.link.stats import LinkStats  # noqa: E402
from supervisor.link.transport import LinkError, Transport, make_transport, parse_url  # noqa: E402

log = logging.getLogger("supervisor.link")

MAV_COMP_ID_ONBOARD_COMPUTER = 191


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
        self.receiver = Receiver(lambda: self._make_codec(None, link_id=0, sign=False), self.stats, autopilot)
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

    def _opened(self, transport: Transport) -> None:
        """Bookkeeping for a transport just opened, in either reading mode."""
        self.receiver.fresh_parser()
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
        batch = self.receiver.read(transport)
        if batch:
            self.stats.rx_messages += len(batch)
            self.stats.last_rx_wall = t_rx
            self._deliver(batch, t_rx)
