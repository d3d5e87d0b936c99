"""MAVLink routing between sim-bridge's clients, as ArduPilot 4.6 routes between its links
(libraries/GCS_MAVLink/MAVLink_routing.cpp, ``MAVLink_routing::check_and_forward`` / ``learn_route`` /
``handle_heartbeat``).

A ground station beside a companion computer sees the companion's HEARTBEAT and STATUSTEXT through the
autopilot; a message for a system or component goes only to the link where it was heard; a message for all
systems goes to every other link; nothing goes back to the link it came from; only valid frames are copied,
byte for byte (the sender's ids and sequence numbers kept); a client that does not read has the copies
dropped and counted like any other output.

Real sim-bridge processes (lock-step, so nothing but the forwarded traffic and the answers flows) and
pymavlink clients over loopback TCP and UDP.
"""

from __future__ import annotations

import random
import re
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.simproc import SimBridge, wait_for

pytestmark = pytest.mark.timeout(180)

COMPANION = (1, 191)  # MAV_COMP_ID_ONBOARD_COMPUTER of the vehicle's own system, as the daemon sends
GCS = (255, 190)
OTHER_GCS = (250, 190)
PING = 31999  # an unknown command: the vehicle answers UNSUPPORTED (whether it acted on a message)
SYNC = 31998  # another one, for the sync points
MAV_RESULT_UNSUPPORTED = 3


class Inbox:
    """Everything a pymavlink connection received, kept (BAD_DATA included: nothing malformed may arrive)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.msgs: list[Any] = []

    def pump(self) -> None:
        while (msg := self.conn.recv_msg()) is not None:
            self.msgs.append(msg)

    def wait(self, condition: Callable[[Any], bool], what: str, timeout_s: float = 10.0, since: int = 0) -> Any:
        def found() -> Any:
            self.pump()
            return next((m for m in self.msgs[since:] if condition(m)), None)
        return wait_for(found, timeout_s, what)

    def sync(self) -> None:
        """Ask the vehicle something over this link and wait for the answer: whatever sim-bridge forwarded to
        this link before handling the question has arrived by then (one link, one ordered queue)."""
        mark = len(self.msgs)
        self.conn.mav.command_long_send(1, 1, SYNC, 0, 0, 0, 0, 0, 0, 0, 0)
        self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == SYNC, "the sync COMMAND_ACK",
                  since=mark)

    def from_(self, src: tuple[int, int], kind: str | None = None) -> list[Any]:
        return [m for m in self.msgs if (m.get_srcSystem(), m.get_srcComponent()) == src
                and (kind is None or m.get_type() == kind)]

    def clear(self) -> None:
        self.pump()
        self.msgs.clear()


def companion(sim: SimBridge, endpoint: int) -> Any:
    return sim.connect(endpoint, source_system=COMPANION[0], source_component=COMPANION[1], mav_type=18)


def test_gcs_sees_the_companions_heartbeat_and_statustext_unchanged():
    """The GCS (TCP) hears the companion (UDP) through the vehicle: its HEARTBEAT and the STATUSTEXT the
    daemon sends when it gives up, with the companion's ids and sequence numbers; the companion hears the
    GCS's HEARTBEAT; neither gets its own messages back."""
    with SimBridge(listen=["tcp", "udpin"], lockstep=True, seed=41) as sim:
        gcs = Inbox(sim.connect(0, *GCS))
        comp = Inbox(companion(sim, 1))
        gcs.clear()
        comp.clear()
        comp.conn.mav.heartbeat_send(18, 8, 0, 0, 4)
        hb_seq = (comp.conn.mav.seq - 1) % 256
        text = b"RL supervisor off (policy failed): GUIDED holds"
        comp.conn.mav.statustext_send(4, text)
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == COMPANION,
                      "the companion's HEARTBEAT at the GCS")
        st = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and m.get_srcComponent() == COMPANION[1],
                      "the companion's STATUSTEXT at the GCS")
        assert (hb.type, hb.autopilot, hb.system_status) == (18, 8, 4)
        assert st.text == text.decode() and st.severity == 4
        assert (hb.get_seq(), st.get_seq()) == (hb_seq, (hb_seq + 1) % 256), "forwarded frames were re-sequenced"
        gcs.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        comp.wait(lambda m: m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == GCS,
                  "the GCS's HEARTBEAT at the companion")
        comp.sync()
        gcs.sync()
        assert not comp.from_(COMPANION), f"the companion got its own messages back: {comp.from_(COMPANION)}"
        assert not gcs.from_(GCS), f"the GCS got its own messages back: {gcs.from_(GCS)}"
        assert not [m for m in gcs.msgs + comp.msgs if m.get_type() == "BAD_DATA"]
        # the vehicle's own decision is unchanged: the companion's HEARTBEAT is not the GCS failsafe's
        assert sim.alive()


