"""MAVLink 2 signing rules of the daemon's link (supervisor/link/, on mission.signing), frame by frame, and
over a real loopback socket across a reconnect.

The spec (mavlink.io/en/guide/message_signing.html): a frame's timestamp is checked and stored per
(link id, sysid, compid) only once its signature verified; it must be newer than the stream's last; a new
stream may be at most a minute behind the local timestamp, which follows verified frames only.
"""

from __future__ import annotations

import socket
import time

from mission.signing import EPOCH_2015_S, NEW_STREAM_MAX_LAG
from supervisor.link import MavLink, mavlink2

KEY = bytes(range(7, 39))
FAR_FUTURE = (1 << 48) - 16


def now_ts() -> int:
    return int((time.time() - EPOCH_2015_S) * 100_000)


def frame(timestamp: int, key: bytes = KEY, link_id: int = 7, sysid: int = 1, compid: int = 1,
          custom_mode: int = 4) -> bytes:
    """One signed HEARTBEAT (a quadrotor in GUIDED) signed with ``key`` at ``timestamp``."""
    enc = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.signing.secret_key = key
    enc.signing.link_id = link_id
    enc.signing.sign_outgoing = True
    enc.signing.timestamp = timestamp
    return mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, custom_mode, 4, 3).pack(enc)


def accepted(link: MavLink, data: bytes) -> bool:
    msgs = link.receiver.parser.parse_buffer(data) or []
    return any(m.get_type() == "HEARTBEAT" for m in msgs)


def signed_timestamp(data: bytes) -> int:
    return int.from_bytes(data[-12:-6], "little")


def test_a_forged_frame_with_a_far_future_timestamp_changes_nothing():
    """The defect: pymavlink stored the forged frame's timestamp before checking its signature, so every
    genuine frame of that stream after it was 'old' and refused, through reconnects."""
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    t = now_ts()
    assert accepted(link, frame(t))
    assert not accepted(link, frame(FAR_FUTURE, key=bytes(32)))  # wrong key, the genuine stream's ids
    assert not accepted(link, frame(FAR_FUTURE, key=bytes(32), link_id=9))  # and a new stream
    assert accepted(link, frame(t + 1)), "a genuine frame after the forged one was refused"
    assert accepted(link, frame(t + 2, link_id=9)), "a genuine new stream after the forged one was refused"
    # nor did the forged timestamp move the link's own clock: our next signed frame is near the wall clock
    sent: list[bytes] = []
    link.mav.file = type("Sink", (), {"write": lambda _self, b: sent.append(bytes(b))})()
    link.mav.heartbeat_send(18, 8, 0, 0, 4, 3)
    assert signed_timestamp(sent[0]) < now_ts() + 100_000


def test_a_replayed_or_older_timestamp_is_refused():
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    t = now_ts()
    first = frame(t)
    assert accepted(link, first)
    assert not accepted(link, first), "the same frame again (a replay) was accepted"
    assert not accepted(link, frame(t - 1))
    assert accepted(link, frame(t + 5))
    assert not accepted(link, frame(t + 3))
    assert "old timestamp" in link.receiver.parser.signing.last_refusal


def test_a_new_stream_may_be_at_most_a_minute_behind_the_links_clock():
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    t = now_ts()
    assert not accepted(link, frame(t - NEW_STREAM_MAX_LAG - 200_000, link_id=1))
    assert "60 s behind" in link.receiver.parser.signing.last_refusal
    assert accepted(link, frame(t - NEW_STREAM_MAX_LAG + 200_000, link_id=2))


