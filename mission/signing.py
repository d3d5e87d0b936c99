"""MAVLink 2 message signing for every part that speaks MAVLink: the key file, the signing timestamp and a
signature check that verifies before it remembers.

It lives in ``mission`` because that is the one package the simulator, the daemon and the ``mission`` CLI
may all import (DESIGN.md section 1), and all three talk to a vehicle that may require signed packets.

pymavlink's ``MAVLink.check_signature`` stores a frame's timestamp as its stream's before it checks the
signature, so a single forged frame with a far-future timestamp makes every genuine frame of that stream a
"replay" afterwards: the link is blinded. The MAVLink C library that ArduPilot runs
(``mavlink_signature_check`` in mavlink_helpers.h) checks the signature first and only then the timestamp;
:func:`install_signing` puts that order into a pymavlink ``MAVLink`` object.

The rules, as the C library applies them: a signature is the first 6 bytes of SHA-256(key + the frame up to
and including link id and timestamp); a stream is (link id, sysid, compid); a stream's timestamps must
increase; a new stream is accepted when its timestamp is at most one minute behind ours; at most
``MAX_SIGNING_STREAMS`` streams; every accepted timestamp raises our own (we never sign behind a peer).

Our own timestamp is the clock of a :class:`SigningStreams` table: the wall clock, never behind the newest
verified timestamp + 1, and every frame we sign is stamped with it (:func:`stamp_outgoing`). So a peer whose
clock is ahead of ours (GPS time) takes our frames, and a peer that rebooted with an older stored timestamp,
refused while its stream's stored one is newer, is taken again once it took our next frame (the C library
moves its timestamp up to an accepted frame's). A table outlives a reconnect: a fresh parser given the same
table still refuses a replay of what the old one verified, and it holds nothing a forger wrote.
"""

from __future__ import annotations

import hashlib
import hmac
import stat
import struct
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

EPOCH_2015_S = 1420070400  # the signing timestamp counts 10 us units from 2015-01-01 00:00 UTC
TIMESTAMP_UNITS_PER_S = 100_000
NEW_STREAM_MAX_LAG = 6_000_000  # 60 s in 10 us units: how far behind ours a new stream may start
MAX_SIGNING_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS
SIGNATURE_BLOCK_LEN = 13  # link id (1) + timestamp (6) + signature (6)
KEY_LEN = 32


class SigningKeyError(ValueError):
    """A signing key file that cannot be used; the message names the file and what is wrong."""


class SigningKeyUnreadableError(SigningKeyError):
    """The key file exists with an owner-only mode but cannot be read (e.g. another user owns it)."""


