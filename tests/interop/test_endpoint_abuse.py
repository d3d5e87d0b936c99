"""sim-bridge under abuse: MAVLink 1 frames, oversized datagrams, wrong targets, floods, and what it logs.

A real ArduPilot parses MAVLink 1 and 2 on every link and answers in MAVLink 2; acts only on messages for its
system (or for all systems) and not on those it forwarded to another component of its system; restarts its
parameter-list queue on a repeated PARAM_REQUEST_LIST and sends the list paced by the link's bandwidth
(GCS_MAVLINK::handle_param_request_list / queued_param_send), with the version banner on the requesting link
only (GCS_MAVLINK::send_text sends to ``1 << chan``). sim-bridge must do the same, stay up, keep serving
every other client and keep its log readable: repeated lines are summarised with a count instead of repeated.

One sim-bridge (a TCP client as the well-behaved GCS, a udpin endpoint for the abuser) at --speedup 5.
"""

from __future__ import annotations

import re
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.simproc import SimBridge, command_long, recv_match_deadline

SPEEDUP = 5.0
ABUSER_SYSID = 250
pytestmark = pytest.mark.timeout(120)


def frame(msg: Any, version: int = 2, sysid: int = ABUSER_SYSID, compid: int = 190) -> bytes:
    dialect = mavlink2 if version == 2 else mavlink1
    return msg.pack(dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid))


class Abuser:
    """A raw UDP socket talking to sim-bridge's udpin endpoint, with a MAVLink 2 parser for the replies."""

    def __init__(self, sim: SimBridge) -> None:
        host, port = sim.endpoints[1].split(":")[1:]
        self.addr = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)  # so replies are not lost here
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        # a MAVLink frame first: since issue 17 #3 only an address that sent MAVLink gets a peer slot, and the
        # abuse here is that of an established peer (junk from unknown ports: tests/faults/test_port_spray.py)
        self.send(frame(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        if not any(m.get_type() == "HEARTBEAT"
                   for m in self.replies(10.0, until=lambda m: m.get_type() == "HEARTBEAT")):
            raise AssertionError("the abuser's HEARTBEAT earned no peer slot (no vehicle HEARTBEAT back)")

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendto(data, self.addr)
            return True
        except BlockingIOError:
            return False

    def drain(self) -> list[Any]:
        out: list[Any] = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return out
            out += [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def replies(self, wall_s: float, until: Any = None) -> list[Any]:
        """Everything received within ``wall_s`` (or until ``until(msg)`` holds for one of them)."""
        got: list[Any] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            new = self.drain()
            got += new
            if until is not None and any(until(m) for m in new):
                return got
            time.sleep(0.01)
        return got

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def sim():
    with SimBridge(listen=["tcp", "udpin"], speedup=SPEEDUP, seed=31) as bridge:
        yield bridge


@pytest.fixture
def gcs(sim):
    conn = sim.connect(0)
    yield conn
    conn.close()


@pytest.fixture
def abuser(sim):
    a = Abuser(sim)
    yield a
    a.close()


def param_value_for(name: str):
    return lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name


def test_mavlink1_frames_are_understood_and_answered_in_mavlink2(abuser):
    abuser.send(frame(mavlink1.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1), version=1))
    got = abuser.replies(5.0, until=param_value_for("GUID_TIMEOUT"))
    reply = [m for m in got if param_value_for("GUID_TIMEOUT")(m)]
    assert reply, f"no PARAM_VALUE for a MAVLink 1 PARAM_REQUEST_READ; got {sorted({m.get_type() for m in got})}"
    assert reply[0].get_header().mlen == len(reply[0].get_msgbuf()) - 12, "answer not framed as MAVLink 2"
    abuser.send(frame(mavlink1.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0), version=1))
    got = abuser.replies(5.0, until=lambda m: m.get_type() == "AUTOPILOT_VERSION")
    acks = [m.result for m in got if m.get_type() == "COMMAND_ACK" and m.command == 512]
    assert acks == [0], f"MAVLink 1 REQUEST_MESSAGE acks: {acks}"


def test_messages_for_another_system_are_ignored(abuser):
    abuser.send(frame(mavlink2.MAVLink_command_long_message(2, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)))
    abuser.send(frame(mavlink2.MAVLink_param_request_read_message(2, 1, b"GUID_TIMEOUT", -1)))
    abuser.send(frame(mavlink2.MAVLink_command_long_message(0, 0, 512, 0, 148, 0, 0, 0, 0, 0, 0)))  # control
    got = abuser.replies(5.0, until=lambda m: m.get_type() == "AUTOPILOT_VERSION")
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].result == 0, f"acks {acks}: only the broadcast command is ours"
    assert not [m for m in got if param_value_for("GUID_TIMEOUT")(m)], "answered a PARAM_REQUEST_READ for sysid 2"


