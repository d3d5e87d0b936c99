"""Where the autopilot is (a MAVProxy-style URL) and the byte pipes to it: UDP, TCP and serial transports.
Bytes only: no MAVLink, no signing, no reconnect policy (that is ``supervisor.link.connection``).
"""

from __future__ import annotations

import socket
from dataclasses import replace
from typing import Any

from mission.link_url import LinkUrl, LinkUrlError, parse_link_url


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
