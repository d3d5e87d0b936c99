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
import time
from collections.abc import Callable

from mission.link_url import LinkUrl, LinkUrlError, parse_link_url
from sim_bridge.endpoint.peers import (  # noqa: F401 - MAX_TCP_BACKLOG_BYTES and Peer are imported from here too
    MAX_TCP_BACKLOG_BYTES,
    READ_CHUNK_BYTES,
    Peer,
    TcpPeer,
    UdpPeer,
    UdpReceiver,
)

log = logging.getLogger("sim_bridge.endpoint")

MAX_UDPIN_PEERS = 8  # distinct remote addresses remembered per udpin endpoint
UDPIN_PEER_IDLE_S = 60.0  # wall seconds of silence after which a udpin peer is forgotten
# wall seconds of silence after which a udpin peer may give its slot to a newcomer when all are taken (a
# client calls a vehicle lost after 3 s without HEARTBEAT; every live client sends at least that often)
UDPIN_PEER_STALE_S = 5.0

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
