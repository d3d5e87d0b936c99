"""The byte peers of the endpoint: one TCP client or UDP remote each, with buffered, never-blocking output.

Output is queued and written by :meth:`Peer.flush`; what cannot leave is dropped, counted and logged.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import sys
import time
from collections.abc import Callable

log = logging.getLogger("sim_bridge.endpoint")

MAX_TCP_BACKLOG_BYTES = 1 << 20  # per TCP client; beyond it whole messages are dropped
UDP_DATAGRAM_BYTES = 1400  # fits one Ethernet frame, should a user point a udpout at a real network
UDP_RECEIVE_BUFFER_BYTES = 1 << 20  # asked for (the kernel caps it at net.core.rmem_max): absorbs bursts
# Linux counts the datagrams it dropped because a socket's receive buffer was full and, with SO_RXQ_OVFL
# set, hands the running total to recvmsg as ancillary data; sim-bridge reports it (a sender outpacing us)
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40) if sys.platform.startswith("linux") else None
READ_CHUNK_BYTES = 65536  # one recv / recvfrom


class Peer:
    """One remote party: the unit that gets its own MAVLink channel (parser, sequence numbers, streams).

    :param name: for log lines, e.g. ``tcp:127.0.0.1:5760 client 127.0.0.1:40312``
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.closed = False
        self.dropped_messages = 0
        self._drops_reported = 0
        self._drop_why = ""

    def send(self, data: bytes) -> None:
        """Queue one encoded message (never blocks); :meth:`flush` writes the queue."""
        raise NotImplementedError

    def flush(self) -> None:
        """Write what is queued, as far as the socket takes it now."""
        raise NotImplementedError

    @property
    def pending_bytes(self) -> int:
        """Bytes queued and not yet written."""
        raise NotImplementedError

    def _note_drop(self, why: str, messages: int = 1) -> None:
        first = self.dropped_messages == 0
        self.dropped_messages += messages
        self._drop_why = why
        if first:
            log.warning("%s: dropping outgoing messages (%s); the count follows", self.name, why)
            self._drops_reported = messages

    def report_drops(self) -> None:
        """Log how many outgoing messages were dropped, if more than last told (housekeeping and close call
        it, so the count is never lost)."""
        if self.dropped_messages > self._drops_reported:
            log.warning("%s: %d outgoing messages dropped so far (last: %s)", self.name, self.dropped_messages,
                        self._drop_why)
            self._drops_reported = self.dropped_messages


class TcpPeer(Peer):
    """A connected TCP client with an output buffer."""

    def __init__(self, name: str, sock: socket.socket, on_writable_change: Callable[[TcpPeer], None],
                 on_close: Callable[[TcpPeer], None]) -> None:
        super().__init__(name)
        self.sock = sock
        self._out = bytearray()
        self._on_writable_change = on_writable_change
        self._on_close = on_close
        self.write_interest = False  # whether the selector watches this socket for writability

    @property
    def wants_write(self) -> bool:
        return bool(self._out)

    @property
    def pending_bytes(self) -> int:
        return len(self._out)

    def send(self, data: bytes) -> None:
        if self.closed:
            return
        if len(self._out) + len(data) > MAX_TCP_BACKLOG_BYTES:
            self._note_drop(f"client not reading, {len(self._out)} bytes backlog")
            return
        self._out += data

    def flush(self) -> None:
        """Write as much of the backlog as the socket takes now."""
        if self.closed or not self._out:
            return
        try:
            sent = self.sock.send(self._out)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self.close(f"send failed: {exc}")
            return
        del self._out[:sent]
        if bool(self._out) != self.write_interest:
            self._on_writable_change(self)

    def close(self, why: str) -> None:
        """Forget the client: unregister its socket (while its descriptor is still ours), then close it."""
        if self.closed:
            return
        self.closed = True
        self._out.clear()
        self._on_close(self)
        self.report_drops()
        log.info("client disconnected: %s (%s)", self.name, why)
        try:
            self.sock.close()
        except OSError:
            pass


class UdpPeer(Peer):
    """A remote UDP address reached through a shared socket; queued messages leave packed into datagrams of
    at most ``UDP_DATAGRAM_BYTES`` (MAVLink parsers take several messages per datagram)."""

    def __init__(self, name: str, sock: socket.socket, addr: tuple[str, int]) -> None:
        super().__init__(name)
        self.sock = sock
        self.addr = addr
        self.last_heard_wall_s = time.monotonic()
        self._queue: list[bytes] = []
        self._queued_bytes = 0

    @property
    def pending_bytes(self) -> int:
        return self._queued_bytes

    def send(self, data: bytes) -> None:
        if not self.closed:
            self._queue.append(data)
            self._queued_bytes += len(data)

    def flush(self) -> None:
        if not self._queue:
            return
        queue, self._queue = self._queue, []
        self._queued_bytes = 0
        datagram = bytearray()
        messages = 0
        for data in queue:
            if datagram and len(datagram) + len(data) > UDP_DATAGRAM_BYTES:
                self._sendto(bytes(datagram), messages)
                datagram.clear()
                messages = 0
            datagram += data
            messages += 1
        if datagram:
            self._sendto(bytes(datagram), messages)

    def _sendto(self, datagram: bytes, messages: int) -> None:
        try:
            self.sock.sendto(datagram, self.addr)
        except (BlockingIOError, InterruptedError):
            self._note_drop("socket buffer full", messages)
        except OSError as exc:
            # ECONNREFUSED after an ICMP port-unreachable: nobody listens there (yet); keep trying quietly
            if exc.errno not in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                self._note_drop(f"sendto failed: {exc}", messages)


class UdpReceiver:
    """Reads datagrams from a UDP socket and reports the datagrams the kernel dropped before we read them.

    :param sock: a bound, non-blocking UDP socket (its receive buffer is enlarged here)
    :param name: the endpoint, for the log line
    """

    def __init__(self, sock: socket.socket, name: str) -> None:
        self.sock = sock
        self.name = name
        self.kernel_dropped = 0  # the kernel's running total, as last heard
        self._reported = 0
        self._next_report_wall_s = 0.0
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
        except OSError:
            pass
        self._ovfl = False
        if _SO_RXQ_OVFL is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
                self._ovfl = True
            except OSError:
                pass

    def recv(self) -> tuple[bytes, tuple[str, int]]:
        """One datagram and its sender; raises what ``recvfrom`` raises (BlockingIOError when none is left)."""
        if not self._ovfl:
            data, addr = self.sock.recvfrom(READ_CHUNK_BYTES)
            return data, (addr[0], addr[1])
        data, ancillary, _flags, addr = self.sock.recvmsg(READ_CHUNK_BYTES, socket.CMSG_SPACE(4))
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(value) >= 4:
                self.kernel_dropped = max(self.kernel_dropped, struct.unpack("I", value[:4])[0])
        if self.kernel_dropped > self._reported and time.monotonic() >= self._next_report_wall_s:
            self.report()
        return data, (addr[0], addr[1])

    def report(self) -> None:
        """Log the kernel's drop count if it grew since the last report (at most once a wall second from
        :meth:`recv`; the endpoint's housekeeping and close call it too, so the final count is told)."""
        if self.kernel_dropped <= self._reported:
            return
        log.warning("%s: %d datagrams dropped by the kernel so far (receive buffer full: a sender outpaces "
                    "sim-bridge)", self.name, self.kernel_dropped)
        self._reported = self.kernel_dropped
        self._next_report_wall_s = time.monotonic() + 1.0


# callbacks the server gives the endpoints
