"""Every behaviour issue 3 lists, one test each, with pymavlink as the client over real loopback sockets.

Expected behaviour is ArduPilot Copter 4.6's (ArduCopter/GCS_Mavlink.cpp, mode_guided.cpp, takeoff.cpp,
libraries/GCS_MAVLink/MissionItemProtocol.cpp, AP_Arming) and DESIGN.md section 5; where the reference
recording shows it, the recording is the authority. Flight tests run sim-bridge in lock-step so they
take a fraction of their simulated duration and are deterministic.
"""

from __future__ import annotations

import contextlib
import math
import signal
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

import pytest

from tests.interop.mavdriver import (
    AUTO,
    BRAKE,
    GUIDED,
    LAND,
    LANDED_ON_GROUND,
    LOITER,
    MASK_ACCEL,
    MASK_POS_VEL,
    MASK_POSITION,
    MASK_VELOCITY,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    RTL,
    SAFETY_ARMED,
    STABILIZE,
    Driver,
    horizontal_distance_m,
    speed_mps,
    upload_positions,
)
from tests.simproc import SimBridge, _mavutil, command_long, recv_match_deadline, wait_for

GUIDED_ENABLED_MODES = {AUTO, GUIDED, LOITER, RTL, 16, BRAKE}  # GCS_MAVLINK_Copter::base_mode()
MAV_MISSION_ACCEPTED, MAV_MISSION_DENIED, MAV_MISSION_OPERATION_CANCELLED = 0, 14, 15
MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT = 0, 3
MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
M_PER_DEG_LAT = 111_320.0


def mavlink() -> Any:
    return _mavutil().mavlink


# --- fixtures ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ground():
    """A lock-step vehicle that stays on the ground (protocol, parameter, mode and arming tests)."""
    with SimBridge(lockstep=True, seed=2) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        yield drv


class Flight:
    """A lock-step vehicle for flight tests; ``hover()`` brings it back to a known GUIDED hover."""

    def __init__(self, sim: SimBridge, drv: Driver) -> None:
        self.sim = sim
        self.drv = drv

    def hover(self, at: tuple[float, float, float] = (0.0, 0.0, -10.0), yaw_rad: float | None = None) -> Any:
        drv = self.drv
        if not drv.armed() or drv.landed_state() == LANDED_ON_GROUND:
            if drv.mode() != GUIDED:
                assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
            drv.arm_when_ready()
            drv.takeoff(-at[2])
        if drv.mode() != GUIDED:
            ack = drv.set_mode(GUIDED)
            assert ack.result == MAV_RESULT_ACCEPTED, f"GUIDED refused in flight: {ack}"
        if yaw_rad is None:
            drv.local_target(1, MASK_POSITION, pos=at)
        else:
            drv.local_target(1, MASK_POSITION & ~0x0400, pos=at, yaw=yaw_rad)  # yaw bit cleared: yaw used
        drv.run_until(lambda: (p := drv.position()) is not None and math.dist((p.x, p.y, p.z), at) < 0.3,
                      60.0, f"hovering at {at}")
        return drv.wait_settled()

    def home(self) -> Any:
        home = self.drv.last("HOME_POSITION")
        assert home is not None, "no HOME_POSITION (requested at 1 Hz)"
        return home


@pytest.fixture(scope="module")
def flight():
    with SimBridge(listen=["tcp", "udpin"], lockstep=True, seed=3) as sim:
        drv = Driver(sim, sim.connect(0))
        drv.request_standard_streams()
        yield Flight(sim, drv)


def wait_mode(drv: Driver, mode: int, max_sim_s: float = 3.0) -> Any:
    return drv.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == mode, max_sim_s=max_sim_s,
                    what=f"a HEARTBEAT with custom_mode {mode}").msg


def ensure_position_estimate(drv: Driver) -> Any:
    return drv.run_until(drv.position, 90.0, "LOCAL_POSITION_NED (the EKF position estimate)")


def wait_other(drv: Driver, other: Any, mtype: str, condition=None, max_sim_s: float = 3.0, what: str = "") -> Any:
    """A message on a second connection ``other`` while ``drv`` keeps lock-step time moving."""
    end = drv.t_s + max_sim_s
    while True:
        msg = other.recv_match(type=mtype, blocking=True, timeout=0.05)
        while msg is not None:
            if condition is None or condition(msg):
                return msg
            msg = other.recv_match(type=mtype, blocking=False)
        if drv.t_s >= end:
            raise AssertionError(f"no {what or mtype} on the second connection within {max_sim_s} simulated s"
                                 f"\n--- sim-bridge stderr (tail) ---\n{drv.sim.log_tail()}")
        drv.step()


# --- HEARTBEAT, streams, messages ---------------------------------------------------------------------------
def test_heartbeat_fields_on_the_ground(ground):
    drv = ground
    drv.run_for(3.0)
    hbs = [r for r in drv.find("HEARTBEAT") if r.msg.get_srcComponent() == 1]
    assert len(hbs) >= 3
    for r in hbs:
        m = r.msg
        assert (m.get_srcSystem(), m.type, m.autopilot, m.mavlink_version) == (1, 14, 3, 3), m
        assert m.base_mode & 0x51 == 0x51 and not m.base_mode & SAFETY_ARMED, m
        assert m.system_status == 3, f"on the ground, disarmed: system_status {m.system_status}, expected STANDBY 3"
    gaps = [b.t_s - a.t_s for a, b in zip(hbs, hbs[1:], strict=False)]
    assert all(0.5 <= g <= 1.5 for g in gaps[1:]), f"HEARTBEAT spacing in simulated s: {gaps}"


@pytest.fixture(scope="module")
def fresh():
    """A lock-step vehicle nobody has asked for any stream yet."""
    with SimBridge(lockstep=True, seed=4) as sim:
        yield Driver(sim, sim.connect())


def test_streams_are_off_until_requested(fresh):
    drv = fresh
    drv.run_for(4.0)
    events = {"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"}
    streamed = {r.type for r in drv.log} - events
    assert not streamed, f"sent without being asked: {sorted(streamed)}"


def test_request_data_stream_groups(fresh):
    """REQUEST_DATA_STREAM groups as ArduPilot's GCS_MAVLINK streams (POSITION, EXTRA1, EXTRA2, EXTRA3)."""
    drv = fresh
    groups = {6: {"GLOBAL_POSITION_INT"}, 10: {"ATTITUDE"}, 11: {"VFR_HUD"}, 12: {"BATTERY_STATUS"}}
    for stream_id in groups:
        drv.conn.mav.request_data_stream_send(1, 1, stream_id, 4, 1)
    drv.run_for(0.5)
    cursor = drv.mark()
    drv.run_for(5.0)
    counts = {t: len(drv.find(t, since=cursor)) for names in groups.values() for t in names}
    for t, n in counts.items():
        assert 14 <= n <= 26, f"{t}: {n} messages in 5 simulated s after REQUEST_DATA_STREAM at 4 Hz"
    for stream_id in groups:
        drv.conn.mav.request_data_stream_send(1, 1, stream_id, 0, 0)  # stop
    drv.run_for(1.0)
    cursor = drv.mark()
    drv.run_for(3.0)
    still = {t for names in groups.values() for t in names if drv.find(t, since=cursor)}
    assert not still, f"still streaming after REQUEST_DATA_STREAM start_stop=0: {still}"


def test_set_message_interval_exact_rate_and_disable(ground):
    drv = ground
    assert drv.set_interval(30, 25.0).result == MAV_RESULT_ACCEPTED
    drv.run_for(0.5)
    cursor = drv.mark()
    drv.run_for(4.0)
    stamps = [r.msg.time_boot_ms for r in drv.find("ATTITUDE", since=cursor)]
    assert 90 <= len(stamps) <= 110, f"{len(stamps)} ATTITUDE in 4 simulated s at 25 Hz"
    ack = drv.command(511, [30, -1])  # -1 disables
    assert ack.result == MAV_RESULT_ACCEPTED
    drv.run_for(0.3)
    cursor = drv.mark()
    drv.run_for(2.0)
    assert not drv.find("ATTITUDE", since=cursor), "ATTITUDE still streamed after interval -1"
    assert drv.set_interval(30, 10.0).result == MAV_RESULT_ACCEPTED


