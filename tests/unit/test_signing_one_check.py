"""The daemon's link and sim-bridge's codec apply one MAVLink 2 signing check, mission.signing's: the same rules
frame by frame from one table, the same code object, and no second implementation in supervisor.link."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mission.signing
import supervisor.link
from mission.signing import MAX_SIGNING_STREAMS, NEW_STREAM_MAX_LAG, SigningStreams, install_signing, timestamp_now
from sim_bridge.endpoint.codec import Channel
from sim_bridge.endpoint.transport import Peer
from supervisor.link import MavLink

KEY = bytes(range(3, 35))
FAR_FUTURE = (1 << 48) - 16
HOUR = 3600 * 100_000


def frame(timestamp: int, key: bytes = KEY, link_id: int = 7, sysid: int = 1, compid: int = 1) -> bytes:
    """One HEARTBEAT signed with ``key`` at ``timestamp`` (``key`` None: unsigned)."""
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = link_id, timestamp
    return bytes(mavlink.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3).pack(enc))


class _Sink(Peer):
    def __init__(self) -> None:
        super().__init__("test")
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(bytes(data))


class DaemonSide:
    """supervisor.link.MavLink's parser and main encoder."""

    def __init__(self) -> None:
        self.link = MavLink("udpout:127.0.0.1:9", signing_key=KEY)
        self.sent: list[bytes] = []
        self.link.mav.file = type("File", (), {"write": lambda _self, b: self.sent.append(bytes(b))})()

    def feed(self, data: bytes) -> tuple[bool, str]:
        msgs = self.link.receiver.parser.parse_buffer(data) or []
        return any(m.get_type() == "HEARTBEAT" for m in msgs), self.link.receiver.parser.signing.last_refusal

    def send_timestamp(self) -> int:
        self.link.mav.heartbeat_send(18, 8, 0, 0, 4, 3)
        return int.from_bytes(self.sent[-1][-12:-6], "little")

    def reconnect(self) -> None:
        self.link.receiver.fresh_parser()

    def check(self) -> Any:
        return self.link.receiver.parser.check_signature


class SimSide:
    """sim-bridge's Channel (one per peer), its links sharing one stream table."""

    def __init__(self) -> None:
        self.streams = SigningStreams()
        self.peer = _Sink()
        self.channel = self._channel()

    def _channel(self) -> Channel:
        channel = Channel(self.peer, system_id=1)
        channel.enable_signing(KEY, link_id=0, streams=self.streams)
        return channel

    def feed(self, data: bytes) -> tuple[bool, str]:
        msgs = self.channel.decode(data)
        return any(m.get_type() == "HEARTBEAT" for m in msgs), self.channel.mav.signing.last_refusal

    def send_timestamp(self) -> int:
        self.channel.send(mavlink.MAVLink_heartbeat_message(2, 3, 0x51, 4, 4, 3))
        return int.from_bytes(self.peer.sent[-1][-12:-6], "little")

    def reconnect(self) -> None:
        self.channel = self._channel()  # a new client: a new channel on the same stream table

    def check(self) -> Any:
        return self.channel.mav.check_signature


Step = Callable[[Any, int], None]


def _feed(data: Callable[[int], bytes], accepted: bool, why: str = "") -> Step:
    def step(side: Any, t: int) -> None:
        ok, refusal = side.feed(data(t))
        assert ok == accepted, f"accepted={ok}, refusal {refusal!r}"
        if not accepted:
            assert why in refusal

    return step


def _reconnect(side: Any, _t: int) -> None:
    side.reconnect()


def _signs_at_least(offset: int) -> Step:
    def step(side: Any, t: int) -> None:
        first, second = side.send_timestamp(), side.send_timestamp()
        assert t + offset <= first < second

    return step


TABLE: dict[str, list[Step]] = {
    "genuine frames of a stream, rising": [_feed(lambda t: frame(t), True), _feed(lambda t: frame(t + 1), True)],
    "a forged far-future frame changes nothing": [
        _feed(lambda t: frame(t), True),
        _feed(lambda t: frame(FAR_FUTURE, key=bytes(32)), False, "bad signature"),
        _feed(lambda t: frame(t + 1), True),
        _signs_at_least(0),
    ],
    "a replay names its stream": [
        _feed(lambda t: frame(t), True),
        _feed(lambda t: frame(t), False, "replayed or old timestamp on stream (7, 1, 1)"),
        _feed(lambda t: frame(t - 1), False, "old timestamp"),
    ],
    "a new stream at most a minute behind": [
        _feed(lambda t: frame(t - NEW_STREAM_MAX_LAG - 200_000, link_id=1), False,
              "new stream (1, 1, 1) more than 60 s behind"),
        _feed(lambda t: frame(t - NEW_STREAM_MAX_LAG + 200_000, link_id=2), True),
    ],
    "unsigned is refused": [_feed(lambda t: frame(t, key=None), False, "unsigned")],
    "at most 16 streams": [
        *(_feed(lambda t, i=i: frame(t, sysid=10 + i), True) for i in range(MAX_SIGNING_STREAMS)),
        _feed(lambda t: frame(t, sysid=99), False, "too many signing streams"),
    ],
    "verified streams survive a reconnect": [
        _feed(lambda t: frame(t), True),
        _reconnect,
        _feed(lambda t: frame(t), False, "replayed or old timestamp"),
        _feed(lambda t: frame(t + 1), True),
    ],
    "a peer ahead of us moves our clock, on every link": [  # ArduPilot has one signing timestamp for all
        _feed(lambda t: frame(t + HOUR), True),
        _signs_at_least(HOUR),
        _feed(lambda t: frame(t, link_id=3), False, "more than 60 s behind"),  # behind our clock now
        _reconnect,
        _signs_at_least(HOUR),
    ],
}


@pytest.mark.parametrize("side", [DaemonSide, SimSide], ids=["daemon", "sim-bridge"])
@pytest.mark.parametrize("case", list(TABLE))
def test_both_sides_follow_one_table(side: type, case: str) -> None:
    s = side()
    t = timestamp_now()
    for step in TABLE[case]:
        step(s, t)


def test_one_check_function_one_key_reader() -> None:
    checks = {side().check().__code__ for side in (DaemonSide, SimSide)}
    probe = mavlink.MAVLink(None)
    install_signing(probe, KEY, link_id=0)
    assert checks == {probe.check_signature.__code__}
    assert mission.signing.__file__ == probe.check_signature.__code__.co_filename
    for path in sorted(Path(supervisor.link.__file__).parent.glob("*.py")):
        source = path.read_text(encoding="utf-8")
        for own in ("def check_signature", "hashlib", "hmac", "read_bytes", "stream_timestamps"):
            assert own not in source, f"supervisor/link/{path.name} has its own signing code ({own})"


def test_the_clock_is_the_wall_clock_until_a_verified_frame_is_ahead() -> None:
    streams = SigningStreams()
    assert abs(streams.now() - timestamp_now(time.time())) < 100_000
    ahead = timestamp_now() + HOUR
    streams.accept((7, 1, 1), ahead)
    assert streams.now() == ahead + 1 and streams.last == {(7, 1, 1): ahead}