def read_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key: 32 raw bytes, or 64 hex digits (surrounding whitespace ignored).

    :raises SigningKeyError: missing or unreadable file, readable by others than its owner, wrong length
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise SigningKeyError(f"{path}: signing key file does not exist") from None
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise SigningKeyError(f"{path}: signing key file has mode {stat.S_IMODE(st.st_mode):04o}; "
                              "expected 0600 (readable by its owner only)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SigningKeyUnreadableError(f"{path}: cannot read the signing key ({exc.strerror})") from None
    text = raw.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == KEY_LEN:
        return raw
    raise SigningKeyError(f"{path}: signing key must be {KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits, "
                          f"got {len(raw)} bytes")


def timestamp_now(wall_s: float | None = None) -> int:
    """The signing timestamp of a wall-clock time (default now): 10 us units since 2015-01-01."""
    t = time.time() if wall_s is None else wall_s
    return int(max(t - EPOCH_2015_S, 0.0) * TIMESTAMP_UNITS_PER_S)


def signature_of(key: bytes, frame: bytes | bytearray) -> bytes:
    """The 6 signature bytes of a signed frame (``frame`` whole, its own last 6 bytes are ignored)."""
    return hashlib.sha256(bytes(key) + bytes(frame[:-6])).digest()[:6]


def frame_stamp(frame: bytes | bytearray) -> tuple[int, int]:
    """(link id, timestamp) of a signed frame."""
    link_id = frame[-SIGNATURE_BLOCK_LEN]
    low, high = struct.unpack("<IH", bytes(frame[-12:-6]))
    return link_id, low + (high << 32)


class SigningStreams:
    """The last verified timestamp of every (link id, sysid, compid) heard, and the signing clock derived from
    them. One table per party, shared by all its links (as ArduPilot shares ``GCS_MAVLINK::signing_streams``),
    so a frame replayed onto another link is refused, and kept across reconnects."""

    def __init__(self, max_streams: int = MAX_SIGNING_STREAMS) -> None:
        self.max_streams = int(max_streams)
        self.last: dict[tuple[int, int, int], int] = {}
        self.verified = 0  # the newest timestamp of any verified frame

    def now(self) -> int:
        """Our signing clock: the wall clock, but one past the newest verified timestamp if that is ahead (a
        peer that takes our frame moves its timestamp up to ours, so its next frame is newer than anything we
        verified of it, even after it rebooted with an older stored timestamp)."""
        return max(timestamp_now(), self.verified + 1)

    def refusal(self, key: tuple[int, int, int], timestamp: int, own_timestamp: int) -> str | None:
        """Why a correctly signed frame of stream ``key`` must still be refused, or None (nothing stored)."""
        last = self.last.get(key)
        if last is not None:
            return f"replayed or old timestamp on stream {key}" if timestamp <= last else None
        if len(self.last) >= self.max_streams:
            return f"too many signing streams ({len(self.last)}): new stream {key} refused"
        if timestamp + NEW_STREAM_MAX_LAG < own_timestamp:
            return f"new stream {key} more than 60 s behind our timestamp"
        return None

    def accept(self, key: tuple[int, int, int], timestamp: int) -> None:
        """Remember a verified frame's timestamp (call only once its signature and timestamp passed)."""
        self.last[key] = timestamp
        self.verified = max(self.verified, timestamp)


def install_signing(mav: Any, key: bytes, *, link_id: int, streams: SigningStreams | None = None,
                    accept_unsigned: Iterable[int] = (), sign_outgoing: bool = True,
                    initial_timestamp: int | None = None) -> SigningStreams:
    """Make pymavlink ``MAVLink`` object ``mav`` sign what it packs and accept only correctly signed frames
    (plus unsigned or badly signed ones whose message id is in ``accept_unsigned``).

    Refused frames come out of the parser as BAD_DATA whose reason contains "signature";
    ``mav.signing.last_refusal`` says why the last one was refused.

    Everything packed through ``mav.send`` (and so every ``*_send`` helper) is stamped with the streams'
    clock first; who packs frames otherwise calls :func:`stamp_outgoing` before each.

    :param link_id: our link id in outgoing signatures (0..255)
    :param streams: the stream table to share with other links and later parsers (a new one when None); returned
    :param initial_timestamp: our first signing timestamp (default: the streams' clock)
    """
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id must be 0..255, got {link_id!r}")
    streams = SigningStreams() if streams is None else streams
    allowed = frozenset(int(i) for i in accept_unsigned)
    signing = mav.signing
    signing.secret_key = bytes(key)
    signing.link_id = int(link_id)
    signing.sign_outgoing = sign_outgoing
    signing.timestamp = streams.now() if initial_timestamp is None else int(initial_timestamp)
    signing.stream_timestamps = streams.last  # pymavlink's own field, so its readers see the same table
    signing.streams = streams
    signing.last_refusal = ""
    why_not_signed = [""]  # set by check_signature for the callback that pymavlink calls right after it

    def allow_unsigned(_mav: Any, msg_id: int) -> bool:
        why, why_not_signed[0] = why_not_signed[0] or "unsigned", ""
        if msg_id in allowed:
            return True
        signing.last_refusal = why
        return False

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        if not hmac.compare_digest(signature_of(signing.secret_key, msgbuf), bytes(msgbuf[-6:])):
            why_not_signed[0] = "bad signature"
            return False
        link, timestamp = frame_stamp(msgbuf)
        stream = (link, src_system, src_component)
        why = streams.refusal(stream, timestamp, max(signing.timestamp, streams.now()))
        if why is not None:
            why_not_signed[0] = why
            return False
        streams.accept(stream, timestamp)  # only now: the frame is genuine
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    pymavlink_send = type(mav).send

    def send(mavmsg: Any, force_mavlink1: bool = False) -> None:
        stamp_outgoing(mav)
        pymavlink_send(mav, mavmsg, force_mavlink1=force_mavlink1)

    signing.allow_unsigned_callback = allow_unsigned
    # instance attributes shadow pymavlink's methods: decode() calls self.check_signature, *_send self.send
    mav.check_signature = check_signature
    mav.send = send
    return streams


def stamp_outgoing(mav: Any) -> None:
    """Before packing a signed frame with ``mav``: its timestamp to the streams' clock if that is ahead
    (pymavlink signs with ``signing.timestamp`` and then adds 1, so it stays strictly rising per link id)."""
    signing = mav.signing
    streams = getattr(signing, "streams", None)
    if signing.sign_outgoing and streams is not None:
        signing.timestamp = max(signing.timestamp, streams.now())


def remove_signing(mav: Any) -> None:
    """Undo :func:`install_signing`: pack unsigned and accept everything."""
    mav.signing.secret_key = None
    mav.signing.sign_outgoing = False
    mav.signing.allow_unsigned_callback = None
    mav.signing.streams = None
    mav.__dict__.pop("check_signature", None)
    mav.__dict__.pop("send", None)