def test_timestamps_are_simulated_time(ground):
    drv = ground
    drv.run_for(1.0)
    att = drv.last("ATTITUDE")
    assert att is not None
    # lock-step: the vehicle's clock is the simulated time we advanced (plus whatever it ran before us)
    assert att.time_boot_ms / 1000 == pytest.approx(drv.t_s, abs=1.0), (att.time_boot_ms, drv.t_s)
    before = att.time_boot_ms
    drv.run_for(2.0)
    assert drv.last("ATTITUDE").time_boot_ms - before == pytest.approx(2000, abs=150)
    ack = drv.command(512, [2])  # REQUEST_MESSAGE SYSTEM_TIME
    assert ack.result == MAV_RESULT_ACCEPTED
    st = drv.wait("SYSTEM_TIME", since=0, max_sim_s=1.0).msg
    assert st.time_boot_ms / 1000 == pytest.approx(drv.t_s, abs=1.0)


def test_request_message_and_autopilot_capabilities(ground):
    drv = ground
    for command, params in ((512, [148]), (520, [1])):
        cursor = drv.mark()
        ack = drv.command(command, params)
        assert ack.result == MAV_RESULT_ACCEPTED, f"command {command} answered {ack.result}"
        av = drv.wait("AUTOPILOT_VERSION", since=cursor, max_sim_s=1.0).msg
        assert av.capabilities & 4, f"AUTOPILOT_VERSION.capabilities {av.capabilities:#x} lacks MISSION_INT (4)"
    ensure_position_estimate(drv)
    for msg_id, name in ((242, "HOME_POSITION"), (49, "GPS_GLOBAL_ORIGIN")):
        cursor = drv.mark()
        ack = drv.command(512, [msg_id])
        assert ack.result == MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE {name} answered {ack.result}"
        drv.wait(name, since=cursor, max_sim_s=1.0, what=f"{name} after REQUEST_MESSAGE")


def test_sys_status_sensor_bits(ground):
    drv = ground
    ensure_position_estimate(drv)
    drv.run_for(1.5)
    ss = drv.last("SYS_STATUS")
    assert ss is not None
    for bit, name in ((1, "gyro"), (2, "accel"), (4, "mag"), (32, "GPS"), (1 << 28, "PREARM_CHECK")):
        assert ss.onboard_control_sensors_present & bit, f"SYS_STATUS: {name} not present"
        assert ss.onboard_control_sensors_enabled & bit, f"SYS_STATUS: {name} not enabled"
    for bit, name in ((1, "gyro"), (2, "accel"), (4, "mag"), (32, "GPS")):
        assert ss.onboard_control_sensors_health & bit, f"SYS_STATUS: {name} not healthy"


MESSAGE_CHECKS = {
    # id: (name, check on the message once the position estimate exists)
    1: ("SYS_STATUS", lambda m: m.onboard_control_sensors_present & 1),
    2: ("SYSTEM_TIME", lambda m: m.time_boot_ms > 0),
    24: ("GPS_RAW_INT", lambda m: m.fix_type >= 3 and m.satellites_visible >= 8 and m.lat != 0),
    30: ("ATTITUDE", lambda m: all(math.isfinite(v) for v in (m.roll, m.pitch, m.yaw))),
    32: ("LOCAL_POSITION_NED", lambda m: abs(m.z) < 1.0),
    33: ("GLOBAL_POSITION_INT", lambda m: m.lat != 0 and abs(m.relative_alt) < 1000 and m.hdg <= 36000),
    49: ("GPS_GLOBAL_ORIGIN", lambda m: m.latitude != 0),
    74: ("VFR_HUD", lambda m: 0 <= m.heading <= 360 and math.isfinite(m.alt)),
    147: ("BATTERY_STATUS", lambda m: m.voltages[0] > 0 and 0 <= m.battery_remaining <= 100),
    168: ("WIND", lambda m: math.isfinite(m.direction) and m.speed >= 0),
    193: ("EKF_STATUS_REPORT", lambda m: m.flags & 0x01 and m.flags & 0x02 and m.flags & 0x10),  # att, vel, pos abs
    242: ("HOME_POSITION", lambda m: m.latitude != 0),
    245: ("EXTENDED_SYS_STATE", lambda m: m.landed_state == LANDED_ON_GROUND),
}