def test_messages_for_another_component_go_to_it_once_heard_whatever_their_kind(sim, abuser):
    """One routing decision for every message with a target (MAVLink_routing::check_and_forward, 4.6): for a
    component of the vehicle's system that was never heard the autopilot acts on it (nowhere to forward it:
    ``(!forwarded && match_system)``); once that component has been heard on another link, parameter,
    command and mission messages for it go there and the autopilot leaves them alone (they were answered,
    and a PARAM_SET acted on, while commands for it were ignored: 74ffc43)."""
    abuser.send(frame(mavlink2.MAVLink_command_long_message(1, 2, 512, 0, 148, 0, 0, 0, 0, 0, 0)))
    abuser.send(frame(mavlink2.MAVLink_param_request_read_message(1, 2, b"GUID_TIMEOUT", -1)))
    got = abuser.replies(5.0, until=param_value_for("GUID_TIMEOUT"))
    assert [m.result for m in got if m.get_type() == "COMMAND_ACK"] == [0], "a command for unheard compid 2"
    assert [m for m in got if param_value_for("GUID_TIMEOUT")(m)], "a PARAM_REQUEST_READ for unheard compid 2"
    component = Abuser(sim)  # (1, 2) on a link of its own
    try:
        component.send(frame(mavlink2.MAVLink_heartbeat_message(26, 8, 0, 0, 0, 3), sysid=1, compid=2))
        component.replies(5.0, until=lambda m: m.get_type() == "HEARTBEAT")  # heard by now
        sent = [mavlink2.MAVLink_param_request_read_message(1, 2, b"GUID_TIMEOUT", -1),
                mavlink2.MAVLink_param_set_message(1, 2, b"GUID_TIMEOUT", 7.0, 9),
                mavlink2.MAVLink_param_request_list_message(1, 2),
                mavlink2.MAVLink_command_long_message(1, 2, 512, 0, 148, 0, 0, 0, 0, 0, 0),
                mavlink2.MAVLink_mission_request_list_message(1, 2, 0)]
        for msg in sent:
            abuser.send(frame(msg))
        abuser.send(frame(mavlink2.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1)))  # control
        got = abuser.replies(5.0, until=param_value_for("GUID_TIMEOUT"))
        values = [m for m in got if m.get_type() == "PARAM_VALUE"]
        assert [(m.param_id, m.param_value) for m in values] == [("GUID_TIMEOUT", 3.0)], (
            f"answers to messages for compid 2 (or a changed value): {[(m.param_id, m.param_value) for m in values]}")
        assert not [m for m in got if m.get_type() in ("COMMAND_ACK", "MISSION_COUNT")], "acted on for compid 2"
        forwarded = component.replies(5.0, until=lambda m: m.get_type() == "MISSION_REQUEST_LIST")
        assert [m.get_type() for m in forwarded if m.get_srcSystem() == ABUSER_SYSID] == [
            m.get_type() for m in sent], "not every message for compid 2 was forwarded to it"
    finally:
        component.close()


