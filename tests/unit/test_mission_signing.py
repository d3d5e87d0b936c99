"""mission.signing: the key file rules and a signature check that verifies before it stores a timestamp."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.signing import (
    NEW_STREAM_MAX_LAG,
    SigningKeyError,
    SigningStreams,
    install_signing,
    read_signing_key,
    timestamp_now,
)

KEY = bytes(range(32))
REPO = Path(__file__).resolve().parents[2]


def _frame(key: bytes, timestamp: int, link_id: int = 0, sysid: int = 1, compid: int = 191) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.signing.secret_key, enc.signing.sign_outgoing = key, True
    enc.signing.link_id, enc.signing.timestamp = link_id, timestamp
    return bytes(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(enc))


def _receiver(streams: SigningStreams | None = None) -> mavlink.MAVLink:
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    install_signing(rx, KEY, link_id=0, streams=streams, accept_unsigned={mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
    return rx


def _accepted(rx: mavlink.MAVLink, data: bytes) -> list[str]:
    return [m.get_type() for m in rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def test_a_forged_far_future_frame_does_not_blind_the_stream():
    """pymavlink's own check stores the timestamp first: after this forgery every genuine frame was a replay."""
    rx = _receiver()
    now = timestamp_now()
    assert _accepted(rx, _frame(bytes(32), now + 10**12)) == []  # wrong key, far future
    why = rx.signing.last_refusal
    assert _accepted(rx, _frame(KEY, now + 1)) == ["HEARTBEAT"]
    assert why == "bad signature"
    assert rx.signing.timestamp >= now + 1  # a verified timestamp raises ours


def test_replays_old_new_streams_and_unsigned_messages_are_refused():
    streams = SigningStreams()
    rx, other_link = _receiver(streams), _receiver(streams)
    now = timestamp_now()
    genuine = _frame(KEY, now)
    assert _accepted(rx, genuine) == ["HEARTBEAT"]
    assert _accepted(rx, genuine) == [] and rx.signing.last_refusal == "replayed or old timestamp on stream (0, 1, 191)"
    assert _accepted(other_link, genuine) == []  # replayed onto another link: the streams are shared
    assert _accepted(rx, _frame(KEY, now - NEW_STREAM_MAX_LAG - 100_000, sysid=9)) == []
    assert rx.signing.last_refusal == "new stream (0, 9, 191) more than 60 s behind our timestamp"
    unsigned = mavlink.MAVLink(None, srcSystem=5)
    assert _accepted(rx, bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(unsigned))) == []
    assert rx.signing.last_refusal == "unsigned"
    radio = mavlink.MAVLink_radio_status_message(200, 190, 100, 0, 0, 0, 0)
    assert _accepted(rx, bytes(radio.pack(unsigned))) == ["RADIO_STATUS"]  # the whitelist


def test_key_file_rules(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    raw.chmod(0o600)
    assert read_signing_key(raw) == KEY
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    hexed.chmod(0o400)
    assert read_signing_key(hexed) == KEY
    hexed.chmod(0o644)
    with pytest.raises(SigningKeyError, match="mode 0644; expected 0600"):
        read_signing_key(hexed)
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 31)
    short.chmod(0o600)
    with pytest.raises(SigningKeyError, match="32 raw bytes or 64 hex digits, got 31 bytes"):
        read_signing_key(short)
    with pytest.raises(SigningKeyError, match="does not exist"):
        read_signing_key(tmp_path / "missing.key")


def test_sim_bridge_refuses_a_loose_signing_key_file_in_one_line(tmp_path):
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o644)
    res = subprocess.run([sys.executable, "-m", "sim_bridge.cli", "--signing-key", str(key)], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [f"sim-bridge: --signing-key: {key}: signing key file has mode 0644; "
                                               "expected 0600 (readable by its owner only)"]