@pytest.mark.parametrize("msg_id", sorted(MESSAGE_CHECKS))
def test_every_listed_message_can_be_requested(ground, msg_id):
    drv = ground
    name, check = MESSAGE_CHECKS[msg_id]
    ensure_position_estimate(drv)
    ack = drv.set_interval(msg_id, 4.0)
    assert ack.result == MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL {name} at 4 Hz answered {ack.result}"
    cursor = drv.mark()
    drv.run_for(2.0)
    got = [r.msg for r in drv.find(name, since=cursor)]
    assert len(got) >= 6, f"{len(got)} {name} in 2 simulated s at 4 Hz"
    assert check(got[-1]), f"implausible {name}: {got[-1]}"
    cursor = drv.mark()
    drv.conn.mav.command_long_send(1, 1, 512, 0, msg_id, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE: one more at once
    drv.wait("COMMAND_ACK", lambda m: m.command == 512, since=cursor, max_sim_s=1.0)
    assert drv.find(name, since=cursor), f"REQUEST_MESSAGE {name}: no message came with the ACK's step"


def test_interval_for_a_message_the_vehicle_cannot_send_is_denied(ground):
    """GCS_MAVLINK::set_mavlink_message_id_interval: no ap_message for the id → DENIED, with a STATUSTEXT
    "No ap_message for mavlink id (N)" (ALTITUDE, 141, is one ArduPilot Copter cannot schedule)."""
    drv = ground
    cursor = drv.mark()
    ack = drv.command(511, [141, 1e5])
    assert ack.result == MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL(141) answered {ack.result}"
    drv.run_for(0.3)
    texts = [(sev, text) for _, sev, text in drv.texts(since=cursor)]
    assert (6, "No ap_message for mavlink id (141)") in texts, texts
    assert not drv.find("ALTITUDE", since=cursor)


def test_timesync_is_answered(ground):
    """GCS_MAVLINK::handle_timesync: a request (tc1 = 0) is answered with tc1 = our clock, ts1 echoed."""
    drv = ground
    cursor = drv.mark()
    drv.conn.mav.timesync_send(0, 123456789)
    reply = drv.wait("TIMESYNC", lambda m: m.ts1 == 123456789, since=cursor, max_sim_s=1.0,
                     what="TIMESYNC answering ours").msg
    assert reply.tc1 != 0
    assert reply.tc1 / 1e9 == pytest.approx(drv.t_s, abs=1.5), "TIMESYNC tc1 is not the vehicle's (simulated) clock"


def test_unknown_commands_are_unsupported(ground):
    drv = ground
    assert drv.command(31999).result == MAV_RESULT_UNSUPPORTED
    assert drv.command_int(31999, 0).result == MAV_RESULT_UNSUPPORTED


def test_messages_for_another_system_are_ignored_broadcasts_are_not(ground):
    """MAVLink routing (GCS_MAVLINK::packetReceived → routing.check_and_forward): a command for sysid 42 is
    not ours (no ACK, no effect); target_system 0 / target_component 0 are broadcasts and are handled."""
    drv = ground
    cursor = drv.mark()
    drv.conn.mav.command_long_send(42, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
    drv.conn.mav.param_set_send(42, 1, b"WPNAV_SPEED", 111.0, 9)
    drv.run_for(1.0)
    assert not drv.find("COMMAND_ACK", lambda m: m.command == 31999, since=cursor), "answered a command for sysid 42"
    assert drv.param_read("WPNAV_SPEED").param_value != pytest.approx(111.0), "applied a PARAM_SET for sysid 42"
    assert drv.command(31999, target_component=0).result == MAV_RESULT_UNSUPPORTED  # component broadcast
    cursor = drv.mark()
    drv.conn.mav.command_long_send(0, 0, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # system broadcast
    drv.wait("COMMAND_ACK", lambda m: m.command == 31999, since=cursor, max_sim_s=1.0, what="ACK of a broadcast")


def test_get_message_interval(ground):
    drv = ground
    assert drv.set_interval(30, 8.0).result == MAV_RESULT_ACCEPTED
    cursor = drv.mark()
    assert drv.command(510, [30]).result == MAV_RESULT_ACCEPTED
    mi = drv.wait("MESSAGE_INTERVAL", lambda m: m.message_id == 30, since=cursor, max_sim_s=1.0).msg
    assert mi.interval_us == pytest.approx(125000, rel=0.05)
    assert drv.set_interval(30, 10.0).result == MAV_RESULT_ACCEPTED


def test_repeated_commands_are_answered_each_time(ground):
    """Clients retry when an ACK is lost: arming an armed vehicle or disarming a disarmed one is ACCEPTED."""
    drv = ground
    assert drv.set_mode(STABILIZE).result == MAV_RESULT_ACCEPTED
    assert drv.disarm().result == MAV_RESULT_ACCEPTED  # already disarmed
    assert drv.arm(force=True).result == MAV_RESULT_ACCEPTED
    assert drv.arm(force=True).result == MAV_RESULT_ACCEPTED  # already armed
    assert drv.disarm().result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: not drv.armed(), 2.0, "disarmed")


@pytest.mark.parametrize("mission_type", [1, 2])
def test_fence_and_rally_lists_are_answered(ground, mission_type):
    """GCSs (QGC, MAVProxy) also download the fence (1) and rally points (2); ArduPilot answers an empty one
    with MISSION_COUNT 0 of that type."""
    drv = ground
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, mission_type)
    reply = drv.wait(["MISSION_COUNT", "MISSION_ACK"], since=cursor, max_sim_s=1.0,
                     what=f"an answer to MISSION_REQUEST_LIST type {mission_type}").msg
    assert reply.get_type() == "MISSION_COUNT", f"answered {reply}"
    assert (reply.count, reply.mission_type) == (0, mission_type)


# --- parameters ---------------------------------------------------------------------------------------------
def test_param_read_by_name_and_index_and_set(ground):
    drv = ground
    by_name = drv.param_read("DISARM_DELAY")
    original_speed = drv.param_read("WPNAV_SPEED").param_value
    assert by_name.param_value == pytest.approx(10.0)
    cursor = drv.mark()
    drv.conn.mav.param_request_read_send(1, 1, b"", 0)
    by_index = drv.wait("PARAM_VALUE", since=cursor, max_sim_s=1.0, what="PARAM_VALUE for index 0").msg
    assert by_index.param_index == 0 and by_index.param_count == by_name.param_count
    echo = drv.param_set("WPNAV_SPEED", 250.0)
    assert echo.param_value == pytest.approx(250.0)
    # the echo carries the parameter's own type (DISARM_DELAY is INT8), whatever type the client sent
    typed = drv.param_set("DISARM_DELAY", 10.0, param_type=9)
    assert (typed.param_type, typed.param_value) == (2, pytest.approx(10.0)), typed
    assert drv.param_read("WPNAV_SPEED").param_value == pytest.approx(250.0)
    # unknown names and NaN values are ignored as ArduPilot ignores them (no PARAM_VALUE, nothing changes)
    cursor = drv.mark()
    drv.conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    drv.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", float("nan"), 9)
    drv.run_for(1.0)
    assert not drv.find("PARAM_VALUE", lambda m: m.param_id == "NO_SUCH_PARAM", since=cursor)
    assert drv.param_read("WPNAV_SPEED").param_value == pytest.approx(250.0)
    drv.param_set("WPNAV_SPEED", original_speed)


def test_param_list_over_a_second_connection_is_complete(ground):
    drv = ground
    cursor = drv.mark()
    drv.conn.mav.param_request_list_send(1, 1)
    first = drv.wait("PARAM_VALUE", lambda m: m.param_index != 65535, since=cursor, max_sim_s=2.0).msg
    count = first.param_count
    drv.run_until(lambda: len({r.msg.param_index for r in drv.find("PARAM_VALUE", since=cursor)}) >= count,
                  20.0, f"{count} PARAM_VALUEs")
    names = {r.msg.param_id for r in drv.find("PARAM_VALUE", since=cursor)}
    for needed in ("GUID_TIMEOUT", "DISARM_DELAY", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS",
                   "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB", "PSC_POSXY_P", "ATC_RAT_RLL_P", "RTL_ALT"):
        assert needed in names, f"{needed} missing from the parameter list"


def test_cli_wind_flag_is_visible_as_sim_wind_params():
    with SimBridge(lockstep=True, seed=6, wind="5@90") as sim:
        drv = Driver(sim, sim.connect())
        # --wind is a force (N) from a heading; sim-bridge serves it as SIM_WIND_FORCE beside SITL's SIM_WIND_*
        assert drv.param_read("SIM_WIND_DIR").param_value == pytest.approx(90.0)
        assert drv.param_read("SIM_WIND_FORCE").param_value == pytest.approx(5.0)


def test_cli_home_sysid_and_params_file(tmp_path):
    parm = tmp_path / "site.parm"
    parm.write_text("# a Mission Planner style parameter file\nWPNAV_SPEED 444\nGUID_TIMEOUT,2.5\n")
    with SimBridge("--home", "47.3977419,8.5455938,488.0", "--sysid", "7", "--params", str(parm),
                   lockstep=True, seed=13) as sim:
        drv = Driver(sim, sim.connect())
        assert drv.heartbeat().get_srcSystem() == 7
        assert drv.param_read("WPNAV_SPEED").param_value == pytest.approx(444.0)
        assert drv.param_read("GUID_TIMEOUT").param_value == pytest.approx(2.5)
        assert drv.param_read("SYSID_THISMAV").param_value == 7
        assert drv.set_interval(242, 2.0).result == MAV_RESULT_ACCEPTED
        home = drv.run_until(lambda: drv.last("HOME_POSITION"), 60.0, "HOME_POSITION")
        assert (home.latitude, home.longitude) == (pytest.approx(473977419, abs=2), pytest.approx(85455938, abs=2))
        assert home.altitude == pytest.approx(488000, abs=100)
        assert drv.command(31999).result == MAV_RESULT_UNSUPPORTED  # commands to sysid 7 are answered
        cursor = drv.mark()
        drv.conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # ... and to sysid 1 are not ours
        drv.run_for(1.0)
        assert not drv.find("COMMAND_ACK", lambda m: m.command == 31999, since=cursor)


def test_real_time_without_speedup_or_lockstep():
    with SimBridge(seed=14) as sim:
        conn = sim.connect()
        assert command_long(conn, 511, [30, 1e5]).result == MAV_RESULT_ACCEPTED
        first = recv_match_deadline(conn, "ATTITUDE", 5.0)
        t0 = time.monotonic()
        wait_for(lambda: time.monotonic() - t0 > 2.0, 3.0, "2 s of wall time")  # let real time pass
        while conn.recv_match(blocking=False) is not None:
            pass
        last = recv_match_deadline(conn, "ATTITUDE", 5.0)
        wall_s = time.monotonic() - t0
        sim_s = (last.time_boot_ms - first.time_boot_ms) / 1000
        assert sim_s == pytest.approx(wall_s, abs=0.4), f"{sim_s:.2f} simulated s in {wall_s:.2f} wall s"


# --- modes and arming ---------------------------------------------------------------------------------------
def test_modes_on_the_ground_heartbeat_follows(ground):
    drv = ground
    ensure_position_estimate(drv)
    for mode in (GUIDED, LOITER, BRAKE, RTL, LAND, STABILIZE):
        ack = drv.set_mode(mode)
        assert ack.result == MAV_RESULT_ACCEPTED, f"DO_SET_MODE {mode} on the ground answered {ack.result}"
        hb = wait_mode(drv, mode)
        expected = 0x51 | (0x08 if mode in GUIDED_ENABLED_MODES else 0)
        assert hb.base_mode == expected, f"mode {mode}: base_mode {hb.base_mode:#x}, ArduPilot {expected:#x}"


def test_unknown_mode_and_auto_without_mission_fail(ground):
    drv = ground
    assert drv.set_mode(99).result == MAV_RESULT_FAILED
    # ModeAuto::init refuses without a mission (num_commands() <= 1, i.e. home only); Copter::set_mode runs
    # that check only when armed (ignore_checks = !motors->armed()), so arm first (GUIDED) and disarm after
    drv.conn.mav.mission_clear_all_send(1, 1, 0)
    drv.wait("MISSION_ACK", max_sim_s=1.0, what="MISSION_ACK of MISSION_CLEAR_ALL")
    ensure_position_estimate(drv)
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    drv.arm_when_ready()
    try:
        assert drv.set_mode(AUTO).result == MAV_RESULT_FAILED
        assert drv.mode() != AUTO
    finally:
        drv.disarm()


def test_do_set_mode_without_custom_mode_flag_is_denied(ground):
    """GCS_MAVLINK::_set_mode_common only takes custom modes: base_mode without CUSTOM_MODE_ENABLED → DENIED."""
    drv = ground
    before = drv.mode()
    ack = drv.command(176, [0, GUIDED if before != GUIDED else LOITER])
    assert ack.result == MAV_RESULT_DENIED, f"DO_SET_MODE with param1 0 answered {ack.result}"
    drv.run_for(1.2)
    assert drv.mode() == before


def test_set_mode_message_changes_mode(ground):
    drv = ground
    drv.conn.mav.set_mode_send(1, 1, GUIDED)  # base_mode CUSTOM_MODE_ENABLED, custom_mode GUIDED
    wait_mode(drv, GUIDED)
    drv.conn.mav.set_mode_send(1, 1, STABILIZE)
    wait_mode(drv, STABILIZE)


def test_arming_refused_in_modes_that_are_not_armable(ground):
    drv = ground
    ensure_position_estimate(drv)
    for mode, name in ((BRAKE, "BRAKE"), (LAND, "LAND"), (RTL, "RTL")):
        assert drv.set_mode(mode).result == MAV_RESULT_ACCEPTED
        cursor = drv.mark()
        ack = drv.arm()
        assert ack.result == MAV_RESULT_FAILED, f"arming in {name} answered {ack.result}"
        drv.run_for(0.2)
        texts = [(sev, text) for _, sev, text in drv.texts(since=cursor)]
        assert (2, f"Arm: {name} mode not armable") in texts, f"refusal texts in {name}: {texts}"
        assert not drv.armed()
    assert drv.set_mode(STABILIZE).result == MAV_RESULT_ACCEPTED


def test_force_arm_and_disarm_values(ground):
    drv = ground
    assert drv.set_mode(STABILIZE).result == MAV_RESULT_ACCEPTED
    ack = drv.arm(force=True)
    assert ack.result == MAV_RESULT_ACCEPTED, f"force arm (2989) answered {ack.result}"
    drv.run_until(drv.armed, 2.0, "HEARTBEAT showing SAFETY_ARMED")
    ack = drv.disarm(force=True)
    assert ack.result == MAV_RESULT_ACCEPTED, f"force disarm (21196) answered {ack.result}"
    drv.run_until(lambda: not drv.armed(), 2.0, "HEARTBEAT without SAFETY_ARMED")


def test_auto_disarm_after_disarm_delay(ground):
    drv = ground
    ensure_position_estimate(drv)
    assert drv.param_set("DISARM_DELAY", 3, param_type=2).param_value == pytest.approx(3)
    try:
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.arm_when_ready()
        armed_at = drv.t_s
        drv.run_until(drv.armed, 2.0, "a HEARTBEAT showing the vehicle armed")
        drv.run_until(lambda: not drv.armed(), 10.0, "auto-disarm on the ground after DISARM_DELAY 3 s")
        assert 2.5 <= drv.t_s - armed_at <= 4.5, f"disarmed {drv.t_s - armed_at:.1f} s after arming, DISARM_DELAY 3"
        assert any(text == "Disarming motors" for _, _, text in drv.texts())
    finally:
        drv.param_set("DISARM_DELAY", 10, param_type=2)


# --- take-off -----------------------------------------------------------------------------------------------
def test_takeoff_denied_and_failed_cases(flight):
    drv = flight.drv
    if drv.armed():
        pytest.fail("flight fixture must start on the ground for this test (it is the first flight test)")
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    assert drv.command(22, [0, 0, 0, 0, 0, 0, 10]).result == MAV_RESULT_FAILED, "takeoff while disarmed"
    drv.arm_when_ready()
    assert drv.command(22, [0, 0, 0, 0, 0, 0, 0]).result == MAV_RESULT_FAILED, "takeoff to 0 m (not above)"
    # COMMAND_INT NAV_TAKEOFF must be in MAV_FRAME_GLOBAL_RELATIVE_ALT (3); other frames are DENIED
    assert drv.command_int(22, MAV_FRAME_GLOBAL, z=10).result == MAV_RESULT_DENIED
    assert drv.command_int(22, MAV_FRAME_GLOBAL_RELATIVE_ALT, z=8).result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: (p := drv.position()) is not None and -p.z > 7.6, 40.0, "COMMAND_INT take-off to 8 m")
    assert drv.command(22, [0, 0, 0, 0, 0, 0, 15]).result == MAV_RESULT_FAILED, "takeoff while flying"