def test_targeted_messages_go_only_where_their_target_was_heard():
    """Two GCSs (255 and 250, TCP) and the companion (1/191, UDP). A message for a system goes to the link(s)
    that system was heard on (any component of another system), for a component of ours only to that
    component's link; for all systems to every other link; for the autopilot (1/1) nowhere. The vehicle acts
    on it when for all systems, for itself or every component of its system, or for a component of its
    system it never heard (ArduPilot 4.6: ``(!forwarded && match_system) || broadcast_system``)."""
    with SimBridge(listen=["tcp", "udpin"], lockstep=True, seed=42) as sim:
        a = Inbox(sim.connect(0, *GCS))
        c = Inbox(sim.connect(0, *OTHER_GCS))
        b = Inbox(companion(sim, 1))
        for box in (a, b, c):  # every client has spoken since the others connected: all routes are known
            box.conn.mav.heartbeat_send(6 if box is not b else 18, 8, 0, 0, 0)
        for box in (a, b, c):
            box.sync()
            box.clear()

        def commands(box: Inbox, param1: float) -> list[Any]:
            return [m for m in box.msgs if m.get_type() == "COMMAND_LONG" and m.param1 == param1]

        def acks(box: Inbox) -> list[Any]:
            return [m for m in box.msgs if m.get_type() == "COMMAND_ACK" and m.command == PING]

        def send(box: Inbox, target: tuple[int, int], param1: float, acted_on: bool) -> None:
            """Send, let every link settle, and check whether the vehicle answered it (besides the syncs)."""
            before = len(acks(box))
            box.conn.mav.command_long_send(*target, PING, 0, param1, 0, 0, 0, 0, 0, 0)
            box.sync()  # the message has been handled once the sender's own sync is answered ...
            for each in (a, b, c):
                if each is not box:
                    each.sync()  # ... and whatever it sent elsewhere arrives before these answers
            answered = len(acks(box)) - before
            assert answered == int(acted_on), (
                f"a command for {target} was {'not ' if acted_on else ''}acted on by the vehicle")

        # the companion addresses the GCS 255: only GCS 255 gets it, and the vehicle does not act on it
        send(b, (255, 190), 1.0, acted_on=False)
        assert [m.get_srcComponent() for m in commands(a, 1.0)] == [191]
        assert not commands(c, 1.0), "a message for sysid 255 reached sysid 250"
        # ... or every system: both GCSs get it, not the companion, and the vehicle answers it too
        send(b, (0, 0), 2.0, acted_on=True)
        assert len(commands(a, 2.0)) == 1 and len(commands(c, 2.0)) == 1 and not commands(b, 2.0)
        # a GCS addresses the companion: only the companion gets it; the vehicle leaves it alone
        send(a, COMPANION, 3.0, acted_on=False)
        assert len(commands(b, 3.0)) == 1 and not commands(c, 3.0)
        # another system, whatever the component: every route of sysid 250 matches
        send(a, (250, 7), 4.0, acted_on=False)
        assert len(commands(c, 4.0)) == 1 and not commands(b, 4.0)
        # the vehicle's own system, every component: the companion gets it and the vehicle acts on it
        send(a, (1, 0), 5.0, acted_on=True)
        assert len(commands(b, 5.0)) == 1 and not commands(c, 5.0)
        # a component of the vehicle's system never heard: nowhere to forward, so the autopilot's own (4.6)
        send(a, (1, 77), 6.0, acted_on=True)
        assert not commands(b, 6.0) and not commands(c, 6.0)
        # the autopilot itself: nobody else sees it
        send(a, (1, 1), 7.0, acted_on=True)
        assert not commands(b, 7.0) and not commands(c, 7.0)
        # no link ever got its own messages back, and the vehicle's ACKs went to the asker only
        for box, me in ((a, GCS), (b, COMPANION), (c, OTHER_GCS)):
            assert not box.from_(me)
            assert all((m.target_system, m.target_component) == me for m in acks(box))


def test_a_message_for_a_component_heard_on_the_same_link_is_acted_on_not_echoed():
    """ArduPilot forwards only to other links: a companion reached over the GCS's own link (both behind one
    router) is not sent the GCS's message again, and with no other link to take it the vehicle handles it."""
    with SimBridge(listen=["tcp"], lockstep=True, seed=43) as sim:
        a = Inbox(sim.connect(0, *GCS))
        a.conn.mav.srcComponent = COMPANION[1]
        a.conn.mav.srcSystem = COMPANION[0]
        a.conn.mav.heartbeat_send(18, 8, 0, 0, 0)  # the companion is heard on the GCS's link
        a.conn.mav.srcSystem, a.conn.mav.srcComponent = GCS
        a.sync()
        a.clear()
        a.conn.mav.command_long_send(*COMPANION, PING, 0, 9.0, 0, 0, 0, 0, 0, 0)
        a.sync()
        assert not [m for m in a.msgs if m.get_type() == "COMMAND_LONG"], "echoed back on the link it came in on"
        assert len([m for m in a.msgs if m.get_type() == "COMMAND_ACK" and m.command == PING]) == 1, (
            "the vehicle did not act on a message for a component of its system heard nowhere else")


