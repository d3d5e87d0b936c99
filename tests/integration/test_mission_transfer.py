"""Mission transfer client against a scripted ArduPilot-like MAVLink peer over real loopback UDP sockets.

The peer speaks the mission protocol the way ArduPilot Copter 4.6 does (MissionItemProtocol.cpp): it asks
with MISSION_REQUEST (not _INT) on upload, re-asks after a timeout, answers a duplicate item with
INVALID_SEQUENCE and an item outside an upload with ERROR, replaces seq 0 with its own home, and answers
downloads with the non-INT frame numbers. A relay thread between client and peer drops packets.
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mission.mavlink_items import WireItem, mission_to_wire
from mission.model import ItemKind, Mission, MissionItem, Origin
from mission.tools.lossy_relay import LossyRelay
from mission.transfer import MissionClient, MissionTransferError

HOME = Origin(-35.3632621, 149.1652374, 584.09)
EXAMPLES = Path(__file__).resolve().parents[2] / "mission" / "examples"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ScriptedVehicle(threading.Thread):
    """A minimal ArduPilot-like mission server on ``udpin:127.0.0.1:port`` (sysid 1, compid 1).

    :param port: UDP port to listen on
    :param resend_s: re-ask for the awaited item after this long (ArduPilot: 1 s)
    :param cancel_s: cancel an upload after this long without an item (ArduPilot: 8 s)
    :param max_items: answer NO_SPACE above this count
    :param refuse_command: answer this command with MAV_MISSION_UNSUPPORTED
    """

    def __init__(self, port: int, resend_s: float = 0.25, cancel_s: float = 8.0, max_items: int = 700,
                 refuse_command: int | None = None, silent: bool = False, corrupt_last: bool = False,
                 mute_after: int | None = None, request_int: bool = False) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1,
                                               dialect="ardupilotmega")
        self.resend_s = resend_s
        self.cancel_s = cancel_s
        self.max_items = max_items
        self.refuse_command = refuse_command
        self.silent = silent
        self.corrupt_last = corrupt_last  # store the last item with a wrong altitude (a faulty vehicle)
        self.mute_after = mute_after  # stop answering mission messages after this many (a link that dies)
        self.mission_messages = 0
        self.request_int = request_int  # ask with MISSION_REQUEST_INT (PX4, newer firmware) instead of ArduPilot's
        self.stored: list[WireItem] = [self._home()]
        self.receiving = False
        self.buffer: list[WireItem] = []
        self.request_i = 0
        self.count = 0
        self.last_request = 0.0
        self.last_receive = 0.0
        self.dest: tuple[int, int] | None = None
        self.stop = threading.Event()
        self.acks_sent: list[int] = []

    @staticmethod
    def _home() -> WireItem:
        return WireItem.from_int(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, round(HOME.lat_deg * 1e7),
                                 round(HOME.lon_deg * 1e7), HOME.alt_amsl_m)

    def _ack(self, msg: object, result: int) -> None:
        self.acks_sent.append(result)
        self.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result)

    def _request(self) -> None:
        send = self.conn.mav.mission_request_int_send if self.request_int else self.conn.mav.mission_request_send
        send(self.dest[0], self.dest[1], self.request_i)
        self.last_request = time.monotonic()

    def run(self) -> None:
        last_heartbeat = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now - last_heartbeat > 0.5:
                self.conn.mav.heartbeat_send(14, 3, 0x51, 0, 3)  # udpin sends only once a client has spoken
                last_heartbeat = now
            if self.receiving:
                if now - self.last_receive > self.cancel_s:
                    self.receiving = False
                    self.conn.mav.mission_ack_send(self.dest[0], self.dest[1], 15)
                elif now - self.last_request > self.resend_s:
                    self._request()
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None or self.silent:
                continue
            if msg.get_type().startswith("MISSION_"):
                self.mission_messages += 1
                if self.mute_after is not None and self.mission_messages > self.mute_after:
                    self.receiving = False
                    continue
            self.handle(msg)

    def handle(self, msg: object) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.receiving and src != self.dest:
                self._ack(msg, 14)  # DENIED
                return
            if msg.count > self.max_items:
                self._ack(msg, 4)  # NO_SPACE
                return
            self.dest = src
            if msg.count == 0:
                self.stored = [self._home()]
                self._ack(msg, 0)
                return
            self.receiving = True
            self.count = msg.count
            self.request_i = 0
            self.buffer = []
            self.last_receive = time.monotonic()
            self._request()
        elif kind == "MISSION_ITEM_INT":
            if not self.receiving:
                self._ack(msg, 1)  # ERROR: not receiving
                return
            if msg.seq != self.request_i:
                self._ack(msg, 13)  # INVALID_SEQUENCE
                return
            if self.refuse_command is not None and msg.command == self.refuse_command:
                self.receiving = False
                self._ack(msg, 3)  # UNSUPPORTED
                return
            self.buffer.append(WireItem.from_message(msg))
            self.last_receive = time.monotonic()
            self.request_i += 1
            if self.request_i >= self.count:
                self.receiving = False
                self.stored = [self._home()] + self.buffer[1:]  # ArduPilot keeps its own home in seq 0
                if self.corrupt_last:
                    self.stored[-1] = dataclasses.replace(self.stored[-1], z=self.stored[-1].z + 5.0)
                self._ack(msg, 0)
            else:
                self._request()
        elif kind == "MISSION_REQUEST_LIST":
            if self.receiving:
                self._ack(msg, 14)
                return
            self.conn.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), len(self.stored))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if self.receiving:
                self._ack(msg, 14)
                return
            if msg.seq >= len(self.stored):
                self._ack(msg, 13)
                return
            item = self.stored[msg.seq]
            frame = {5: 0, 6: 3, 11: 10}.get(item.frame, item.frame)
            p4 = 0.0 if math.isnan(item.param4) else item.param4
            self.conn.mav.mission_item_int_send(msg.get_srcSystem(), msg.get_srcComponent(), item.seq, frame,
                                                item.command, 0, item.autocontinue, item.param1, item.param2,
                                                item.param3, p4, *item.xy_int(), item.z)
        elif kind == "MISSION_CLEAR_ALL":
            ok = not self.receiving
            if ok:
                self.stored = [self._home()]
            self._ack(msg, 0 if ok else 1)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=5)
        self.conn.close()


def _client_connection(port: int) -> object:
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")


@pytest.fixture(params=["MISSION_REQUEST", "MISSION_REQUEST_INT"])
def vehicle(request: pytest.FixtureRequest):
    peer = ScriptedVehicle(free_udp_port(), request_int=request.param == "MISSION_REQUEST_INT")
    peer.start()
    yield peer
    peer.close()


def _square() -> Mission:
    points = [(10, 0, -10), (10, 10, -10), (0, 10, -10), (0, 0, -10)]
    items = [MissionItem(ItemKind.TAKEOFF, alt_m=10.0)]
    items += [MissionItem.from_local_ned(ItemKind.WAYPOINT, p, hold_s=1.0) for p in points]
    items[2] = MissionItem.from_local_ned(ItemKind.WAYPOINT, points[1], speed_mps=2.0, acceptance_radius_m=1.5)
    items.append(MissionItem(ItemKind.LAND))
    return Mission(items=items)


def _same_items(sent: list[WireItem], got: list[WireItem]) -> None:
    assert len(sent) == len(got)
    for a, b in zip(sent[1:], got[1:], strict=True):
        assert (a.command, *a.xy_int()) == (b.command, *b.xy_int())
        assert {5: 0, 6: 3}.get(a.frame, a.frame) == {5: 0, 6: 3}.get(b.frame, b.frame)
        assert a.z == pytest.approx(b.z)
        assert (a.param1, a.param2, a.param3) == pytest.approx((b.param1, b.param2, b.param3))


def test_upload_download_round_trip(vehicle: ScriptedVehicle) -> None:
    conn = _client_connection(vehicle.conn.port.getsockname()[1])
    try:
        client = MissionClient(conn, item_timeout_s=0.5, retries=4, deadline_s=20)
        progress: list[tuple[str, int, int]] = []
        mission = _square()
        client.upload(mission, home=HOME, progress=lambda *p: progress.append(p))
        sent = mission_to_wire(mission, home=HOME)
        assert progress[-1] == ("upload", len(sent), len(sent))
        got_items = client.download_items()
        _same_items(sent, got_items)
        back = client.download()
        assert (back.origin.lat_deg, back.origin.lon_deg) == (HOME.lat_deg, HOME.lon_deg)
        assert back.origin.alt_amsl_m == pytest.approx(HOME.alt_amsl_m, abs=1e-4)  # z is a float32
        assert [i.kind for i in back.items] == [i.kind for i in mission.items]
        assert back.items[2].speed_mps == 2.0 and back.items[2].acceptance_radius_m == 1.5
        local = back.to_local_ned()
        for a, b in zip(mission.items, local.items, strict=True):
            if a.ned_m is not None:
                assert b.ned_m == pytest.approx(a.ned_m, abs=0.01)  # degE7 quantisation, ~1 cm
        client.clear()
        assert len(client.download_items()) == 1  # home only
    finally:
        conn.close()


def test_upload_refused_is_reported_by_name() -> None:
    peer = ScriptedVehicle(free_udp_port(), refuse_command=21)
    peer.start()
    conn = _client_connection(peer.conn.port.getsockname()[1])
    try:
        client = MissionClient(conn, item_timeout_s=0.5, retries=3, deadline_s=10)
        with pytest.raises(MissionTransferError, match="MAV_MISSION_UNSUPPORTED") as info:
            client.upload(_square(), home=HOME)
        assert info.value.result == 3
        assert len(client.download_items()) == 1  # nothing half-stored
    finally:
        conn.close()
        peer.close()


def test_no_space_is_reported_by_name() -> None:
    peer = ScriptedVehicle(free_udp_port(), max_items=3)
    peer.start()
    conn = _client_connection(peer.conn.port.getsockname()[1])
    try:
        with pytest.raises(MissionTransferError, match="MAV_MISSION_NO_SPACE"):
            MissionClient(conn, item_timeout_s=0.5, retries=3, deadline_s=10).upload(_square(), home=HOME)
    finally:
        conn.close()
        peer.close()


def test_silent_vehicle_fails_within_deadline() -> None:
    peer = ScriptedVehicle(free_udp_port(), silent=True)
    peer.start()
    conn = _client_connection(peer.conn.port.getsockname()[1])
    try:
        client = MissionClient(conn, item_timeout_s=0.2, retries=2, deadline_s=5)
        start = time.monotonic()
        with pytest.raises(MissionTransferError, match="no answer"):
            client.upload(_square(), home=HOME)
        with pytest.raises(MissionTransferError, match="no answer"):
            client.download()
        with pytest.raises(MissionTransferError, match="no answer"):
            client.clear()
        assert time.monotonic() - start < 5.0
    finally:
        conn.close()
        peer.close()


def test_round_trip_through_lossy_relay() -> None:
    """20 % of datagrams dropped each way (seeded): upload, download and clear still succeed in time."""
    peer = ScriptedVehicle(free_udp_port(), resend_s=0.3)
    peer.start()
    relay = LossyRelay(peer.conn.port.getsockname()[1], drop=0.2, seed=7)
    relay.start()
    conn = _client_connection(relay.port)
    try:
        client = MissionClient(conn, item_timeout_s=0.4, retries=8, deadline_s=30)
        mission = _square()
        start = time.monotonic()
        client.upload(mission, home=HOME)
        sent = mission_to_wire(mission, home=HOME)
        _same_items(sent, peer.stored)  # what the vehicle stored, not what the client believes
        _same_items(sent, client.download_items())
        client.clear()
        elapsed = time.monotonic() - start
        assert relay.dropped > 0
        assert elapsed < 30
    finally:
        conn.close()
        relay.close()
        peer.close()


def _msgid(datagram: bytes) -> int | None:
    if datagram[:1] == b"\xfd" and len(datagram) >= 10:
        return datagram[7] | datagram[8] << 8 | datagram[9] << 16
    if datagram[:1] == b"\xfe" and len(datagram) >= 6:
        return datagram[5]
    return None


class _DropFirstAck:
    """Drop the first MISSION_ACK (id 47) the vehicle sends: the upload's final ACK."""

    def __init__(self) -> None:
        self.dropped = 0

    def __call__(self, datagram: bytes, direction: str) -> bool:
        if direction == "to_client" and _msgid(datagram) == 47 and self.dropped == 0:
            self.dropped += 1
            return True
        return False