def test_plain_disarm_is_refused_in_flight(flight):
    """AP_Arming_Copter::disarm: a GCS disarm without the 21196 force value is refused while not landed."""
    drv = flight.drv
    flight.hover((0, 0, -10))
    ack = drv.disarm()
    assert ack.result == MAV_RESULT_FAILED, f"disarm in flight answered {ack.result}"
    drv.run_for(1.5)
    assert drv.armed() and -drv.position().z > 9


# --- GUIDED targets -----------------------------------------------------------------------------------------
def body_goal(drv: Driver, start: Any, forward_m: float, right_m: float, down_m: float = 0.0) -> tuple:
    """Where a BODY_* offset (forward, right, down) from ``start`` lands, rotated by the yaw now."""
    yaw = drv.last("ATTITUDE").yaw
    return (start.x + forward_m * math.cos(yaw) - right_m * math.sin(yaw),
            start.y + forward_m * math.sin(yaw) + right_m * math.cos(yaw), start.z + down_m)


def test_local_ned_frames_and_body_rotation(flight):
    drv = flight.drv
    flight.hover((0, 0, -10), yaw_rad=math.pi / 2)  # face east
    drv.run_until(lambda: abs(drv.last("ATTITUDE").yaw - math.pi / 2) < 0.05, 20.0, "yaw 90 deg")
    start = drv.wait_settled()
    goal = body_goal(drv, start, 5, 0)
    assert goal[1] - start.y == pytest.approx(5, abs=0.3)  # forward is east when facing east
    drv.local_target(9, MASK_POSITION, pos=(5, 0, 0))  # BODY_OFFSET_NED: 5 m forward
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), goal) < 0.4, 20.0, f"BODY_OFFSET to {goal}")
    start = drv.wait_settled()
    drv.local_target(7, MASK_POSITION, pos=(3, 0, -2))  # LOCAL_OFFSET_NED: offset in NED, not rotated
    goal = (start.x + 3, start.y, start.z - 2)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), goal) < 0.4, 20.0, f"LOCAL_OFFSET to {goal}")
    start = drv.wait_settled()
    goal = body_goal(drv, start, 0, -4)
    drv.local_target(8, MASK_POSITION, pos=(0, -4, 0))  # BODY_NED: offset from here, rotated (4 m left)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), goal) < 0.4, 20.0, f"BODY_NED to {goal}")
    pt = drv.last("POSITION_TARGET_LOCAL_NED")
    assert pt.coordinate_frame == 1 and (pt.x, pt.y) == pytest.approx(goal[:2], abs=0.3)


def test_position_targets_persist(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    drv.local_target(1, MASK_POSITION, pos=(6, -3, -9))
    drv.run_for(20.0)  # far beyond GUID_TIMEOUT: a position target does not expire
    p = drv.wait_settled()
    assert math.dist((p.x, p.y, p.z), (6, -3, -9)) < 0.3


def test_velocity_target_with_yaw_rate(flight):
    drv = flight.drv
    flight.hover((0, 0, -10), yaw_rad=0.0)
    drv.run_until(lambda: abs(drv.last("ATTITUDE").yaw) < 0.05, 20.0, "yaw 0")
    mask = MASK_VELOCITY & ~0x0800  # velocity + yaw rate (yaw still ignored)
    yaw0 = drv.last("ATTITUDE").yaw
    for _ in range(10):  # stream it at 5 Hz for 2 s, as a companion does
        drv.local_target(1, mask, vel=(0, 0, 0), yaw_rate=0.3)
        drv.run_for(0.2)
    turned = math.remainder(drv.last("ATTITUDE").yaw - yaw0, math.tau)
    assert 0.3 <= turned <= 0.75, f"yaw turned {turned:.2f} rad in 2 s at a commanded 0.3 rad/s"
    drv.wait_settled(max_sim_s=10.0)


def test_velocity_target_times_out_after_guid_timeout_param(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    assert drv.param_set("GUID_TIMEOUT", 1.5).param_value == pytest.approx(1.5)
    try:
        drv.local_target(1, MASK_VELOCITY, vel=(0, 1.5, 0))
        sent = drv.t_s
        drv.run_until(lambda: (pt := drv.last("POSITION_TARGET_LOCAL_NED")) is not None and pt.vy > 1.4, 1.0,
                      "velocity target 1.5 m/s east reported")
        drv.run_until(lambda: abs(drv.last("POSITION_TARGET_LOCAL_NED").vy) < 1e-3, 5.0, "velocity target expiring")
        assert 1.2 <= drv.t_s - sent <= 2.1, f"velocity target expired after {drv.t_s - sent:.2f} s, GUID_TIMEOUT 1.5"
        stop = drv.wait_settled(max_sim_s=10.0)
        drv.run_for(5.0)
        assert horizontal_distance_m(drv.position(), (stop.x, stop.y)) < 0.5, "drifted after braking"
    finally:
        drv.param_set("GUID_TIMEOUT", 3.0)


@pytest.mark.parametrize(
    ("mask", "kwargs", "what"),
    [
        (MASK_POS_VEL, {"pos": (8, 4, -10), "vel": (0, 0, 0)}, "position + velocity"),
        (0x0C00, {"pos": (8, 4, -10), "vel": (0, 0, 0), "acc": (0, 0, 0)}, "position + velocity + acceleration"),
    ],
)
def test_accepted_position_masks_reach_the_target(flight, mask, kwargs, what):
    drv = flight.drv
    flight.hover((0, 0, -10))
    drv.local_target(1, mask, **kwargs)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (8, 4, -10)) < 0.5, 30.0, f"{what} target")


