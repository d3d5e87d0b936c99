"""The link layer over real loopback sockets: URL parsing, garbage datagrams, signing, TCP reconnect."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time

import pytest

from supervisor.link import LinkError, MavLink, load_signing_key, mavlink2, parse_url

KEY = bytes(range(32))


def wait_for(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.parametrize("url, kind, where", [
    ("udpin:127.0.0.1:14550", "udpin", ("127.0.0.1", 14550)),
    ("udpout:127.0.0.1:14551", "udpout", ("127.0.0.1", 14551)),
    ("udp:127.0.0.1:14552", "udpin", ("127.0.0.1", 14552)),
    ("tcp:127.0.0.1:5760", "tcp", ("127.0.0.1", 5760)),
])  # fmt: skip
def test_parse_network_urls(url, kind, where):
    ep = parse_url(url)
    assert ep.kind == kind and (ep.host, ep.port) == where


def test_parse_serial_urls():
    assert parse_url("/dev/ttyAMA0:921600").device == "/dev/ttyAMA0"
    assert parse_url("/dev/ttyAMA0:921600").baud == 921600
    assert parse_url("/dev/ttyUSB0,57600").baud == 57600
    assert parse_url("/dev/ttyACM0").baud == 115200


@pytest.mark.parametrize("url", ["udpin:127.0.0.1", "tcp::5760", "udpout:127.0.0.1:99999", "foo:1:2", "ttyAMA0"])
def test_bad_urls_raise_with_expected_forms(url):
    with pytest.raises(LinkError, match="expected udpin:HOST:PORT"):
        parse_url(url)


def test_an_unreadable_signing_key_names_the_owner_to_fix(tmp_path, monkeypatch):
    from pathlib import Path

    key = tmp_path / "signing.key"
    key.write_bytes(KEY)
    key.chmod(0o600)

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", denied)  # as a root-owned 0600 key is to the service user
    with pytest.raises(LinkError, match=r"cannot read the signing key \(Permission denied\).*chown rl-supervisor"):
        load_signing_key(key)


def test_signing_key_file_rules(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    raw.chmod(0o600)
    assert load_signing_key(raw) == KEY
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    hexed.chmod(0o600)
    assert load_signing_key(hexed) == KEY
    hexed.chmod(0o640)
    with pytest.raises(LinkError, match="mode 0640; expected 0600"):
        load_signing_key(hexed)
    short = tmp_path / "short.key"
    short.write_bytes(b"abc")
    short.chmod(0o600)
    with pytest.raises(LinkError, match="32 raw bytes or 64 hex digits"):
        load_signing_key(short)
    with pytest.raises(LinkError, match="does not exist"):
        load_signing_key(tmp_path / "missing.key")


class Peer:
    """A UDP socket with a pymavlink codec (sysid 1 compid 1)."""

    def __init__(self, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        if key:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.addr = None

    def recv(self):
        data, self.addr = self.sock.recvfrom(65535)
        return data

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def heartbeat(self):
        return mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3)


def _start(link: MavLink):
    got: list = []
    link.start(lambda msgs, t: got.extend(msgs))
    return got


def test_udpout_roundtrip_and_garbage_datagrams_are_counted_not_fatal():
    peer = Peer()
    link = MavLink(f"udpout:127.0.0.1:{peer.port}")
    got = _start(link)
    try:
        link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        data = peer.recv()
        decoded = mavlink2.MAVLink(None).parse_buffer(data)
        assert decoded[0].get_type() == "HEARTBEAT" and decoded[0].get_srcComponent() == 191
        for junk in (b"\x00" * 40, os.urandom(300), b"\xfd\x09\x00\x00", b"\xfe" * 17, b""):
            peer.sock.sendto(junk, peer.addr)
        # a frame cut in half must not swallow the next good datagram
        whole = peer.heartbeat().pack(peer.mav)
        peer.sock.sendto(whole[:7], peer.addr)
        peer.send(peer.heartbeat())
        wait_for(lambda: any(m.get_type() == "HEARTBEAT" for m in got), 2.0, "a heartbeat after garbage")
        assert link.stats.rx_bad >= 3
    finally:
        link.close()


def test_signing_refuses_unsigned_and_wrongly_signed_packets():
    signed, unsigned, wrong = Peer(KEY), Peer(), Peer(bytes(32))
    links = [MavLink(f"udpout:127.0.0.1:{p.port}", signing_key=KEY) for p in (signed, unsigned, wrong)]
    results = [_start(link) for link in links]
    try:
        for link, peer in zip(links, (signed, unsigned, wrong), strict=True):
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            data = peer.recv()
            assert data[0] == 0xFD and data[2] & 0x01, "our packets must be signed"
            for _ in range(3):
                peer.send(peer.heartbeat())
        wait_for(lambda: len(results[0]) >= 3, 2.0, "signed heartbeats accepted")
        wait_for(lambda: links[1].stats.rx_rejected_unsigned >= 3, 2.0, "unsigned refused")
        wait_for(lambda: links[2].stats.rx_rejected_unsigned >= 3, 2.0, "wrong key refused")
        assert results[1] == [] and results[2] == []
    finally:
        for link in links:
            link.close()


def test_tcp_reconnects_after_the_server_drops_it():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    server.settimeout(5.0)
    port = server.getsockname()[1]
    link = MavLink(f"tcp:127.0.0.1:{port}", max_backoff_s=0.5)
    got = _start(link)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        conn, _ = server.accept()
        conn.sendall(mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3).pack(mav))
        wait_for(lambda: len(got) == 1, 2.0, "first heartbeat")
        conn.close()  # the autopilot side goes away
        conn2, _ = server.accept()  # the link comes back by itself
        conn2.sendall(mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 5, 4, 3).pack(mav))
        wait_for(lambda: len(got) == 2, 2.0, "heartbeat after reconnect")
        assert link.stats.connects == 2 and "closed" in link.stats.last_error
        conn2.close()
    finally:
        link.close()
        server.close()


def test_tcp_keeps_trying_while_nobody_listens():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nobody listens here
    link = MavLink(f"tcp:127.0.0.1:{port}", max_backoff_s=0.2)
    _start(link)
    try:
        wait_for(lambda: "cannot open" in link.stats.last_error, 2.0, "a connect failure")
        assert link.stats.connects == 0
    finally:
        link.close()


def test_udp_silence_reopens_the_socket():
    peer = Peer()
    link = MavLink(f"udpout:127.0.0.1:{peer.port}", reconnect_after_s=0.3)
    _start(link)
    try:
        wait_for(lambda: link.stats.connects >= 2, 3.0, "a reopen after silence")
        assert "silent" in link.stats.last_error
    finally:
        link.close()


def test_send_never_blocks_the_caller():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = MavLink(f"udpin:127.0.0.1:{port}")  # nobody has spoken to us: no peer to send to
    _start(link)
    try:
        # nobody to send to: every call returns at once (a blocking one would hang here until the suite's
        # timeout) and what cannot be sent is dropped and counted, never queued without bound
        for _ in range(2000):
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        assert threading.current_thread() is threading.main_thread()
        wait_for(lambda: link.stats.tx_dropped > 0, 2.0, "drops counted")
        assert link.stats.tx_messages == 0 and len(link._tx_queue) <= link._tx_queue.maxlen < 2000
    finally:
        link.close()


def test_udp_read_by_the_event_loop_and_reopened_after_silence():
    import asyncio

    peer = Peer()

    async def main():
        loop = asyncio.get_running_loop()
        link = MavLink(f"udpout:127.0.0.1:{peer.port}", reconnect_after_s=0.3)
        got = []
        link.start(lambda msgs, t: got.append((threading.current_thread().name, msgs)), loop)
        link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        await loop.run_in_executor(None, peer.recv)
        peer.send(peer.heartbeat())
        for _ in range(100):
            if got:
                break
            await asyncio.sleep(0.01)
        assert got and got[0][0] == threading.main_thread().name  # delivered on the loop, no hand-over
        for _ in range(200):
            if link.stats.connects >= 2:
                break
            await asyncio.sleep(0.01)
        assert link.stats.connects >= 2 and "silent" in link.stats.last_error
        link.close()

    asyncio.run(main())


def test_serial_link_over_a_pty_and_reopen_after_the_port_goes_away():
    import pty

    master, slave = pty.openpty()
    import tty

    tty.setraw(slave)
    path = os.ttyname(slave)
    link = MavLink(f"{path}:115200", reconnect_after_s=0.3, max_backoff_s=0.2)
    got = _start(link)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        wait_for(lambda: link.stats.connected, 2.0, "the serial port open")
        os.write(master, mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3).pack(mav))
        wait_for(lambda: len(got) == 1, 2.0, "a heartbeat over the serial port")
        link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        wait_for(lambda: link.stats.tx_messages >= 1, 2.0, "a write to the serial port")
        data = os.read(master, 1024)
        assert mavlink2.MAVLink(None).parse_buffer(data)[0].get_srcComponent() == 191
        wait_for(lambda: link.stats.connects >= 2, 3.0, "a reopen after silence")
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_signing_link_ids_stay_a_byte_over_many_encoders():
    """Each mission download takes a fresh encoder; the 256th must still sign (a link id is one byte)."""
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    ids = []
    for _ in range(600):
        enc = link.make_encoder()
        ids.append(enc.signing.link_id)
        enc.heartbeat_send(18, 8, 0, 0, 4, 3)  # encoding (and signing) must work for every one
    assert min(ids) == 1 and max(ids) == 255 and ids[:3] == [1, 2, 3] and ids[255] == 1
    link.close()


def test_serial_link_without_pyserial_is_refused_at_construction(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "serial" else real(name, *a))
    with pytest.raises(LinkError, match="needs pyserial"):
        MavLink("/dev/ttyAMA0:921600")


@contextlib.contextmanager
def _small_buffer_tcp_pair():
    """A connected TcpTransport and the server's socket, both with 4 KiB buffers, so a burst fills them."""
    from supervisor.link.transport import Endpoint, TcpTransport

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    tr = TcpTransport(Endpoint(kind="tcp", host="127.0.0.1", port=server.getsockname()[1]))
    tr.open()
    conn, _ = server.accept()
    try:
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        tr.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        yield tr, conn
    finally:
        tr.close()
        conn.close()
        server.close()


