"""Which UDP sender the link takes as the autopilot (supervisor/link/__init__.py module docstring), over real loopback
sockets: udpout takes only the address it sends to; udpin pins the sender of the autopilot's first HEARTBEAT,
drops everyone else, and re-pins only after the pinned address went silent and the link reopened."""

from __future__ import annotations

import socket
import time

from supervisor.link import MavLink, mavlink2

OUR_HEARTBEAT = mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


def wait_for(pred, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Sender:
    """A loopback UDP socket speaking MAVLink as ``sysid``/``compid``."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.addr = self.sock.getsockname()
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def send(self, msg, to) -> None:
        self.sock.sendto(msg.pack(self.mav), to)

    def heartbeat(self, to, mav_type: int = 2) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(mav_type, 3, 0x51, 4, 4, 3), to)

    def statustext(self, text: str, to) -> None:
        self.send(mavlink2.MAVLink_statustext_message(4, text.encode()), to)

    def drain(self) -> int:
        """Datagrams waiting for us (what the link sent here)."""
        n = 0
        while True:
            try:
                self.sock.recvfrom(65535)
            except TimeoutError:
                return n
            n += 1

    def close(self) -> None:
        self.sock.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def texts(got: list) -> list[str]:
    return [m.text for m in got if m.get_type() == "STATUSTEXT"]


def test_udpout_takes_datagrams_only_from_the_address_it_sends_to():
    autopilot, intruder = Sender(), Sender()
    link = MavLink(f"udpout:127.0.0.1:{autopilot.addr[1]}")
    got: list = []
    link.start(lambda msgs, _t: got.extend(msgs))
    try:
        link.send(OUR_HEARTBEAT)
        _, ours = autopilot.sock.recvfrom(65535)
        intruder.statustext("injected", ours)  # the daemon's own port, from another one
        autopilot.statustext("genuine", ours)
        wait_for(lambda: texts(got), 2.0, "the autopilot's STATUSTEXT")
        # the intruder's was sent first: had it been taken it would be here before the genuine one
        assert texts(got) == ["genuine"]
        assert link.stats.peer == f"127.0.0.1:{autopilot.addr[1]}"
    finally:
        link.close()
        autopilot.close()
        intruder.close()


def test_udpin_pins_the_first_autopilot_heartbeat_and_drops_everyone_else():
    port = free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", reconnect_after_s=1.0)
    ours = ("127.0.0.1", port)
    autopilot, flooder, gcs = Sender(), Sender(), Sender(sysid=255, compid=190)
    got: list = []
    link.start(lambda msgs, _t: got.extend(msgs))
    try:
        wait_for(lambda: link.stats.connected, 2.0, "the socket bound")
        flooder.sock.sendto(b"\x00", ours)  # a 1-byte datagram first
        gcs.heartbeat(ours, mav_type=6)  # a GCS's HEARTBEAT does not pin
        autopilot.heartbeat(ours, mav_type=18)  # nor a companion sharing the autopilot's ids
        autopilot.statustext("before the heartbeat", ours)
        wait_for(lambda: link.stats.rx_unpinned >= 3, 2.0, "datagrams before the pin dropped")
        assert got == [] and link.stats.peer == ""
        autopilot.heartbeat(ours)
        wait_for(lambda: link.stats.peer, 2.0, "the autopilot pinned")
        assert link.stats.peer == f"127.0.0.1:{autopilot.addr[1]}"
        for _ in range(20):
            flooder.sock.sendto(b"\x00", ours)
        flooder.heartbeat(ours)  # even a valid autopilot HEARTBEAT from another address
        flooder.statustext("injected", ours)
        wait_for(lambda: link.stats.rx_foreign >= 22, 2.0, "the flood dropped")
        for _ in range(5):
            link.send(OUR_HEARTBEAT)
        autopilot.statustext("genuine", ours)
        wait_for(lambda: texts(got), 2.0, "the autopilot's STATUSTEXT")
        assert texts(got) == ["genuine"]
        assert autopilot.drain() == 5 and flooder.drain() == 0, "our messages went to the flooder"
        # re-pin: only once the pinned address has been silent past reconnect_after_s and the link reopened
        connects = link.stats.connects
        wait_for(lambda: link.stats.connects > connects, 3.0, "a reopen after the autopilot's silence")
        flooder.heartbeat(ours)
        wait_for(lambda: link.stats.peer == f"127.0.0.1:{flooder.addr[1]}", 2.0, "re-pinned at the new address")
    finally:
        link.close()
        for s in (autopilot, flooder, gcs):
            s.close()