def test_acceleration_target_accelerates_then_times_out(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    cursor = drv.mark()
    drv.local_target(1, MASK_ACCEL, acc=(1.0, 0, 0))
    drv.run_for(2.9)  # within GUID_TIMEOUT (3 s)
    vx = [r.msg.vx for r in drv.find("LOCAL_POSITION_NED", since=cursor)]
    assert max(vx) > 1.0, f"acceleration target 1 m/s² north for 2.9 s: peak vx only {max(vx):.2f} m/s"
    drv.run_for(3.0)  # GUID_TIMEOUT passes: the vehicle brakes
    drv.wait_settled(max_sim_s=15.0)


@pytest.mark.parametrize(
    ("frame", "mask", "kwargs", "what"),
    [
        (2, MASK_POSITION, {"pos": (0, 0, -10)}, "unsupported frame MAV_FRAME_MISSION"),
        (0, MASK_POSITION, {"pos": (0, 0, -10)}, "unsupported frame MAV_FRAME_GLOBAL"),
        (1, 0x0FFF, {}, "mask ignoring everything"),
        (1, MASK_VELOCITY, {"vel": (float("nan"), 0, 0)}, "NaN velocity"),
        (1, MASK_VELOCITY, {"vel": (2000.0, 0, 0)}, "absurd velocity (> 1000 m/s)"),
        (1, MASK_ACCEL | 0x0200, {"acc": (1, 0, 0)}, "force bit with acceleration used"),
    ],
)
def test_invalid_target_stops_the_vehicle(flight, frame, mask, kwargs, what):
    drv = flight.drv
    flight.hover((0, 0, -10))
    drv.local_target(1, MASK_VELOCITY, vel=(2, 0, 0))
    drv.run_until(lambda: drv.position().vx > 1.5, 5.0, "moving north at 2 m/s")
    drv.local_target(frame, mask, **kwargs)
    bad_at = drv.t_s
    drv.run_until(lambda: speed_mps(drv.position()) < 0.3, 5.0, f"stopping after a target with {what}")
    assert drv.t_s - bad_at < 2.6, f"took {drv.t_s - bad_at:.1f} s to stop: ArduPilot stops at once (not GUID_TIMEOUT)"
    stop = drv.wait_settled()
    drv.run_for(3.0)
    assert horizontal_distance_m(drv.position(), (stop.x, stop.y)) < 0.5, "did not hold position after stopping"


def test_telemetry_units_agree_across_messages(flight):
    """GLOBAL_POSITION_INT (mm, cm/s, cdeg), VFR_HUD (m AMSL, m/s, deg), ATTITUDE (rad) and
    LOCAL_POSITION_NED (m, m/s) describe the same moving vehicle consistently."""
    drv = flight.drv
    flight.hover((0, 0, -10))
    assert drv.set_interval(74, 10.0).result == MAV_RESULT_ACCEPTED  # VFR_HUD
    home = flight.home()
    drv.local_target(1, MASK_VELOCITY, vel=(1.2, 0.9, -0.4))
    drv.run_for(2.0)
    lpn, gpi = drv.last("LOCAL_POSITION_NED"), drv.last("GLOBAL_POSITION_INT")
    hud, att = drv.last("VFR_HUD"), drv.last("ATTITUDE")
    try:
        assert abs(lpn.time_boot_ms - gpi.time_boot_ms) <= 100
        assert (gpi.vx / 100, gpi.vy / 100, gpi.vz / 100) == pytest.approx((lpn.vx, lpn.vy, lpn.vz), abs=0.15)
        assert gpi.relative_alt / 1000 == pytest.approx(home.z - lpn.z, abs=0.3), "relative_alt: mm above home"
        assert gpi.alt / 1000 == pytest.approx(home.altitude / 1000 - (lpn.z - home.z), abs=0.3)
        north_m = (gpi.lat - home.latitude) * 1e-7 * M_PER_DEG_LAT
        assert north_m == pytest.approx(lpn.x - home.x, abs=0.3)
        assert hud.alt == pytest.approx(gpi.alt / 1000, abs=0.3), "VFR_HUD.alt is AMSL metres in Copter 4.x"
        assert hud.groundspeed == pytest.approx(math.hypot(lpn.vx, lpn.vy), abs=0.15)
        assert hud.climb == pytest.approx(-lpn.vz, abs=0.15)
        yaw_deg = math.degrees(att.yaw) % 360
        assert min(abs(gpi.hdg / 100 - yaw_deg), 360 - abs(gpi.hdg / 100 - yaw_deg)) < 2.0
        assert min(abs(hud.heading - yaw_deg), 360 - abs(hud.heading - yaw_deg)) < 2.0
    finally:
        drv.wait_settled(max_sim_s=15.0)


def test_targets_are_ignored_outside_guided(flight):
    drv = flight.drv
    here = flight.hover((0, 0, -10))
    with drv.throttle_held_mid():  # LOITER follows the throttle stick: held mid, it holds altitude
        assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
        drv.local_target(1, MASK_POSITION, pos=(30, 30, -20))
        drv.local_target(1, MASK_VELOCITY, vel=(3, 0, 0))
        drv.run_for(5.0)
        p = drv.position()
        assert math.dist((p.x, p.y, p.z), (here.x, here.y, here.z)) < 0.5, "moved on a target sent in LOITER"
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED


def test_global_int_targets_relative_and_amsl_altitudes(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    home = flight.home()
    lat = home.latitude + int(10 / M_PER_DEG_LAT * 1e7)
    drv.global_target(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MASK_POSITION, lat, home.longitude, 12.0)
    hx, hy, hz = home.x, home.y, home.z  # home in the local frame (it moves to where the vehicle last armed)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (hx + 10, hy, hz - 12)) < 0.5, 30.0,
                  "frame 6 target 10 m north at 12 m above home")
    drv.global_target(MAV_FRAME_GLOBAL_INT, MASK_POSITION, home.latitude, home.longitude, home.altitude / 1000 + 8)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (hx, hy, hz - 8)) < 0.5, 30.0,
                  "frame 5 target over home at AMSL home + 8 m")
    drv.global_target(MAV_FRAME_GLOBAL_RELATIVE_ALT, MASK_POSITION, lat, home.longitude, 9.0)  # frame 3 = 6
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (hx + 10, hy, hz - 9)) < 0.5, 30.0,
                  "frame 3 target 10 m north at 9 m above home")
    drv.global_target(MAV_FRAME_GLOBAL, MASK_POSITION, home.latitude, home.longitude, home.altitude / 1000 + 11)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (hx, hy, hz - 11)) < 0.5, 30.0,
                  "frame 0 target over home at AMSL home + 11 m")


def test_do_reposition_flies_there_and_bad_coordinates_are_denied(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    home = flight.home()
    lat = home.latitude + int(-8 / M_PER_DEG_LAT * 1e7)
    ack = drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=[-1, 1, 0, float("nan")], x=lat,
                          y=home.longitude, z=10.0)
    assert ack.result == MAV_RESULT_ACCEPTED, f"DO_REPOSITION answered {ack.result}"
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (home.x - 8, home.y, home.z - 10)) < 0.5,
                  30.0, "DO_REPOSITION 8 m south of home, 10 m up")
    bad = drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=[-1, 1, 0, float("nan")], x=int(95e7),
                          y=home.longitude, z=10.0)
    assert bad.result == MAV_RESULT_DENIED, f"DO_REPOSITION to latitude 95 deg answered {bad.result}"
    # outside GUIDED it needs MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (param2 bit 0), which switches to GUIDED
    assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
    no_flag = drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=[-1, 0, 0, float("nan")], x=home.latitude,
                              y=home.longitude, z=10.0)
    assert no_flag.result == MAV_RESULT_DENIED, f"DO_REPOSITION in LOITER without the flag answered {no_flag.result}"
    assert drv.mode() == LOITER
    flagged = drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=[-1, 1, 0, float("nan")], x=home.latitude,
                              y=home.longitude, z=10.0)
    assert flagged.result == MAV_RESULT_ACCEPTED
    wait_mode(drv, GUIDED)
    drv.run_until(lambda: math.dist(((p := drv.position()).x, p.y, p.z), (home.x, home.y, home.z - 10)) < 0.5,
                  30.0, "DO_REPOSITION from LOITER back over home")