@pytest.mark.parametrize("corrupt", [False, True], ids=["vehicle-stored-it", "vehicle-stored-garbage"])
def test_lost_final_ack_is_settled_by_download(corrupt: bool) -> None:
    """The final ACK is lost: the repeated last item gets ERROR; only a verifying download decides."""
    peer = ScriptedVehicle(free_udp_port(), corrupt_last=corrupt)
    peer.start()
    drop = _DropFirstAck()
    relay = LossyRelay(peer.conn.port.getsockname()[1], drop=0.0, drop_if=drop)
    relay.start()
    conn = _client_connection(relay.port)
    try:
        client = MissionClient(conn, item_timeout_s=0.3, retries=3, deadline_s=15)
        if corrupt:
            with pytest.raises(MissionTransferError, match="the vehicle's mission differs: seq 7: position differs"):
                client.upload(_square(), home=HOME)
        else:
            client.upload(_square(), home=HOME)
            assert client.last_upload_verified_by_download
        assert drop.dropped == 1
        assert 1 in peer.acks_sent  # MAV_MISSION_ERROR to the repeated item, as ArduPilot answers
    finally:
        conn.close()
        relay.close()
        peer.close()


class _StaleErrorBeforeCount(ScriptedVehicle):
    """Answers the first MISSION_REQUEST_LIST with a MAV_MISSION_ERROR first, then the count: the ERROR to an item
    the client repeated just before, crossing on the link (an upload whose final ACK was lost)."""

    stale_sent = False

    def handle(self, msg: object) -> None:
        if msg.get_type() == "MISSION_REQUEST_LIST" and not self.stale_sent:
            self.stale_sent = True
            self._ack(msg, 1)
        super().handle(msg)