def test_a_verified_frame_advances_its_stream_and_the_links_clock():
    """An autopilot whose clock is ahead of ours (GPS time against a companion without RTC): once one of its
    frames verified, we sign at least that far ahead, so it takes our frames as a new stream too."""
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    ahead = now_ts() + 3600 * 100_000  # an hour ahead
    assert accepted(link, frame(ahead))
    assert link.receiver.parser.signing.stream_timestamps[(7, 1, 1)] == ahead
    assert not accepted(link, frame(ahead))  # the stream moved: the same timestamp is now old
    sent: list[bytes] = []
    sink = type("Sink", (), {"write": lambda _self, b: sent.append(bytes(b))})()
    # the main encoder, made before that frame, and a thread's (mission download) follow the same clock
    for enc in (link.mav, link.make_encoder()):
        enc.file = sink
        enc.heartbeat_send(18, 8, 0, 0, 4, 3)
        enc.heartbeat_send(18, 8, 0, 0, 4, 3)
    assert ahead <= signed_timestamp(sent[0]) < signed_timestamp(sent[1])
    assert ahead <= signed_timestamp(sent[2]) < signed_timestamp(sent[3])
    # a stream first seen now, at our wall clock, is more than a minute behind the link's clock: refused
    assert not accepted(link, frame(now_ts(), link_id=3))


def test_a_reconnect_keeps_verified_streams_but_not_the_parsers_state():
    """Across a reopen the streams' verified timestamps stay (a replay of recorded frames stays refused)
    while nothing else of the old parser does."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        peer.settimeout(2.0)
        link = MavLink(f"udpout:127.0.0.1:{peer.getsockname()[1]}", signing_key=KEY, reconnect_after_s=0.3)
        got: list = []
        link.start(lambda msgs, _t: got.extend(msgs))
        try:
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            _, daemon_addr = peer.recvfrom(65535)
            t = now_ts()
            recorded = frame(t)
            peer.sendto(recorded, daemon_addr)
            deadline = time.monotonic() + 2.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
            assert got, "a genuine frame was not delivered"
            peer.sendto(frame(FAR_FUTURE, key=bytes(32)), daemon_addr)  # forged
            deadline = time.monotonic() + 3.0
            while link.stats.connects < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert link.stats.connects >= 2, "no reopen after silence"
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            _, daemon_addr = peer.recvfrom(65535)  # the reopened socket has a new port
            n = len(got)
            peer.sendto(recorded, daemon_addr)  # a replay after the reconnect
            peer.sendto(frame(t + 1), daemon_addr)  # and the genuine autopilot's next frame
            deadline = time.monotonic() + 2.0
            while len(got) == n and time.monotonic() < deadline:
                time.sleep(0.01)
            # the replay was read before the genuine frame (one socket, in order), so its fate is known now
            assert len(got) == n + 1, "replayed frame accepted after the reconnect, or the genuine one refused"
            assert link.stats.rx_rejected_unsigned == 2  # the forged frame and the replay
        finally:
            link.close()


def test_an_autopilot_rebooted_with_an_older_timestamp_is_taken_again_once_it_took_our_frame():
    """Keeping verified stream timestamps across reconnects refuses an autopilot that restarts from an older
    stored timestamp, but only until it takes one of our frames: pymavlink, like the C library ArduPilot uses,
    moves its timestamp up to an accepted frame's, and we sign no lower than its last verified one."""
    link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
    before = now_ts() + 500_000  # its own sends had moved it a little ahead of the wall clock
    assert accepted(link, frame(before))
    rebooted = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rebooted.robust_parsing = True
    rebooted.signing.secret_key = KEY
    rebooted.signing.link_id = 7
    rebooted.signing.sign_outgoing = True
    rebooted.signing.timestamp = before - 30 * 100_000  # stored 30 s before it rebooted
    rebooted.signing.allow_unsigned_callback = lambda _m, _i: False
    hb = mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3)
    assert not accepted(link, hb.pack(rebooted))
    sent: list[bytes] = []
    link.mav.file = type("Sink", (), {"write": lambda _self, b: sent.append(bytes(b))})()
    link.mav.heartbeat_send(18, 8, 0, 0, 4, 3)
    assert [m.get_type() for m in rebooted.parse_buffer(sent[0])] == ["HEARTBEAT"]  # it takes ours
    hb = mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3)
    assert accepted(link, hb.pack(rebooted))