# --- modes in flight ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", [BRAKE, LOITER])
def test_brake_and_loiter_hold_position(flight, mode):
    """BRAKE holds without sticks; LOITER holds with the throttle held mid-stick (it follows the stick: with
    SITL's idle throttle it sinks, tests/faults/test_end_action.py)."""
    drv = flight.drv
    flight.hover((0, 0, -10))
    with drv.throttle_held_mid() if mode == LOITER else contextlib.nullcontext():
        drv.local_target(1, MASK_VELOCITY, vel=(2, 0, 0))
        drv.run_until(lambda: drv.position().vx > 1.5, 5.0, "moving north at 2 m/s")
        assert drv.set_mode(mode).result == MAV_RESULT_ACCEPTED
        hb = wait_mode(drv, mode)
        assert hb.base_mode == 0xD9
        stop = drv.wait_settled(max_sim_s=10.0)
        drv.run_for(6.0)  # longer than GUID_TIMEOUT: the hold is the mode's, not the old target's
        p = drv.position()
        assert math.dist((p.x, p.y, p.z), (stop.x, stop.y, stop.z)) < 0.5, f"{mode} drifted from its hold point"
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED


def test_rtl_climbs_returns_and_lands(flight):
    drv = flight.drv
    flight.hover((15, 5, -8))
    rtl_alt_m = drv.param_read("RTL_ALT").param_value / 100
    assert drv.set_mode(RTL).result == MAV_RESULT_ACCEPTED
    assert wait_mode(drv, RTL).base_mode == 0xD9
    max_alt = [0.0]

    def landed_and_disarmed() -> bool:
        max_alt[0] = max(max_alt[0], -drv.position().z)
        return not drv.armed()

    drv.run_until(landed_and_disarmed, 120.0, "RTL: return, land and disarm")
    p = drv.position()
    assert max_alt[0] >= rtl_alt_m - 0.5, f"RTL climbed only to {max_alt[0]:.1f} m (RTL_ALT {rtl_alt_m:.1f} m)"
    home = flight.home()
    miss_m = horizontal_distance_m(p, (home.x, home.y))
    assert miss_m < 1.0, f"RTL landed {miss_m:.1f} m from home"
    drv.run_for(1.5)
    assert drv.heartbeat().system_status == 3 and drv.landed_state() == LANDED_ON_GROUND


def test_nav_land_command_descends_and_disarms_on_touchdown(flight):
    drv = flight.drv
    flight.hover((3, 3, -6))
    ack = drv.command(21, [0, 0, 0, float("nan"), 0, 0, 0])
    assert ack.result == MAV_RESULT_ACCEPTED
    assert wait_mode(drv, LAND).base_mode == 0xD1
    drv.run_until(lambda: not drv.armed(), 60.0, "LAND: touchdown and disarm")
    assert horizontal_distance_m(drv.position(), (3, 3)) < 1.0, "LAND drifted sideways"
    assert -drv.position().z < 0.3


def test_home_is_reset_where_the_vehicle_arms(flight):
    """Copter sets home at arming: after landing away from home and arming there, HOME_POSITION moves."""
    drv = flight.drv
    flight.hover((0, 0, -10))  # airborne, wherever home is now; then land away from it
    home = flight.home()
    flight.hover((home.x + 4, home.y - 3, home.z - 5))
    assert drv.set_mode(LAND).result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: not drv.armed(), 60.0, "LAND: touchdown and disarm")
    landed = drv.position()
    assert horizontal_distance_m(landed, (flight.home().x, flight.home().y)) > 2.0, "landed too close to home"
    flight.hover((landed.x, landed.y, -8))
    drv.run_for(1.5)
    home = flight.home()
    assert horizontal_distance_m(landed, (home.x, home.y)) < 0.3, (
        f"HOME_POSITION ({home.x:.2f}, {home.y:.2f}) not where the vehicle armed ({landed.x:.2f}, {landed.y:.2f})")


def test_auto_flies_the_stored_mission(flight):
    drv = flight.drv
    flight.hover((0, 0, -10))
    home = flight.home()  # home moves to wherever the vehicle last armed; waypoints are relative to it

    def at(north_m: float, east_m: float) -> tuple[int, int]:
        return (home.latitude + int(north_m / M_PER_DEG_LAT * 1e7),
                home.longitude + int(east_m / (M_PER_DEG_LAT * math.cos(math.radians(home.latitude / 1e7))) * 1e7))

    wps = [(10, 0), (10, 10), (0, 10)]
    items = [(0, 0, 16, home.latitude, home.longitude, 0.0)]
    items += [(i + 1, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, *at(n, e), 10.0) for i, (n, e) in enumerate(wps)]
    ack = upload_positions(drv, items)
    assert ack.type == MAV_MISSION_ACCEPTED
    assert drv.set_mode(AUTO).result == MAV_RESULT_ACCEPTED
    local_wps = [(home.x + n, home.y + e) for n, e in wps]
    radii = [2.0, 2.0, 1.0]  # WPNAV_RADIUS (2 m) lets AUTO round the corners; the last one is reached
    visited = []

    def progress() -> bool:
        p = drv.position()
        nxt = len(visited)
        if nxt < len(wps) and horizontal_distance_m(p, local_wps[nxt]) < radii[nxt]:
            visited.append(drv.t_s)
        return len(visited) == len(wps)

    drv.run_until(progress, 90.0, f"AUTO visiting {local_wps} in order (visited {visited})")
    assert drv.mode() == AUTO
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED


# --- mission protocol details -------------------------------------------------------------------------------
def test_mission_upload_rerequests_then_cancels_on_silence(ground):
    drv = ground
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 3, 0)
    first = drv.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT"], since=cursor, max_sim_s=1.0).msg
    assert first.get_type() == "MISSION_REQUEST" and first.seq == 0
    drv.run_for(2.5)  # no answer: ArduPilot re-asks every second
    again = drv.find(["MISSION_REQUEST"], lambda m: m.seq == 0, since=cursor)
    assert len(again) >= 2, f"{len(again)} MISSION_REQUEST seq 0 in 2.5 s of silence (ArduPilot re-asks after 1 s)"
    ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=8.0, what="upload cancelled after 8 s of silence").msg
    assert ack.type == MAV_MISSION_OPERATION_CANCELLED, f"MISSION_ACK type {ack.type} on upload timeout"


def test_mission_item_out_of_sequence_is_refused_and_the_upload_goes_on(ground):
    """MissionItemProtocol::handle_mission_item: an item that is not the requested seq is answered with
    MISSION_ACK INVALID_SEQUENCE (13) and ignored; the transfer continues and can still complete."""
    drv = ground
    ensure_position_estimate(drv)
    home = drv.last("HOME_POSITION")
    items = [(0, 0, home.latitude, home.longitude, 0.0)] + [
        (i, 3, home.latitude + 900 * i, home.longitude, 10.0) for i in (1, 2)]
    cursor = start = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 3, 0)
    sent_wrong = False
    while True:
        r = drv.wait(["MISSION_REQUEST", "MISSION_ACK"], since=cursor, max_sim_s=3.0)
        cursor = drv.log.index(r) + 1
        if r.type == "MISSION_ACK":
            if r.msg.type == 13 and sent_wrong:
                continue  # the refusal of the out-of-sequence item; the vehicle asks again
            break
        seq = r.msg.seq
        if seq == 1 and not sent_wrong:
            seq, sent_wrong = 2, True  # answer the request for 1 with item 2
        _, frame, lat, lon, alt = items[seq]
        drv.conn.mav.mission_item_int_send(1, 1, seq, frame, 16, 0, 1, 0, 0, 0, 0, lat, lon, alt, 0)
    acks = [x.msg.type for x in drv.find("MISSION_ACK", since=start)]
    assert 13 in acks, f"no INVALID_SEQUENCE for the out-of-sequence item (MISSION_ACKs {acks})"
    assert r.msg.type == MAV_MISSION_ACCEPTED, f"upload ended with MISSION_ACK {r.msg.type}"
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, 0)
    assert drv.wait("MISSION_COUNT", since=cursor, max_sim_s=1.0).msg.count == 3
    drv.conn.mav.mission_request_int_send(1, 1, 2, 0)
    item = drv.wait("MISSION_ITEM_INT", lambda m: m.seq == 2, since=cursor, max_sim_s=1.0).msg
    assert item.x == items[2][2]
    drv.conn.mav.mission_ack_send(1, 1, 0, 0)