def test_oversized_datagrams_are_survived_and_valid_ones_fully_served(sim, gcs, abuser):
    garbage = bytes((i * 37 + 11) % 256 for i in range(65507))  # the largest UDP datagram
    for _ in range(3):
        abuser.send(garbage)
    read = frame(mavlink2.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    batch = read * (65507 // len(read))
    abuser.send(batch)
    got = abuser.replies(10.0)
    answers = [m for m in got if param_value_for("GUID_TIMEOUT")(m)]
    assert len(answers) == 65507 // len(read), f"{len(answers)} answers to {65507 // len(read)} requests"
    gcs.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    recv_match_deadline(gcs, "PARAM_VALUE", 5.0)
    assert sim.alive()


def test_param_list_banner_goes_to_the_requesting_link_only(gcs, abuser):
    abuser.send(frame(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))  # be known as a link first
    abuser.replies(1.0, until=lambda m: m.get_type() == "HEARTBEAT")
    while gcs.recv_match(blocking=False) is not None:
        pass
    abuser.send(frame(mavlink2.MAVLink_param_request_list_message(1, 1)))
    got = abuser.replies(5.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == m.param_count - 1)
    assert any(m.get_type() == "STATUSTEXT" and "ArduCopter" in m.text for m in got), "requester got no banner"
    count = max(m.param_count for m in got if m.get_type() == "PARAM_VALUE")
    assert len({m.param_index for m in got if m.get_type() == "PARAM_VALUE"}) == count
    other: list[Any] = []  # what the other link received meanwhile, up to its second HEARTBEAT since

    def seen(m: Any) -> bool:
        other.append(m)
        return m.get_type() == "HEARTBEAT"

    for _ in range(2):
        recv_match_deadline(gcs, ["HEARTBEAT", "STATUSTEXT"], 5.0, condition=seen)
    texts = [m.text for m in other if m.get_type() == "STATUSTEXT"]
    assert not [t for t in texts if "ArduCopter" in t or "Frame:" in t], f"banner sent to the other link: {texts}"


def test_param_list_flood_is_paced_and_keeps_the_others_served(sim, gcs, abuser):
    """10,000 PARAM_REQUEST_LIST a second for 2 s: each restarts the queue, so the abuser gets the list at the
    link's pace (never 71 PARAM_VALUEs per request), the physics keeps time, the GCS's commands are acked."""
    assert command_long(gcs, 511, [30, 2e4]).result == 0  # ATTITUDE at 50 Hz simulated
    t0_boot = recv_match_deadline(gcs, "ATTITUDE", 5.0).time_boot_ms
    request = frame(mavlink2.MAVLink_param_request_list_message(1, 1))
    t0 = time.monotonic()
    sent = values = 0
    ack_waits: list[float] = []
    asked_at = None
    while time.monotonic() - t0 < 2.0:
        while sent < int((time.monotonic() - t0) * 10000) and abuser.send(request):
            sent += 1
        values += sum(1 for m in abuser.drain() if m.get_type() == "PARAM_VALUE")
        while (m := gcs.recv_match(blocking=False)) is not None:
            if m.get_type() == "COMMAND_ACK" and m.command == 520 and asked_at is not None:
                ack_waits.append(time.monotonic() - asked_at)
                asked_at = None
        if asked_at is None:
            gcs.mav.command_long_send(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0)  # AUTOPILOT_CAPABILITIES
            asked_at = time.monotonic()
        time.sleep(0.005)
    wall = time.monotonic() - t0
    att = recv_match_deadline(gcs, "ATTITUDE", 5.0)
    values += sum(1 for m in abuser.replies(0.3) if m.get_type() == "PARAM_VALUE")
    simulated = (att.time_boot_ms - t0_boot) / 1000
    assert sent > 10000
    # before sim-bridge paced the list it managed 5 % of real time here; a loaded 2-core machine gives ~50 %
    assert simulated > 0.3 * SPEEDUP * wall, (
        f"physics stalled by {sent} PARAM_REQUEST_LISTs: {simulated:.1f} simulated s in {wall:.1f} wall s at "
        f"--speedup {SPEEDUP:g}")
    assert values < 2200 * (wall + 0.5) + 200, f"{values} PARAM_VALUEs for {sent} requests: not paced"
    assert len(ack_waits) >= 10 and max(ack_waits) < 0.25, f"GCS command round trips under the flood: {ack_waits}"
    assert command_long(gcs, 511, [30, -1]).result == 0


def test_repeated_log_lines_are_summarised_and_drops_counted():
    """Malformed datagrams and thousands of unsupported commands, faster than sim-bridge reads them: a few
    log lines of each kind, then a summary with the count; the datagrams the kernel dropped because the
    socket buffer was full are counted too, so the log accounts for every datagram sent."""
    with SimBridge(listen=["tcp", "udpin"], speedup=SPEEDUP, seed=32) as bridge:
        gcs = bridge.connect(0)
        abuser = Abuser(bridge)
        try:
            garbage = bytes((i * 37 + 11) % 256 for i in range(65507))
            for _ in range(3):
                assert abuser.send(garbage)
            abuser.replies(1.0)
            unknown = frame(mavlink2.MAVLink_command_long_message(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
            sent = sum(abuser.send(unknown) for _ in range(20000))
            acks, quiet_since = 0, time.monotonic()
            while time.monotonic() - quiet_since < 1.0:
                new = sum(1 for m in abuser.replies(0.1) if m.get_type() == "COMMAND_ACK" and m.result == 3)
                if new:
                    acks, quiet_since = acks + new, time.monotonic()
            # a datagram queued after the last drop carries the kernel's final count of drops
            abuser.send(frame(mavlink2.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1)))
            assert any(param_value_for("GUID_TIMEOUT")(m)
                       for m in abuser.replies(5.0, until=param_value_for("GUID_TIMEOUT")))
            gcs.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
            recv_match_deadline(gcs, "PARAM_VALUE", 5.0)
        finally:
            abuser.close()
            gcs.close()
            bridge.stop()  # the summaries of what was left out are written on the way out
        lines = bridge.log_text().splitlines()
    malformed = [ln for ln in lines if "ignored malformed MAVLink data" in ln]
    unsupported = [ln for ln in lines if "command 31999 from sysid 250 not supported" in ln]
    kernel = [int(n) for n in re.findall(r"(\d+) datagrams dropped by the kernel so far", "\n".join(lines))]
    unsent = [int(n) for n in re.findall(r"peer 127.0.0.1:\d+: (\d+) outgoing messages dropped", "\n".join(lines))]
    assert len(malformed) <= 6, f"{len(malformed)} malformed-data lines:\n" + "\n".join(malformed[:12])
    assert [ln for ln in malformed if "more like this" in ln], "no summary of the malformed data left out"
    dropped = max(int(n) for n in re.findall(r"(\d+) so far", "\n".join(malformed)))
    assert dropped >= 3000, f"the log says {dropped} malformed packets were dropped (3 x 1025 sent)"
    assert len(unsupported) <= 6, f"{len(unsupported)} lines for the same unsupported command"
    assert [ln for ln in unsupported if re.search(r"\d+ more like this", ln)], "\n".join(unsupported)
    assert acks < sent, f"all {sent} datagrams were read: the test did not overflow the socket buffer"
    assert kernel and acks + max(kernel) + max(unsent, default=0) == sent, (
        f"{sent} sent, {acks} answered, the log reports {max(kernel, default=0)} dropped by the kernel and "
        f"{max(unsent, default=0)} answers not sent")
    assert len(lines) < 60, f"{len(lines)} log lines:\n" + "\n".join(lines[:80])