def test_only_valid_frames_are_forwarded():
    """Garbage, a frame with a bad CRC, a truncated frame and an unknown message id from the companion reach
    nobody; the valid STATUSTEXT after them does, exactly once."""
    rng = random.Random(44)
    with SimBridge(listen=["tcp", "udpin"], lockstep=True, seed=44) as sim:
        gcs = Inbox(sim.connect(0, *GCS))
        comp = Inbox(companion(sim, 1))
        gcs.sync()
        gcs.clear()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            host, port = sim.endpoints[1].split(":")[1:]
            addr = (host, int(port))
            packer = mavlink2.MAVLink(None, srcSystem=COMPANION[0], srcComponent=COMPANION[1])
            good = mavlink2.MAVLink_statustext_message(6, b"corrupted", 0, 0).pack(packer)
            bad_crc = bytearray(good)
            bad_crc[12] ^= 0x20
            unknown = bytearray(mavlink2.MAVLink_statustext_message(6, b"unknown id", 0, 0).pack(packer))
            unknown[7:10] = (42000).to_bytes(3, "little")  # a message id the dialect does not have
            for datagram in (bytes(rng.randrange(256) for _ in range(600)), bytes(bad_crc), good[:-5],
                             bytes(unknown), b"\xfd" * 40):
                sock.sendto(datagram, addr)
            comp.conn.mav.statustext_send(6, b"after the garbage")
            gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "after the garbage",
                     "the valid STATUSTEXT sent after the garbage")
            gcs.sync()
        finally:
            sock.close()
        from_comp = [m for m in gcs.from_(COMPANION) if m.get_type() != "HEARTBEAT"]
        assert [m.text for m in from_comp] == ["after the garbage"], from_comp
        assert not [m for m in gcs.msgs if m.get_type().startswith(("BAD_DATA", "UNKNOWN"))], "garbage was forwarded"
        assert "malformed MAVLink data" in sim.log_text()


def test_a_client_that_does_not_read_has_forwarded_messages_dropped_and_counted():
    """The companion floods 40,000 ENCAPSULATED_DATA (no target: to every other link) while a GCS never reads
    (a tiny receive buffer): its backlog stays bounded, the drops are logged with a count, and sim-bridge keeps
    answering the companion at once."""
    with SimBridge(listen=["tcp"], lockstep=True, seed=45) as sim:
        host, port = sim.endpoints[0].split(":")[1:]
        mute = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        flooder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            mute.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            mute.connect((host, int(port)))
            gcs_packer = mavlink2.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
            mute.sendall(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs_packer))  # heard, then silent
            flooder.settimeout(60.0)
            flooder.connect((host, int(port)))
            packer = mavlink2.MAVLink(None, srcSystem=COMPANION[0], srcComponent=COMPANION[1])
            flooder.sendall(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(packer))
            wait_for(lambda: sim.log_text().count("client connected") >= 2, 10.0, "both clients connected")
            blob = b"".join(mavlink2.MAVLink_encapsulated_data_message(i % 65536, [i % 256] * 253).pack(packer)
                            for i in range(40_000))
            t0 = time.monotonic()
            flooder.sendall(blob)  # about 10.7 MB; sim-bridge must read it all whatever the mute client does
            flooder.sendall(mavlink2.MAVLink_command_long_message(1, 1, PING, 0, 0, 0, 0, 0, 0, 0, 0).pack(packer))
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True

            def acked() -> bool:
                try:
                    data = flooder.recv(65536)
                except TimeoutError:
                    return False
                return any(m.get_type() == "COMMAND_ACK" and m.command == PING
                           for m in parser.parse_buffer(data) or [])
            flooder.settimeout(0.2)
            wait_for(acked, 90.0, "the COMMAND_ACK after the flood")
            flood_s = time.monotonic() - t0
            wait_for(lambda: re.search(r"dropping outgoing messages \(client not reading", sim.log_text()),
                     10.0, "the log line about messages dropped for the client that does not read")
        finally:
            mute.close()
            flooder.close()
        sim.stop()  # the endpoint reports every peer's final drop count as it closes
        counts = [int(n) for n in re.findall(r"client#1 [^:]*:\d+: (\d+) outgoing messages dropped so far",
                                             sim.log_text())]
        dropped = max(counts, default=0)
        assert 1000 < dropped < 40_000, f"{dropped} of 40,000 forwarded messages dropped (flood took {flood_s:.1f} s)"