def test_second_client_upload_is_denied_and_count_zero_clears(flight):
    drv = flight.drv
    sim = flight.sim
    other = sim.connect(1, source_system=254, source_component=190)
    try:
        cursor = drv.mark()
        drv.conn.mav.mission_count_send(1, 1, 2, 0)
        drv.wait("MISSION_REQUEST", since=cursor, max_sim_s=1.0)
        other.mav.mission_count_send(1, 1, 2, 0)
        ack = wait_other(drv, other, "MISSION_ACK", what="MISSION_ACK for the second client's upload")
        assert ack.type == MAV_MISSION_DENIED, f"concurrent upload from a second client answered {ack.type}"
        home = flight.home()
        for seq in range(2):
            drv.conn.mav.mission_item_int_send(1, 1, seq, 0, 16, 0, 1, 0, 0, 0, 0, home.latitude, home.longitude,
                                               10.0, 0)
            drv.pump(0.1)
        drv.wait("MISSION_ACK", since=cursor, max_sim_s=2.0)
        cursor = drv.mark()
        drv.conn.mav.mission_count_send(1, 1, 0, 0)
        assert drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg.type == MAV_MISSION_ACCEPTED
        cursor = drv.mark()
        drv.conn.mav.mission_request_list_send(1, 1, 0)
        count = drv.wait("MISSION_COUNT", since=cursor, max_sim_s=1.0).msg
        assert count.count <= 1, f"after MISSION_COUNT 0 the vehicle still holds {count.count} items"
    finally:
        other.close()


def test_mission_item_float_upload_and_set_current(ground):
    drv = ground
    ensure_position_estimate(drv)
    home = drv.last("HOME_POSITION")
    assert home is not None
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 3, 0)
    while True:
        r = drv.wait(["MISSION_REQUEST", "MISSION_ACK"], since=cursor, max_sim_s=3.0)
        cursor = drv.log.index(r) + 1
        if r.type == "MISSION_ACK":
            assert r.msg.type == MAV_MISSION_ACCEPTED
            break
        # MISSION_ITEM (float lat/lon in degrees), as older GCSs send
        drv.conn.mav.mission_item_send(1, 1, r.msg.seq, 0 if r.msg.seq == 0 else 3, 16, 0, 1, 0, 0, 0, 0,
                                       home.latitude / 1e7 + 1e-4 * r.msg.seq, home.longitude / 1e7, 10.0, 0)
    assert drv.command(224, [2]).result == MAV_RESULT_ACCEPTED, "DO_SET_MISSION_CURRENT 2"
    assert drv.command(224, [7]).result == MAV_RESULT_FAILED, "DO_SET_MISSION_CURRENT beyond the mission"
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, 0)
    assert drv.wait("MISSION_COUNT", since=cursor, max_sim_s=1.0).msg.count == 3
    drv.conn.mav.mission_request_int_send(1, 1, 1, 0)
    item = drv.wait("MISSION_ITEM_INT", lambda m: m.seq == 1, since=cursor, max_sim_s=1.0).msg
    # float32 degrees carry ~4e-6 deg (40 in 1e-7 units) at 35 deg latitude
    assert item.x == pytest.approx(home.latitude + 1000, abs=40) and item.frame == 3
    drv.conn.mav.mission_request_send(1, 1, 2, 0)  # the float request, as older GCSs ask: MISSION_ITEM back
    flt = drv.wait("MISSION_ITEM", lambda m: m.seq == 2, since=cursor, max_sim_s=1.0,
                   what="MISSION_ITEM answering MISSION_REQUEST").msg
    assert flt.x == pytest.approx(home.latitude / 1e7 + 2e-4, abs=1e-5) and flt.frame == 3
    drv.conn.mav.mission_ack_send(1, 1, 0, 0)


# --- GCS failsafe -------------------------------------------------------------------------------------------
def companion_link(sim: SimBridge, endpoint: int) -> tuple[Any, Callable[[], None]]:
    """A companion computer's connection (sysid 1, compid 191, type ONBOARD_CONTROLLER) and its heartbeat."""
    companion = sim.connect(endpoint, source_system=1, source_component=191, mav_type=18)
    mav = mavlink()

    def heartbeat() -> None:
        companion.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        while companion.recv_match(blocking=False) is not None:  # keep its socket drained
            pass

    return companion, heartbeat


def test_gcs_failsafe_watches_only_sysid_mygcs(flight):
    """FS_GCS_ENABLE 1 (RTL): SYSID_MYGCS (255) heartbeats stop, a companion's continue → RTL after ~5 s."""
    drv = flight.drv
    flight.hover((0, 0, -10))
    companion, companion_heartbeat = companion_link(flight.sim, 1)
    try:
        assert drv.param_read("SYSID_MYGCS").param_value == 255
        drv.param_set("FS_GCS_TIMEOUT", 5.0)
        drv.param_set("FS_GCS_ENABLE", 1, param_type=2)
        for _ in range(4):
            companion_heartbeat()
            drv.run_for(0.5)  # our own GCS heartbeats still go out here
        drv.gcs_heartbeat = False
        last_gcs_hb = drv.last_heartbeat_s
        while drv.mode() != RTL and drv.t_s - last_gcs_hb < 9.0:  # the GCS goes silent; the companion does not
            companion_heartbeat()
            drv.run_for(0.25)
        assert drv.mode() == RTL, "no GCS failsafe 9 s after the last SYSID_MYGCS heartbeat (FS_GCS_TIMEOUT 5 s)"
        assert 4.5 <= drv.t_s - last_gcs_hb <= 6.5, f"failsafe after {drv.t_s - last_gcs_hb:.1f} s, expected ~5 s"
        drv.run_for(1.2)
        assert drv.heartbeat().system_status == 5, "HEARTBEAT not CRITICAL during the GCS failsafe"
    finally:
        drv.gcs_heartbeat = True
        drv.send_heartbeat()
        drv.param_set("FS_GCS_ENABLE", 0, param_type=2)
        companion.close()
    drv.run_for(1.5)
    assert drv.heartbeat().system_status != 5, "still CRITICAL after GCS heartbeats resumed"


def test_gcs_failsafe_needs_sysid_mygcs_to_have_been_seen():
    """Copter::failsafe_gcs_check returns while no HEARTBEAT from SYSID_MYGCS was ever received."""
    with SimBridge(listen=["tcp", "udpin"], lockstep=True, seed=9) as sim:
        drv = Driver(sim, sim.connect(0, source_system=250))  # a GCS that is not SYSID_MYGCS (255)
        companion, companion_heartbeat = companion_link(sim, 1)
        try:
            drv.request_standard_streams()
            drv.param_set("FS_GCS_ENABLE", 1, param_type=2)
            assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
            drv.arm_when_ready()
            drv.takeoff(5.0)
            for _ in range(20):
                companion_heartbeat()
                drv.run_for(0.5)
            assert drv.mode() == GUIDED, "GCS failsafe triggered although sysid 255 (SYSID_MYGCS) was never seen"
            assert drv.heartbeat().system_status == 4
        finally:
            companion.close()


# --- wind ---------------------------------------------------------------------------------------------------
def mean_attitude(drv: Driver, sim_s: float) -> tuple[float, float]:
    cursor = drv.mark()
    drv.run_for(sim_s)
    atts = [r.msg for r in drv.find("ATTITUDE", since=cursor)]
    return sum(a.roll for a in atts) / len(atts), sum(a.pitch for a in atts) / len(atts)


def test_sim_wind_params_change_wind_mid_flight(flight):
    drv = flight.drv
    flight.hover((0, 0, -10), yaw_rad=0.0)
    calm_roll, calm_pitch = mean_attitude(drv, 3.0)
    try:
        drv.param_set("SIM_WIND_DIR", 0.0)  # wind FROM the north pushes south: lean north (nose down)
        drv.param_set("SIM_WIND_SPD", 8.0)
        drv.run_for(6.0)
        _, pitch_n = mean_attitude(drv, 3.0)
        assert pitch_n < calm_pitch - 0.01, f"no lean into a north wind: pitch {pitch_n:.3f} vs calm {calm_pitch:.3f}"
        drv.param_set("SIM_WIND_DIR", 90.0)  # from the east: lean east (roll right)
        drv.run_for(6.0)
        roll_e, _ = mean_attitude(drv, 3.0)
        assert roll_e > calm_roll + 0.01, f"no lean into an east wind: roll {roll_e:.3f} vs calm {calm_roll:.3f}"
        p = drv.position()
        assert horizontal_distance_m(p, (0, 0)) < 1.5, "the position controller did not hold against the wind"
    finally:
        drv.param_set("SIM_WIND_SPD", 0.0)


