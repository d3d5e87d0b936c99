"""Byte transports of the endpoint: a TCP server with reconnecting clients, udpin and udpout.

Everything is non-blocking and driven by one ``selectors`` loop owned by the server, so a slow or vanished
client can never stall the physics: TCP output is buffered per client and a client whose buffer passes
``MAX_TCP_BACKLOG_BYTES`` has whole messages dropped (counted and logged) instead of blocking; UDP sends
that would block are dropped the same way. Output is queued and written by :meth:`Peer.flush`, which the
server calls once per physics chunk and after handling input: one system call per batch instead of one per
message (on loopback each send wakes the client, which costs far more than the send).

No MAVLink here: a :class:`Peer` moves bytes, the codec layer
(``codec.py``) turns them into messages.

URLs are spelled as MAVProxy spells them: ``tcp:HOST:PORT`` (we are the server), ``udpin:HOST:PORT`` (we
listen; replies go to whoever sent to us) and ``udpout:HOST:PORT`` (we send there; replies on the same
socket are accepted).
"""

from __future__ import annotations

import errno
import logging
import selectors
import socket
import struct
import sys
import time
from collections.abc import Callable

from mission.link_url import LinkUrl, LinkUrlError, parse_link_url

log = logging.getLogger("sim_bridge.endpoint")

MAX_TCP_BACKLOG_BYTES = 1 << 20  # per TCP client; beyond it whole messages are dropped
MAX_UDPIN_PEERS = 8  # distinct remote addresses remembered per udpin endpoint
UDPIN_PEER_IDLE_S = 60.0  # wall seconds of silence after which a udpin peer is forgotten
# wall seconds of silence after which a udpin peer may give its slot to a newcomer when all are taken (a
# client calls a vehicle lost after 3 s without HEARTBEAT; every live client sends at least that often)
UDPIN_PEER_STALE_S = 5.0
READ_CHUNK_BYTES = 65536
UDP_DATAGRAM_BYTES = 1400  # fits one Ethernet frame, should a user point a udpout at a real network
UDP_RECEIVE_BUFFER_BYTES = 1 << 20  # asked for (the kernel caps it at net.core.rmem_max): absorbs bursts
# Linux counts the datagrams it dropped because a socket's receive buffer was full and, with SO_RXQ_OVFL
# set, hands the running total to recvmsg as ancillary data; sim-bridge reports it (a sender outpacing us)
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40) if sys.platform.startswith("linux") else None

SCHEMES = ("tcp", "udpin", "udpout")


EndpointUrl = LinkUrl  # a parsed listen URL: kind "tcp" (we serve), "udpin" or "udpout"


def parse_url(url: str) -> LinkUrl:
    """Parse ``tcp:HOST:PORT``, ``udpin:HOST:PORT`` or ``udpout:HOST:PORT`` (``mission.link_url``).

    :raises ValueError: naming the URL and what is wrong with it
    """
    try:
        return parse_link_url(url, schemes=SCHEMES, serial=False)
    except LinkUrlError as exc:
        raise ValueError(f"listen URL {url!r}: {exc.why}") from None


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
OnConnect = Callable[[Peer], None]
# handles a peer's bytes; returns how many messages in them prove a MAVLink peer (valid frames, and with
# signing on, verified signatures): a udpin endpoint gives a new address a slot only for that
OnData = Callable[[Peer, bytes], int]
OnDisconnect = Callable[[Peer], None]


