"""The endpoint's layers without sockets: URL parsing, geodesy, codec robustness, the parameter table and the
vehicle layer's GUIDED decoding and arming rules over a real BatchSim (the process as a whole is tested in
tests/integration/test_sim_bridge_flight.py and tests/interop)."""

from __future__ import annotations

import logging
import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.core import BatchSim
from sim_bridge.endpoint.codec import Channel
from sim_bridge.endpoint.geo import LATLON_TO_M, GeoOrigin, check_latlng
from sim_bridge.endpoint.lograte import RepeatLimiter
from sim_bridge.endpoint.params import MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_REAL32, ParamError, ParamTable
from sim_bridge.endpoint.routing import MAX_ROUTES, Router
from sim_bridge.endpoint.transport import MAX_TCP_BACKLOG_BYTES, Peer, TcpPeer, parse_url
from sim_bridge.endpoint.vehicle import (
    ACCEPTED,
    FAILED,
    BootSchedule,
    GuidedSubmode,
    Mode,
    Vehicle,
    VehicleEvents,
)

HOME = GeoOrigin.from_degrees(-35.363262, 149.165237, 584.0)


# --- routing (MAVLink_routing::check_and_forward of ArduPilot 4.6) -------------------------------------------
def _from(sysid: int, compid: int, msg: object) -> object:
    """``msg`` as a link would decode it from (sysid, compid)."""
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid).decode(
        bytearray(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid))))  # type: ignore[attr-defined]


def _heartbeat(sysid: int, compid: int, mav_type: int = 6) -> object:
    return _from(sysid, compid, mavlink.MAVLink_heartbeat_message(mav_type, 8, 0, 0, 0, 3))


def test_routing_learns_senders_but_not_ourselves_nor_broadcast_ids() -> None:
    router: Router[str] = Router()
    for link, (sysid, compid) in (("a", (255, 190)), ("b", (1, 191)), ("c", (0, 5)), ("d", (1, 0)), ("e", (1, 1))):
        router.check_and_forward(link, _heartbeat(sysid, compid), 1, ["a", "b", "c", "d", "e"])
    assert [(r.sysid, r.compid, r.link, r.mavtype) for r in router.routes] == [(255, 190, "a", 6), (1, 191, "b", 6)]
    router.forget_link("a")
    assert [r.link for r in router.routes] == ["b"]


def test_routing_table_keeps_the_first_routes_only() -> None:
    router: Router[str] = Router()
    for i in range(MAX_ROUTES + 5):
        router.check_and_forward("x", _heartbeat(100 + i, 1), 1, ["x"])
    assert len(router.routes) == MAX_ROUTES and router.routes[-1].sysid == 100 + MAX_ROUTES - 1


def test_our_own_echo_is_neither_acted_on_nor_forwarded() -> None:
    router: Router[str] = Router()
    router.check_and_forward("gcs", _heartbeat(255, 190), 1, ["gcs"])
    decision = router.check_and_forward("echo", _heartbeat(1, 1, 2), 1, ["gcs", "echo"])
    assert (decision.process_locally, decision.forward_to) == (False, [])


def test_radio_status_is_never_forwarded() -> None:
    router: Router[str] = Router()
    router.check_and_forward("gcs", _heartbeat(255, 190), 1, ["gcs"])
    radio = _from(51, 68, mavlink.MAVLink_radio_status_message(200, 190, 90, 40, 30, 0, 0))
    decision = router.check_and_forward("radio", radio, 1, ["gcs", "radio"])
    assert (decision.process_locally, decision.forward_to) == (True, [])