def test_tcp_write_keeps_the_tail_of_a_frame_the_socket_did_not_take():
    with _small_buffer_tcp_pair() as (tr, conn):
        frame = bytes(range(256)) * 4  # 1 KiB, written until the socket buffers are full (nobody reads)
        written = 0
        with pytest.raises(ConnectionResetError, match="not reading"):
            for _ in range(10_000):
                tr.write(frame)
                written += len(frame)
        # everything the socket took plus what is pending is exactly what was written, in order
        conn.setblocking(True)
        conn.settimeout(1.0)
        pending = bytes(tr._pending)
        got = bytearray()
        try:
            while True:
                chunk = conn.recv(1 << 16)
                if not chunk:
                    break
                got += chunk
                if len(got) + len(pending) >= written + len(frame):
                    break
        except TimeoutError:
            pass
        stream = bytes(got) + pending
        assert len(stream) == written + len(frame)
        assert stream == frame * (len(stream) // len(frame))


def test_tcp_pending_tail_is_flushed_by_an_empty_write_when_the_socket_drains():
    """The I/O loop selects for writability while ``wants_write`` and then calls ``write(b"")``: that must send
    what a full socket did not take, in order, without the next message."""
    with _small_buffer_tcp_pair() as (tr, conn):
        frame = bytes(range(256)) * 2
        written = 0
        while not tr.wants_write:  # until the socket refuses part of a frame
            tr.write(frame)
            written += len(frame)
        assert 0 < len(tr._pending) <= type(tr).MAX_BACKLOG_BYTES
        got = bytearray()
        conn.settimeout(0.5)
        deadline = time.monotonic() + 5.0
        while (tr.wants_write or len(got) < written) and time.monotonic() < deadline:
            try:
                got += conn.recv(1 << 16)
            except TimeoutError:
                pass
            if tr.wants_write:
                tr.write(b"")
        assert not tr.wants_write and bytes(got) == frame * (written // len(frame))