def test_a_stale_error_ack_does_not_fail_a_download() -> None:
    """ArduPilot answers MISSION_REQUEST_LIST with MISSION_COUNT (or DENIED while an upload runs), never ERROR."""
    peer = _StaleErrorBeforeCount(free_udp_port())
    peer.start()
    conn = _client_connection(peer.conn.port.getsockname()[1])
    try:
        client = MissionClient(conn, item_timeout_s=0.3, retries=3, deadline_s=15)
        client.upload(_square(), home=HOME)
        sent = mission_to_wire(_square(), home=HOME)
        _same_items(sent, client.download_items())
        assert peer.stale_sent and 1 in peer.acks_sent
    finally:
        conn.close()
        peer.close()


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission.cli", *args], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[2])


def test_cli_interrupted_download_leaves_no_file(tmp_path: Path) -> None:
    peer = ScriptedVehicle(free_udp_port())
    peer.start()
    try:
        port = peer.conn.port.getsockname()[1]
        url = f"udpout:127.0.0.1:{port}"
        fast = ("--item-timeout", "0.2", "--retries", "2", "--heartbeat-timeout", "5")
        up = _run_cli("upload", str(EXAMPLES / "langley.yaml"), "--connect", url, "--origin=-35.36,149.16,600", *fast)
        assert up.returncode == 0, up.stderr
        target = tmp_path / "vehicle.yaml"
        target.write_text("the operator's previous file\n")
        peer.mute_after = peer.mission_messages + 5  # the link dies in the middle of the download
        down = _run_cli("download", "--connect", url, "-o", str(target), *fast)
        assert down.returncode == 1
        errors = [line for line in down.stderr.splitlines() if line.startswith("mission: error:")]
        assert len(errors) == 1 and "no answer from the vehicle waiting for item" in errors[0]
        assert "Traceback" not in down.stderr
        assert target.read_text() == "the operator's previous file\n"
        assert [p.name for p in tmp_path.iterdir()] == ["vehicle.yaml"]  # no temporary left behind
    finally:
        peer.close()