class Endpoint:
    """A bound socket (or listening TCP socket) registered with the selector."""

    def __init__(self, url: EndpointUrl, selector: selectors.BaseSelector, on_connect: OnConnect,
                 on_data: OnData, on_disconnect: OnDisconnect) -> None:
        self.url = url
        self.selector = selector
        self.on_connect = on_connect
        self.on_data = on_data
        self.on_disconnect = on_disconnect

    def bound_url(self) -> str:
        raise NotImplementedError

    def handle(self, key: selectors.SelectorKey, events: int) -> None:
        raise NotImplementedError

    def housekeeping(self) -> None:
        """Periodic duties (forgetting idle UDP peers, reporting dropped messages)."""
        for peer in self.all_peers():
            peer.report_drops()

    def all_peers(self) -> list[Peer]:
        """Every peer currently reachable through this endpoint."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class TcpServerEndpoint(Endpoint):
    """``tcp:HOST:PORT``: accepts any number of clients, each a :class:`TcpPeer`; clients may reconnect."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((self.url.host, self.url.port))
        self.listener.listen(8)
        self.listener.setblocking(False)
        self.selector.register(self.listener, selectors.EVENT_READ, (self, None))
        self.peers: list[TcpPeer] = []
        self._count = 0

    def bound_url(self) -> str:
        host, port = self.listener.getsockname()[:2]
        return f"tcp:{host}:{port}"

    def all_peers(self) -> list[Peer]:
        return list(self.peers)

    def _update_interest(self, peer: TcpPeer) -> None:
        if peer.closed:
            return
        peer.write_interest = peer.wants_write
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if peer.write_interest else 0)
        try:
            self.selector.modify(peer.sock, events, (self, peer))
        except (KeyError, ValueError):
            pass

    def handle(self, key: selectors.SelectorKey, events: int) -> None:
        peer = key.data[1]
        if peer is None:
            self._accept()
            return
        if events & selectors.EVENT_WRITE:
            peer.flush()
        if events & selectors.EVENT_READ and not peer.closed:
            try:
                data = peer.sock.recv(READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop(peer, f"receive failed: {exc}")
                return
            if not data:
                self._drop(peer, "closed by client")
                return
            self.on_data(peer, data)

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.warning("%s: accept failed: %s", self.url, exc)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._count += 1
            peer = TcpPeer(f"{self.bound_url()} client#{self._count} {addr[0]}:{addr[1]}", sock,
                           self._update_interest, self._forget)
            self.peers.append(peer)
            self.selector.register(sock, selectors.EVENT_READ, (self, peer))
            log.info("client connected: %s", peer.name)
            self.on_connect(peer)

    def _drop(self, peer: TcpPeer, why: str) -> None:
        peer.close(why)

    def _forget(self, peer: TcpPeer) -> None:
        """TcpPeer.close's callback: runs before the socket is closed, so its descriptor cannot be reused yet."""
        try:
            self.selector.unregister(peer.sock)
        except (KeyError, ValueError):
            pass
        if peer in self.peers:
            self.peers.remove(peer)
            self.on_disconnect(peer)

    def close(self) -> None:
        for peer in list(self.peers):
            self._drop(peer, "sim-bridge stopping")
        try:
            self.selector.unregister(self.listener)
        except (KeyError, ValueError):
            pass
        self.listener.close()


class UdpInEndpoint(Endpoint):
    """``udpin:HOST:PORT``: listens; a sender address becomes a :class:`UdpPeer` once it has sent MAVLink.

    A datagram from an unknown address is decoded on a trial peer; only when it holds a valid frame (with
    signing on, a correctly signed one) does the address keep the peer, so a spray of junk from new ports
    takes no slot. With all ``MAX_UDPIN_PEERS`` slots taken, a newcomer takes the slot of the longest silent
    peer only if that one has been silent for ``UDPIN_PEER_STALE_S``: a live client is never pushed out.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((self.url.host, self.url.port))
        self.sock.setblocking(False)
        self.receiver = UdpReceiver(self.sock, self.bound_url())
        self.selector.register(self.sock, selectors.EVENT_READ, (self, None))
        self.peers: dict[tuple[str, int], UdpPeer] = {}
        self.refused_sources = 0  # datagrams from unknown addresses that earned no slot

    def bound_url(self) -> str:
        host, port = self.sock.getsockname()[:2]
        return f"udpin:{host}:{port}"

    def all_peers(self) -> list[Peer]:
        return list(self.peers.values())

    def handle(self, key: selectors.SelectorKey, events: int) -> None:
        for _ in range(64):  # bounded, so a flood cannot monopolise the loop
            try:
                data, addr = self.receiver.recv()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # a previous sendto's ICMP error surfaces here on Linux; not fatal
                if exc.errno != errno.ECONNREFUSED:
                    log.warning("%s: receive failed: %s", self.bound_url(), exc)
                return
            peer = self.peers.get(addr)
            if peer is None:
                self._newcomer(addr, data)
            elif self.on_data(peer, data) > 0:
                peer.last_heard_wall_s = time.monotonic()  # junk from a peer does not keep it alive

    def _newcomer(self, addr: tuple[str, int], data: bytes) -> None:
        """A datagram from an address without a slot: a trial peer, kept only if the datagram was MAVLink."""
        now = time.monotonic()
        stale: UdpPeer | None = None
        if len(self.peers) >= MAX_UDPIN_PEERS:
            oldest = min(self.peers.values(), key=lambda p: p.last_heard_wall_s)
            if now - oldest.last_heard_wall_s < UDPIN_PEER_STALE_S:
                self._refuse_source(addr, "every peer slot is taken by a live client")
                return
            stale = oldest
        peer = UdpPeer(f"{self.bound_url()} peer {addr[0]}:{addr[1]}", self.sock, addr)
        self.on_connect(peer)
        admitted = False
        try:
            admitted = self.on_data(peer, data) > 0
        finally:
            if not admitted:  # (also when handling raised: the trial must not linger in the server)
                peer.closed = True  # nothing it queued (the greeting HEARTBEAT) leaves
                self.on_disconnect(peer)
        if not admitted:
            self._refuse_source(addr, "no valid MAVLink frame in its datagram")
            return
        if stale is not None:
            self._forget(stale, f"its slot given to a new peer after {now - stale.last_heard_wall_s:.0f} s of "
                                "silence")
        peer.last_heard_wall_s = now
        self.peers[addr] = peer
        log.info("client connected: %s", peer.name)

    def _refuse_source(self, addr: tuple[str, int], why: str) -> None:
        self.refused_sources += 1
        log.info("%s: ignored a datagram from %s:%d (%s); %d such datagrams so far", self.bound_url(), addr[0],
                 addr[1], why, self.refused_sources)

    def _forget(self, peer: UdpPeer, why: str) -> None:
        self.peers.pop(peer.addr, None)
        peer.closed = True
        peer.report_drops()
        log.info("client disconnected: %s (%s)", peer.name, why)
        self.on_disconnect(peer)

    def housekeeping(self) -> None:
        super().housekeeping()
        now = time.monotonic()
        for peer in list(self.peers.values()):
            if now - peer.last_heard_wall_s > UDPIN_PEER_IDLE_S:
                self._forget(peer, f"silent for {UDPIN_PEER_IDLE_S:.0f} s")
        self.receiver.report()

    def close(self) -> None:
        for peer in self.peers.values():
            peer.report_drops()
        self.receiver.report()
        try:
            self.selector.unregister(self.sock)
        except (KeyError, ValueError):
            pass
        self.sock.close()


class UdpOutEndpoint(Endpoint):
    """``udpout:HOST:PORT``: sends to that address from an ephemeral port; whatever arrives is accepted."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((self.url.host, 0))
        self.sock.setblocking(False)
        self.receiver = UdpReceiver(self.sock, str(self.url))
        self.selector.register(self.sock, selectors.EVENT_READ, (self, None))
        self.peer = UdpPeer(f"{self.url} (sending)", self.sock, (self.url.host, self.url.port))
        self.heard = False

    def bound_url(self) -> str:
        return str(self.url)

    def all_peers(self) -> list[Peer]:
        return [self.peer]

    def start(self) -> None:
        """The peer exists from the start: we talk first."""
        self.on_connect(self.peer)

    def handle(self, key: selectors.SelectorKey, events: int) -> None:
        for _ in range(64):
            try:
                data, _addr = self.receiver.recv()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno != errno.ECONNREFUSED:
                    log.warning("%s: receive failed: %s", self.url, exc)
                return
            if not self.heard:
                log.info("client connected: %s (first datagram received)", self.peer.name)
                self.heard = True
            self.on_data(self.peer, data)

    def housekeeping(self) -> None:
        super().housekeeping()
        self.receiver.report()

    def close(self) -> None:
        self.peer.report_drops()
        self.receiver.report()
        try:
            self.selector.unregister(self.sock)
        except (KeyError, ValueError):
            pass
        self.sock.close()


def open_endpoint(url: str, selector: selectors.BaseSelector, on_connect: OnConnect, on_data: OnData,
                  on_disconnect: OnDisconnect) -> Endpoint:
    """Bind the socket for one listen URL.

    :raises ValueError: malformed URL
    :raises OSError: the address cannot be bound (message names the URL)
    """
    parsed = parse_url(url)
    cls = {"tcp": TcpServerEndpoint, "udpin": UdpInEndpoint, "udpout": UdpOutEndpoint}[parsed.kind]
    try:
        return cls(parsed, selector, on_connect, on_data, on_disconnect)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot open {url}: {exc.strerror}") from None