# --- transports ---------------------------------------------------------------------------------------------
def test_multiple_listen_endpoints_see_the_same_vehicle():
    with SimBridge(listen=["tcp", "udpin", "udpout"], speedup=5, seed=7) as sim:
        conns = [sim.connect(i, source_system=250 + i) for i in range(3)]
        ack = command_long(conns[0], 176, [1, GUIDED])
        assert ack.result == MAV_RESULT_ACCEPTED
        for i, conn in enumerate(conns[1:], start=1):
            hb = recv_match_deadline(conn, "HEARTBEAT", 5.0, condition=lambda m: m.custom_mode == GUIDED)
            assert hb.get_srcSystem() == 1, f"endpoint {sim.endpoints[i]}"
        # a parameter set through one endpoint is what the others read
        conns[2].mav.param_set_send(1, 1, b"WPNAV_SPEED", 222.0, 9)
        recv_match_deadline(conns[2], "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "WPNAV_SPEED")
        for conn in conns[:2]:
            conn.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
            pv = recv_match_deadline(conn, "PARAM_VALUE", 5.0,
                                     condition=lambda m: m.param_id == "WPNAV_SPEED" and m.param_index == 65535)
            assert pv.param_value == pytest.approx(222.0)
        # the vehicle clock is one clock: every endpoint reports the same simulated time
        stamps = []
        for conn in conns:
            command_long(conn, 512, [2])  # REQUEST_MESSAGE SYSTEM_TIME
            stamps.append(recv_match_deadline(conn, "SYSTEM_TIME", 5.0).time_boot_ms)
        assert max(stamps) - min(stamps) < 5000, f"endpoints disagree on time_boot_ms: {stamps}"


@pytest.mark.parametrize("how", ["graceful", "reset"])
def test_tcp_server_accepts_reconnecting_clients(how):
    """A GCS that closes its socket, or crashes (RST while telemetry is in flight), can connect again at once."""
    with SimBridge(speedup=5) as sim:
        # whether sim-bridge notices a reset while reading or while sending depends on timing, so crash often
        for attempt in range(4 if how == "graceful" else 10):
            conn = sim.connect(source_system=255)
            conn.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
            pv = recv_match_deadline(conn, "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "GUID_TIMEOUT")
            assert pv.param_value == pytest.approx(3.0), f"connection {attempt}"
            if how == "reset":
                for msg_id in (30, 32, 33, 24):  # ATTITUDE, positions, GPS at 50 Hz simulated each
                    assert command_long(conn, 511, [msg_id, 2e4]).result == MAV_RESULT_ACCEPTED
                recv_match_deadline(conn, "ATTITUDE", 5.0)
                time.sleep(0.2)  # unread telemetry piles up in our receive buffer ...
                conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # ... RST
            conn.close()
        assert sim.alive()
        assert "Traceback" not in sim.log_text(), sim.log_tail()


def test_sigint_stops_cleanly_and_events_are_logged():
    sim = SimBridge(speedup=5, seed=12)
    sim.start()
    try:
        conn = sim.connect()
        assert command_long(conn, 176, [1, GUIDED]).result == MAV_RESULT_ACCEPTED
        wait_for(lambda: "GUIDED" in sim.log_text().split("ready", 1)[1], 5.0, "a log line about the mode change")
        sim.proc.send_signal(signal.SIGINT)
        code = sim.proc.wait(timeout=10)
        assert code == 0, f"exit code {code} after SIGINT\n{sim.log_tail()}"
        lines = [ln for ln in sim.log_text().splitlines() if ln.strip()]
        assert "Traceback" not in sim.log_text(), sim.log_tail()
        assert len(lines) < 200, f"{len(lines)} log lines for a few seconds: not one line per notable event"
    finally:
        sim.stop()


# --- bad input ----------------------------------------------------------------------------------------------
def frame_bytes(msg: Any) -> bytes:
    mav = mavlink().MAVLink(None, srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    return msg.pack(mav)


def unknown_id_frame(msg_id: int = 50000, payload: bytes = b"\x01\x02\x03\x04") -> bytes:
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 7, 255, 190, msg_id & 0xFFFF, msg_id >> 16)
    crc = mavlink().x25crc(header[1:] + payload)
    return header + payload + struct.pack("<H", crc.crc)


POISON_VALUE = 123.0  # what a corrupted PARAM_SET would write into WPNAV_SPEED if it were acted on


def bad_datagrams(kind: str) -> list[bytes]:
    mav = mavlink()
    good = frame_bytes(mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", POISON_VALUE, 9))
    if kind == "garbage":
        return [bytes((i * 37 + 11) % 256 for i in range(n)) for n in (1, 7, 64, 280, 1400)]
    if kind == "truncated":
        return [good[:n] for n in range(1, len(good))]
    if kind == "wrong_crc":
        return [good[:-1] + bytes([good[-1] ^ 0xFF]), good[:-2] + b"\x00\x00"]
    if kind == "unknown_id":
        return [unknown_id_frame(50000), unknown_id_frame(0xFFFFFF), unknown_id_frame(12345, b"")]
    raise ValueError(kind)


@pytest.fixture(scope="module")
def rugged():
    with SimBridge(listen=["tcp", "udpin"], speedup=5, seed=8) as sim:
        yield sim


def still_answers(sim: SimBridge, conn: Any) -> None:
    conn.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    recv_match_deadline(conn, "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "GUID_TIMEOUT")
    assert sim.alive()


@pytest.mark.parametrize("kind", ["garbage", "truncated", "wrong_crc", "unknown_id"])
def test_bad_datagrams_are_survived(rugged, kind):
    sim = rugged
    conn = sim.connect(0)
    host, port = sim.endpoints[1].split(":")[1:]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        for data in bad_datagrams(kind):
            udp.sendto(data, (host, int(port)))
    raw_tcp = socket.create_connection(("127.0.0.1", int(sim.endpoints[0].split(":")[2])), timeout=5)
    try:
        for data in bad_datagrams(kind):
            raw_tcp.sendall(data)
    finally:
        raw_tcp.close()
    still_answers(sim, conn)
    # no corrupted or partial copy of the PARAM_SET was acted on
    before = read_param(conn, "WPNAV_SPEED")
    assert before != pytest.approx(POISON_VALUE), f"a {kind} PARAM_SET frame was accepted as valid"
    # control: the same path with the intact frame does set it (so the check above can fail)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.sendto(frame_bytes(mavlink().MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", POISON_VALUE, 9)),
                   (host, int(port)))
    wait_for(lambda: read_param(conn, "WPNAV_SPEED") == pytest.approx(POISON_VALUE), 5.0,
             "the intact PARAM_SET datagram to take effect")
    conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", before, 9)
    wait_for(lambda: read_param(conn, "WPNAV_SPEED") == pytest.approx(before), 5.0, "WPNAV_SPEED restored")
    conn.close()


def read_param(conn: Any, name: str) -> float:
    conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    return recv_match_deadline(conn, "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == name).param_value


def test_flood_keeps_vehicle_answering_and_physics_running(rugged):
    sim = rugged
    conn = sim.connect(0)
    conn.mav.command_long_send(1, 1, 511, 0, 30, 1e5, 0, 0, 0, 0, 0)  # ATTITUDE at 10 Hz simulated
    recv_match_deadline(conn, "COMMAND_ACK", 5.0, condition=lambda m: m.command == 511)
    t0_boot = recv_match_deadline(conn, "ATTITUDE", 5.0).time_boot_ms
    t0_wall = time.monotonic()
    host, port = sim.endpoints[1].split(":")[1:]
    mav = mavlink()
    hb = frame_bytes(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    junk = bytes(range(256))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        flood_until = time.monotonic() + 2.0
        sent = 0
        while time.monotonic() < flood_until:
            for _ in range(200):
                udp.sendto(hb if sent % 2 else junk, (host, int(port)))
                sent += 1
            while conn.recv_match(blocking=False) is not None:  # keep our own link drained
                pass
    att = recv_match_deadline(conn, "ATTITUDE", 5.0)
    wall = time.monotonic() - t0_wall
    sim_advance_s = (att.time_boot_ms - t0_boot) / 1000
    assert sent > 2000
    assert sim_advance_s > 0.5 * 5 * wall, (
        f"physics stalled under a flood of {sent} datagrams: {sim_advance_s:.1f} simulated s in {wall:.1f} wall s "
        "at --speedup 5")
    still_answers(sim, conn)
    conn.close()