def test_cli_interrupted_upload_is_reported_as_failed() -> None:
    peer = ScriptedVehicle(free_udp_port(), mute_after=4)
    peer.start()
    try:
        url = f"udpout:127.0.0.1:{peer.conn.port.getsockname()[1]}"
        up = _run_cli("--json", "upload", str(EXAMPLES / "langley.yaml"), "--connect", url,
                      "--origin=-35.36,149.16,600", "--item-timeout", "0.2", "--retries", "2")
        assert up.returncode == 1
        result = json.loads(up.stdout)
        assert result["ok"] is False and result["error"].startswith("upload failed: no answer from the vehicle")
        assert len(peer.stored) == 1  # the vehicle kept nothing of it
    finally:
        peer.close()


def test_upload_while_another_client_uploads_is_denied_by_name(vehicle: ScriptedVehicle) -> None:
    port = vehicle.conn.port.getsockname()[1]
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190,
                                       dialect="ardupilotmega")
    conn = _client_connection(port)
    try:
        other.mav.mission_count_send(1, 1, 5)  # another GCS starts an upload and then goes quiet
        deadline = time.monotonic() + 5
        while not vehicle.receiving and time.monotonic() < deadline:
            time.sleep(0.01)
        assert vehicle.receiving
        with pytest.raises(MissionTransferError, match="upload refused by the vehicle: MAV_MISSION_DENIED") as info:
            MissionClient(conn, item_timeout_s=0.5, retries=2, deadline_s=5).upload(_square(), home=HOME)
        assert info.value.result_name == "MAV_MISSION_DENIED"
        with pytest.raises(MissionTransferError, match="MAV_MISSION_DENIED"):
            MissionClient(conn, item_timeout_s=0.5, retries=2, deadline_s=5).download()
    finally:
        other.close()
        conn.close()


def test_legacy_mission_item_answers_are_scaled() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    msg = mavlink.MAVLink_mission_item_message(255, 190, 3, 3, 16, 0, 1, 2.0, 1.0, 0, 0, -35.3632621, 149.1652374, 10)
    item = WireItem.from_message(msg)
    assert (*item.xy_int(), item.z, item.param1) == (-353632621, 1491652374, 10.0, 2.0)