def test_heartbeat_is_not_sent_where_its_sender_is_known_nor_to_silent_links() -> None:
    """handle_heartbeat: every active link but the incoming one and those where that (sysid, compid) was
    heard (the same companion reached over two links must not loop)."""
    router: Router[str] = Router()
    router.check_and_forward("a", _heartbeat(255, 190), 1, ["a"])
    router.check_and_forward("b", _heartbeat(1, 191, 18), 1, ["a", "b"])
    decision = router.check_and_forward("c", _heartbeat(1, 191, 18), 1, ["a", "b", "c"])
    assert decision.process_locally and decision.forward_to == ["a"]
    assert router.check_and_forward("a", _heartbeat(255, 190), 1, ["a", "b"]).forward_to == ["b"]  # c silent


def test_a_message_for_another_system_goes_to_every_link_it_was_heard_on_once() -> None:
    router: Router[str] = Router()
    router.check_and_forward("a", _heartbeat(250, 190), 1, [])
    router.check_and_forward("a", _heartbeat(250, 191), 1, [])
    router.check_and_forward("b", _heartbeat(250, 5), 1, [])
    cmd = _from(255, 190, mavlink.MAVLink_command_long_message(250, 77, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    decision = router.check_and_forward("gcs", cmd, 1, [])
    assert (decision.process_locally, decision.forward_to) == (False, ["a", "b"])
    unknown = _from(255, 190, mavlink.MAVLink_command_long_message(42, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    assert router.check_and_forward("gcs", unknown, 1, []).forward_to == []


# --- URLs -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("url", ["tcp:127.0.0.1:5760", "udpin:127.0.0.1:14550", "udpout:127.0.0.1:14550"])
def test_urls_as_mavproxy_spells_them(url: str) -> None:
    assert str(parse_url(url)) == url


@pytest.mark.parametrize(("url", "why"), [("tcp:127.0.0.1", "SCHEME:HOST:PORT"), ("serial:x:1", "unknown scheme"),
                                          ("tcp::5760", "empty host"), ("tcp:127.0.0.1:http", "not a number"),
                                          ("udpin:127.0.0.1:70000", "outside")])
def test_bad_urls_are_named(url: str, why: str) -> None:
    with pytest.raises(ValueError, match=why) as err:
        parse_url(url)
    assert url in str(err.value)


# --- geodesy --------------------------------------------------------------------------------------------------
def test_flat_earth_matches_ardupilot_and_round_trips() -> None:
    assert LATLON_TO_M == pytest.approx(0.011131884502145034, rel=1e-12)  # ArduPilot's constant
    lat, lon = HOME.latlon_from_ne(100.0, -50.0)
    north, east = HOME.ne_from_latlon(lat, lon)
    assert (north, east) == pytest.approx((100.0, -50.0), abs=0.01)  # 1e-7 deg rounding: ~1 cm
    assert HOME.ne_from_latlon(HOME.lat_e7 + 1000, HOME.lon_e7)[0] == pytest.approx(11.13, abs=0.01)
    assert check_latlng(90e7, -180e7) and not check_latlng(90e7 + 1, 0) and not check_latlng(0, 180e7 + 1)


# --- codec ------------------------------------------------------------------------------------------------------
class _Sink(Peer):
    def __init__(self) -> None:
        super().__init__("test sink")
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def flush(self) -> None:
        pass

    @property
    def pending_bytes(self) -> int:
        return 0


def _frame(msg: object) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return msg.pack(mav)  # type: ignore[attr-defined]


def test_codec_skips_garbage_truncation_and_bad_crc_then_parses() -> None:
    ch = Channel(_Sink(), system_id=1, datagrams=True)  # per datagram, as from UDP
    good = _frame(mavlink.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    assert ch.decode(bytes(range(256)) * 3) == []
    assert ch.decode(bad_crc) == []
    assert ch.decode(good[:7]) == []  # a truncated datagram: dropped, not glued to the next one
    assert [m.get_type() for m in ch.decode(good + good)] == ["PARAM_REQUEST_READ", "PARAM_REQUEST_READ"]
    assert ch.bad_packets >= 3


def test_codec_on_a_stream_completes_frames_split_across_reads() -> None:
    ch = Channel(_Sink(), system_id=1)  # TCP: a frame may arrive in pieces
    good = _frame(mavlink.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    assert ch.decode(good[:7]) == []
    assert [m.get_type() for m in ch.decode(good[7:] + good)] == ["PARAM_REQUEST_READ", "PARAM_REQUEST_READ"]
    assert ch.bad_packets == 0


def test_codec_encodes_with_our_ids_and_its_own_sequence() -> None:
    sink = _Sink()
    ch = Channel(sink, system_id=7)
    for _ in range(2):
        ch.send(mavlink.MAVLink_heartbeat_message(14, 3, 0x51, 0, 3, 3))
    parser = mavlink.MAVLink(None)
    first, second = (parser.parse_char(b) for b in sink.sent)
    assert (first.get_srcSystem(), first.get_srcComponent()) == (7, 1)
    assert (first.get_seq(), second.get_seq()) == (0, 1)


# --- parameters ---------------------------------------------------------------------------------------------------
def test_param_table_serves_core_and_endpoint_parameters_in_one_order() -> None:
    sim = BatchSim(1)
    table = ParamTable(sim)
    assert table.names == sorted(table.names) and len(table) == len(set(table.names))
    for name in ("PSC_POSXY_P", "ATC_RAT_RLL_P", "DISARM_DELAY", "GUID_TIMEOUT", "FS_GCS_ENABLE", "SYSID_MYGCS",
                 "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB", "SIM_WIND_FORCE"):
        assert name in table, name
        assert len(name) <= 16
    assert table.get("GUID_TIMEOUT") == 3.0 and table.get("FS_GCS_TIMEOUT") == 5.0
    assert table.param_type("FS_GCS_ENABLE") == MAV_PARAM_TYPE_INT8
    assert table.param_type("PSC_POSXY_P") == MAV_PARAM_TYPE_REAL32
    assert table.set("FS_GCS_ENABLE", 1.4) == 1.0  # integer parameters are stored rounded
    table.set("WPNAV_SPEED", 250.0)
    assert sim.params["WPNAV_SPEED"] == 250.0  # core parameters live in the simulator


@pytest.mark.parametrize(("name", "value", "why"), [("NO_SUCH_PARAM", 1.0, "unknown parameter"),
                                                     ("GUID_TIMEOUT", 99.0, "outside"),
                                                     ("GUID_TIMEOUT", math.nan, "not finite"),
                                                     ("WPNAV_SPEED", 1e9, "WPNAV_SPEED")])
def test_param_table_refuses_bad_sets_and_keeps_the_value(name: str, value: float, why: str) -> None:
    table = ParamTable(BatchSim(1))
    before = table.values()
    with pytest.raises(ParamError, match=why):
        table.set(name, value)
    assert table.values() == before


# --- vehicle layer -------------------------------------------------------------------------------------------------
class _Recorder:
    def __init__(self) -> None:
        self.texts: list[tuple[int, str]] = []
        self.broadcasts: list[str] = []


def _vehicle() -> tuple[Vehicle, _Recorder]:
    sim = BatchSim(1)
    rec = _Recorder()
    events = VehicleEvents(lambda sev, text: rec.texts.append((sev, text)), rec.broadcasts.append)
    v = Vehicle(sim, ParamTable(sim), HOME, events, BootSchedule(0.0, 0.1, 0.2))
    return v, rec


def _run(v: Vehicle, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.05))):
        v.sim.step(5)
        v.update()


def _hovering() -> tuple[Vehicle, _Recorder]:
    v, rec = _vehicle()
    _run(v, 0.3)
    assert v.set_mode(Mode.GUIDED)
    assert v.arm(force=False) == ACCEPTED
    assert v.takeoff(5.0) == ACCEPTED
    _run(v, 8.0)
    assert abs(v.altitude_above_home_m() - 5.0) < 0.3
    return v, rec


def test_arming_waits_for_home_then_position_and_refuses_unarmable_modes() -> None:
    v, rec = _vehicle()
    assert v.set_mode(Mode.GUIDED)  # disarmed: any mode is accepted, as Copter::set_mode does
    assert v.arm(force=False) == FAILED and rec.texts[-1] == (2, "Arm: AHRS: waiting for home")
    _run(v, 0.15)
    assert v.arm(force=True) == FAILED and rec.texts[-1] == (2, "Arm: Need Position Estimate")  # mandatory
    _run(v, 0.2)
    assert v.set_mode(Mode.BRAKE)
    assert v.arm(force=False) == FAILED and rec.texts[-1] == (2, "Arm: BRAKE mode not armable")
    assert v.set_mode(Mode.GUIDED) and v.arm(force=False) == ACCEPTED and rec.texts[-1] == (6, "Arming motors")
    assert v.base_mode() == 0xD9


@pytest.mark.parametrize(("mask", "submode"), [(0x0DF8, GuidedSubmode.POS), (0x0DC7, GuidedSubmode.VELACCEL),
                                               (0x0C3F, GuidedSubmode.ACCEL), (0x0DC0, GuidedSubmode.POSVELACCEL),
                                               (0x0C00, GuidedSubmode.POSVELACCEL), (0x09F8, GuidedSubmode.POS),
                                               (0x05C7, GuidedSubmode.VELACCEL)])
def test_type_masks_select_the_guided_submode_as_arducopter(mask: int, submode: GuidedSubmode) -> None:
    v, _ = _vehicle()
    v.set_mode(Mode.GUIDED)
    v.set_position_target_local(1, mask, (1.0, 2.0, -3.0), (0.5, 0.0, 0.0), (0.1, 0.0, 0.0), 0.3, 0.1)
    assert v.guided.submode == submode
    assert (v.guided.yaw_rad is None) == bool(mask & 0x400)
    assert (v.guided.yaw_rate_radps is None) == bool(mask & 0x800)


@pytest.mark.parametrize(("frame", "mask", "pos", "vel"), [(2, 0x0DF8, (1, 0, 0), (0, 0, 0)),
                                                            (1, 0x0FFF, (0, 0, 0), (0, 0, 0)),
                                                            (1, 0x0DF8, (math.nan, 0, 0), (0, 0, 0)),
                                                            (1, 0x0DC7, (0, 0, 0), (1001.0, 0, 0)),
                                                            (1, 0x0E3F, (0, 0, 0), (0, 0, 0))])
def test_unusable_targets_stop_and_are_logged(frame: int, mask: int, pos: tuple, vel: tuple,
                                              caplog: pytest.LogCaptureFixture) -> None:
    v, _ = _vehicle()
    v.set_mode(Mode.GUIDED)
    v.set_position_target_local(1, 0x0DF8, (5.0, 0.0, -5.0), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
    v.set_position_target_local(frame, mask, pos, vel, (1.0, 0, 0), 0.0, 0.0)
    assert v.guided.submode == GuidedSubmode.VELACCEL and not np.any(v.guided.velocity_ned_mps)
    assert "GUIDED target refused" in caplog.text


def test_targets_outside_guided_are_ignored() -> None:
    v, _ = _vehicle()
    v.set_mode(Mode.LOITER)
    v.set_position_target_local(1, 0x0DF8, (5.0, 0.0, -5.0), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
    assert v.guided.submode == GuidedSubmode.VELACCEL and not np.any(v.guided.position_ned_m)


def test_body_offset_target_is_rotated_by_yaw() -> None:
    v, _ = _hovering()
    v.set_position_target_local(1, 0x0DF8 & ~0x400, tuple(v.position_ned_m), (0, 0, 0), (0, 0, 0), math.pi / 2, 0)
    _run(v, 6.0)
    assert v.yaw_rad == pytest.approx(math.pi / 2, abs=0.05)
    start = v.position_ned_m
    v.set_position_target_local(9, 0x0DF8, (4.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
    goal = v.guided.position_ned_m
    assert goal[0] == pytest.approx(start[0], abs=0.3) and goal[1] == pytest.approx(start[1] + 4.0, abs=0.3)


def test_velocity_target_expires_after_guid_timeout_and_position_target_persists() -> None:
    v, _ = _hovering()
    v.params.set("GUID_TIMEOUT", 1.0)
    v.set_position_target_local(1, 0x0DC7, (0, 0, 0), (1.0, 0.0, 0.0), (0, 0, 0), 0.0, 0.0)
    _run(v, 0.8)
    assert v.guided.velocity_ned_mps[0] == 1.0 and not v.guided.timed_out
    _run(v, 0.4)
    assert v.guided.timed_out and not np.any(v.guided.velocity_ned_mps)
    v.set_position_target_local(1, 0x0DF8, (2.0, 1.0, -5.0), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
    _run(v, 12.0)
    assert np.linalg.norm(v.position_ned_m - np.array([2.0, 1.0, -5.0])) < 0.3


def test_land_descends_and_disarms_on_touchdown() -> None:
    v, rec = _hovering()
    assert v.land_command() == ACCEPTED
    _run(v, 25.0)
    assert not v.armed and v.landed and (6, "Disarming motors") in rec.texts


def test_condition_yaw_turns_in_guided() -> None:
    v, _ = _hovering()
    assert v.condition_yaw(90.0, 0.0, 1.0, 0.0) == ACCEPTED
    _run(v, 6.0)
    assert v.yaw_rad == pytest.approx(math.pi / 2, abs=0.05)
    assert v.condition_yaw(400.0, 0.0, 1.0, 0.0) == FAILED


# --- log rate limiting -------------------------------------------------------------------------------------
class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_repeated_log_lines_pass_a_burst_then_a_summary_with_the_count(caplog: pytest.LogCaptureFixture) -> None:
    logger = logging.getLogger("sim_bridge.test_lograte")
    clock = _Clock()
    limiter = RepeatLimiter(logger, burst=2, window_s=10.0, clock=clock)
    logger.addFilter(limiter)
    try:
        with caplog.at_level(logging.INFO, logger=logger.name):
            for i in range(50):
                logger.warning("%s: bad packet %d", "link A", i)
            logger.info("something else")
            clock.t = 9.0
            limiter.flush()  # the window has not ended: nothing yet
            assert len(caplog.records) == 3
            clock.t = 10.5
            limiter.flush()
            logger.warning("%s: bad packet %d", "link A", 99)  # a new window: shown again
    finally:
        logger.removeFilter(limiter)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[:3] == ["link A: bad packet 0", "link A: bad packet 1", "something else"]
    assert lines[3] == "48 more like this in the last 10 s, not shown; the last: link A: bad packet 49"
    assert caplog.records[3].levelno == logging.WARNING
    assert lines[4:] == ["link A: bad packet 99"]


def test_log_lines_of_one_kind_are_limited_together_whatever_link_or_value_they_name(
        caplog: pytest.LogCaptureFixture) -> None:
    """Issue 17 #10: a flood from ever new source ports (or naming ever new parameters) made every line a
    kind of its own, so nothing was limited (~70 lines/s under fuzz); the kind is the format string."""
    logger = logging.getLogger("sim_bridge.test_lograte_kinds")
    clock = _Clock()
    limiter = RepeatLimiter(logger, burst=3, window_s=10.0, clock=clock)
    logger.addFilter(limiter)
    try:
        with caplog.at_level(logging.INFO, logger=logger.name):
            for port in range(40000, 41000):
                logger.warning("%s: ignored malformed MAVLink data (%s); %d so far", f"udpin peer 127.0.0.1:{port}",
                               "Bad prefix", 1)
                logger.info("PARAM_SET of unknown parameter %r ignored", f"P{port}")
            clock.t = 10.0
            limiter.flush()
    finally:
        logger.removeFilter(limiter)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2 * 3 + 2, lines
    assert lines[-2:] == [
        "997 more like this in the last 10 s, not shown; the last: udpin peer 127.0.0.1:40999: ignored malformed "
        "MAVLink data (Bad prefix); 1 so far",
        "997 more like this in the last 10 s, not shown; the last: PARAM_SET of unknown parameter 'P40999' ignored"]


def test_log_limiter_flushes_everything_on_request_and_checks_its_settings(caplog: pytest.LogCaptureFixture) -> None:
    logger = logging.getLogger("sim_bridge.test_lograte2")
    limiter = RepeatLimiter(logger, burst=1, window_s=10.0, clock=_Clock())
    logger.addFilter(limiter)
    try:
        with caplog.at_level(logging.INFO, logger=logger.name):
            for _ in range(3):
                logger.info("same")
            limiter.flush(everything=True)
    finally:
        logger.removeFilter(limiter)
    assert [r.getMessage() for r in caplog.records] == [
        "same", "2 more like this in the last 0 s, not shown; the last: same"]
    with pytest.raises(ValueError, match="burst must be >= 1"):
        RepeatLimiter(logger, burst=0)
    with pytest.raises(ValueError, match="window_s > 0"):
        RepeatLimiter(logger, window_s=float("nan"))


def test_a_client_that_does_not_read_has_its_dropped_messages_counted_in_the_log(
        caplog: pytest.LogCaptureFixture) -> None:
    ours, theirs = socket.socketpair()
    try:
        ours.setblocking(False)
        peer = TcpPeer("tcp test client", ours, on_writable_change=lambda p: None, on_close=lambda p: None)
        message = bytes(4096)
        fits = MAX_TCP_BACKLOG_BYTES // len(message)
        with caplog.at_level(logging.INFO, logger="sim_bridge.endpoint"):
            for _ in range(fits + 44):  # never flushed: the backlog fills, then whole messages are dropped
                peer.send(message)
            assert peer.pending_bytes == fits * len(message) and peer.dropped_messages == 44
            peer.report_drops()
            peer.report_drops()  # nothing new: nothing said
            peer.send(message)  # one more, told when the client goes
            peer.close("test over")
    finally:
        theirs.close()
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0].startswith("tcp test client: dropping outgoing messages (client not reading")
    assert [ln for ln in lines if "outgoing messages dropped so far" in ln] == [
        f"tcp test client: {n} outgoing messages dropped so far (last: client not reading, 1048576 bytes backlog)"
        for n in (44, 45)]
    assert lines[-1] == "client disconnected: tcp test client (test over)"


def test_speed_overrides_are_m_per_s_inside_and_cm_per_s_at_the_cascade() -> None:
    """DO_CHANGE_SPEED keeps m/s on the vehicle; the cascade gets ArduPilot's cm/s, clamped to the range."""
    from sim_bridge.endpoint import navigation, speeds

    v, _rec = _hovering()
    assert navigation.change_speed(v, 1, 4.5) == ACCEPTED
    assert v.speed_overrides_mps == {"WPNAV_SPEED": 4.5}
    assert v.sim._speed_overrides == {"WPNAV_SPEED": 450.0}
    assert speeds.limit_mps(v, "WPNAV_SPEED") == 4.5
    assert speeds.limit_mps(v, "WPNAV_SPEED_UP") == v.params.get("WPNAV_SPEED_UP") * 0.01
    assert navigation.change_speed(v, 2, 50.0) == ACCEPTED  # above WPNAV_SPEED_UP's range (10 m/s): clamped
    assert v.speed_overrides_mps == {"WPNAV_SPEED": 4.5, "WPNAV_SPEED_UP": 10.0}
    assert v.set_mode(Mode.LOITER)  # a mode change loads the pilot's vertical limits instead
    up_cms = v.params.get("PILOT_SPEED_UP")
    assert v.speed_overrides_mps["WPNAV_SPEED_UP"] == up_cms * 0.01
    assert v.sim._speed_overrides["WPNAV_SPEED_UP"] == up_cms
