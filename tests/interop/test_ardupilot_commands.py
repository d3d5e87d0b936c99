"""Command and telemetry details where sim-bridge must answer as ArduPilot Copter 4.6's source does.

Each test names the ArduPilot function it mirrors (ArduCopter/GCS_MAVLink_Copter.cpp,
libraries/GCS_MAVLink/GCS_Common.cpp, MissionItemProtocol_Waypoints.cpp, AP_Common/Location.cpp). pymavlink
is the client over real loopback sockets; sim-bridge runs in lock-step, and every wait has a simulated and a
wall-clock deadline (tests.interop.mavdriver).
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.interop.mavdriver import (
    AUTO,
    GUIDED,
    LANDED_ON_GROUND,
    MASK_POSITION,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    POSHOLD,
    STABILIZE,
    Driver,
    download_items,
    horizontal_distance_m,
    offset_latlon_e7,
    upload_positions,
    vehicle_on_ground,
)
from tests.simproc import SimBridge

MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 0, 3, 6
MISSION_STATE_NOT_STARTED, MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE = 2, 3, 5


@pytest.fixture(scope="module")
def ground():
    """A lock-step vehicle on the ground with its position estimate ready."""
    with vehicle_on_ground(seed=31) as drv:
        yield drv


@pytest.fixture(scope="module")
def flight():
    """A lock-step vehicle hovering 5 m up in GUIDED (tests leave it hovering in GUIDED)."""
    with SimBridge(lockstep=True, seed=32) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.arm_when_ready()
        # GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF: COMMAND_INT takeoff only in frame 3, not its _INT twin
        assert drv.command_int(22, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=5.0).result == MAV_RESULT_DENIED
        assert drv.landed_state() == LANDED_ON_GROUND
        assert drv.command_int(22, MAV_FRAME_GLOBAL_RELATIVE_ALT, z=5.0).result == MAV_RESULT_ACCEPTED
        drv.run_until(lambda: (p := drv.position()) is not None and abs(-p.z - 5.0) < 0.3, 40.0, "5 m take-off")
        drv.wait_settled()
        yield drv


def mission_current(drv: Driver) -> Any:
    cursor = drv.mark()
    assert drv.command(512, [42]).result == MAV_RESULT_ACCEPTED
    return drv.wait("MISSION_CURRENT", since=cursor, max_sim_s=1.0).msg


def interval_us(drv: Driver, msg_id: int) -> int:
    cursor = drv.mark()
    drv.command(510, [msg_id])
    return drv.wait("MESSAGE_INTERVAL", lambda m: m.message_id == msg_id, since=cursor, max_sim_s=1.0).msg.interval_us


# --- on the ground --------------------------------------------------------------------------------------------
def test_autopilot_version_encodes_4_6_0_dev(ground):
    """GCS_MAVLINK::send_autopilot_version: major<<24 | minor<<16 | patch<<8 | type (DEV = 0); the recording
    has 67502080."""
    cursor = ground.mark()
    assert ground.command(512, [148]).result == MAV_RESULT_ACCEPTED
    av = ground.wait("AUTOPILOT_VERSION", since=cursor, max_sim_s=1.0).msg
    assert av.flight_sw_version == 0x04060000 == 67502080, hex(av.flight_sw_version)


def test_set_message_interval_edge_values(ground):
    """GCS_MAVLINK::set_message_interval: -1 off, other negatives DENIED (the stream stays as it was),
    0 the default (off here), > 60 s clamped to 60 s, faster than 0.8 x SCHED_LOOP_RATE DENIED, param3 != 0
    DENIED."""
    drv = ground
    assert drv.command(511, [30, 100_000]).result == MAV_RESULT_ACCEPTED
    assert drv.command(511, [30, -2]).result == MAV_RESULT_DENIED
    assert interval_us(drv, 30) == 100_000, "a refused -2 must leave ATTITUDE at its 10 Hz"
    cursor = drv.mark()
    assert drv.command(511, [30, 500]).result == MAV_RESULT_DENIED  # 1 ms: over 320 Hz
    drv.pump(0.1)
    assert any("too fast" in t for _, _, t in drv.texts(since=cursor)), drv.texts(since=cursor)
    # the cap is loop period / 800 as a whole ms (3 ms at 400 Hz): 2 ms is lengthened, so refused; 3 ms passes
    assert drv.command(511, [30, 2_000]).result == MAV_RESULT_DENIED
    assert drv.command(511, [30, 3_000]).result == MAV_RESULT_ACCEPTED
    assert interval_us(drv, 30) == 10_000  # accepted; sim-bridge sends at most once per 10 ms physics step
    assert drv.command(511, [30, 1e9]).result == MAV_RESULT_ACCEPTED
    assert interval_us(drv, 30) == 60_000_000
    assert drv.command(511, [30, 100_000, 1]).result == MAV_RESULT_DENIED  # a response target
    assert drv.command(511, [30, 0]).result == MAV_RESULT_ACCEPTED
    assert interval_us(drv, 30) == -1, "interval 0 (default) leaves ATTITUDE off, as its stream is off"
    assert drv.command(511, [30, 100_000]).result == MAV_RESULT_ACCEPTED


STREAMABLE = {
    31: ("ATTITUDE_QUATERNION", lambda m: abs(m.q1 ** 2 + m.q2 ** 2 + m.q3 ** 2 + m.q4 ** 2 - 1.0) < 1e-3),
    36: ("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1000 and m.servo8_raw == 1000 and m.servo9_raw == 0),
    62: ("NAV_CONTROLLER_OUTPUT", lambda m: abs(m.nav_roll) < 5 and abs(m.nav_pitch) < 5 and m.wp_dist == 0),
    241: ("VIBRATION", lambda m: m.vibration_x >= 0 and m.clipping_0 == 0),
}


@pytest.mark.parametrize("msg_id", sorted(STREAMABLE))
def test_messages_arducopter_streams_are_streamed(ground, msg_id):
    """ids ArduPilot maps to an ap_message are ACCEPTED and then really sent (disarmed values here)."""
    drv = ground
    name, plausible = STREAMABLE[msg_id]
    assert drv.set_interval(msg_id, 5.0).result == MAV_RESULT_ACCEPTED
    cursor = drv.mark()
    drv.run_for(1.0)
    got = [r.msg for r in drv.find(name, since=cursor)]
    assert len(got) >= 4, f"{len(got)} {name} in 1 simulated s at 5 Hz"
    assert plausible(got[-1]), got[-1]
    assert drv.set_interval(msg_id, 0).result == MAV_RESULT_ACCEPTED
    cursor = drv.mark()
    assert drv.command(512, [msg_id]).result == MAV_RESULT_ACCEPTED
    drv.wait(name, since=cursor, max_sim_s=0.5, what=f"{name} after REQUEST_MESSAGE")


def test_condition_yaw_is_accepted_in_any_mode_and_range_checked(ground):
    """GCS_MAVLINK_Copter::handle_MAV_CMD_CONDITION_YAW checks only the parameters (FAILED out of range)."""
    drv = ground
    assert drv.set_mode(STABILIZE).result == MAV_RESULT_ACCEPTED
    assert drv.command(115, [90, 10, 1, 0]).result == MAV_RESULT_ACCEPTED
    assert drv.command(115, [400, 10, 1, 0]).result == MAV_RESULT_FAILED
    assert drv.command(115, [90, 10, 1, 2]).result == MAV_RESULT_FAILED


def test_mission_start_disarmed_and_download_current_flags(ground):
    """handle_MAV_CMD_MISSION_START: DENIED for first/last items, else set_mode(AUTO), allowed disarmed.
    MissionItemProtocol_Waypoints::get_item: current = 0 on every item until a mission has run (recording)."""
    drv = ground
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    home = drv.last("HOME_POSITION")
    items = [(0, MAV_FRAME_GLOBAL, 16, home.latitude, home.longitude, 0.0),
             (1, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 22, 0, 0, 5.0),
             (2, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, *offset_latlon_e7(home, 5, 0), 5.0)]
    assert upload_positions(drv, items).type == 0
    got = download_items(drv)
    assert [(m.current, m.autocontinue) for m in got] == [(0, 1)] * 3, [m.to_dict() for m in got]
    mc = mission_current(drv)
    assert (mc.mission_state, mc.mission_mode) == (MISSION_STATE_NOT_STARTED, 0), mc
    assert drv.command(300, [1, 2]).result == MAV_RESULT_DENIED
    assert drv.mode() == GUIDED
    assert drv.command(300, [0, 0]).result == MAV_RESULT_ACCEPTED
    drv.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == AUTO, max_sim_s=2.0)
    assert mission_current(drv).mission_mode == 1, "MISSION_CURRENT.mission_mode is 1 in AUTO"
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    assert mission_current(drv).mission_mode == 0


# --- in flight ------------------------------------------------------------------------------------------------
def test_do_reposition_sanitize_and_yaw_ignored(flight):
    """handle_command_int_do_reposition: Location::sanitize changing the target (lat = lon = 0, relative
    altitude 0) → DENIED; set_destination(use_yaw=false): param4 does not turn the vehicle."""
    drv = flight
    home = drv.last("HOME_POSITION")
    yaw0 = drv.last("ATTITUDE").yaw
    assert drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, [-1, 1, 0, 0], x=0, y=0, z=5.0).result \
        == MAV_RESULT_DENIED
    lat, lon = offset_latlon_e7(home, 4, 0)
    assert drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, [-1, 1, 0, 0], x=lat, y=lon, z=0.0).result \
        == MAV_RESULT_DENIED
    ack = drv.command_int(192, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, [-1, 1, 0, 90.0], x=lat, y=lon, z=5.0)
    assert ack.result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (home.x + 4, home.y)) < 0.3, 30.0, "reposition")
    yaw = drv.last("ATTITUDE").yaw
    assert abs(math.remainder(yaw - yaw0, 2 * math.pi)) < math.radians(3), (yaw0, yaw)


def test_condition_yaw_turns_in_guided(flight):
    drv = flight
    assert drv.command(115, [90, 30, 1, 0]).result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: abs(math.remainder(drv.last("ATTITUDE").yaw - math.pi / 2, 2 * math.pi)) < 0.05, 15.0,
                  "yaw to 90 deg")


def test_poshold_holds_position_like_loiter(flight):
    """POSHOLD with centred sticks and the throttle held mid (a GCS's RC override) holds position; HEARTBEAT
    custom_mode 16. (With SITL's idle throttle at RC3_MIN it sinks, as LOITER does.)"""
    drv = flight
    start = drv.wait_settled()
    with drv.throttle_held_mid():
        assert drv.set_mode(POSHOLD).result == MAV_RESULT_ACCEPTED
        hb = drv.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == POSHOLD, max_sim_s=2.0)
        assert hb.msg.base_mode & 0x08, "POSHOLD sets MAV_MODE_FLAG_GUIDED_ENABLED (position control active)"
        drv.run_for(4.0)
        p = drv.position()
        assert math.dist((p.x, p.y, p.z), (start.x, start.y, start.z)) < 0.5, (start, p)
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED


def test_mission_current_reports_complete_after_the_last_item(flight):
    """GCS_MAVLINK::mission_state: MISSION_COMPLETE → MISSION_STATE_COMPLETE (5); mission_mode 1 in AUTO."""
    drv = flight
    home = drv.last("HOME_POSITION")
    p = drv.position()
    lat, lon = offset_latlon_e7(home, p.x - home.x + 3, p.y - home.y)
    items = [(0, MAV_FRAME_GLOBAL, 16, home.latitude, home.longitude, 0.0),
             (1, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, lat, lon, 5.0)]
    assert upload_positions(drv, items).type == 0
    assert drv.command(300, [0, 0]).result == MAV_RESULT_ACCEPTED
    assert drv.set_interval(42, 2.0).result == MAV_RESULT_ACCEPTED
    mc = drv.wait("MISSION_CURRENT", lambda m: m.mission_state == MISSION_STATE_COMPLETE, max_sim_s=30.0,
                  what="MISSION_CURRENT with mission_state COMPLETE").msg
    assert mc.mission_mode == 1 and drv.mode() == AUTO, mc
    # the current flag compares each item's command number (16) with the running nav command's seq (1)
    assert [m.current for m in download_items(drv)] == [0, 0]
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    drv.local_target(1, MASK_POSITION, pos=(p.x + 3, p.y, p.z))


def test_set_mission_current_after_the_mission_completed_resumes_there(flight):
    """AP_Mission::set_current_cmd on a completed mission: stopped at the requested index, so AUTO flies from
    there (it used to restart at item 1)."""
    drv = flight
    home = drv.last("HOME_POSITION")
    p = drv.position()
    ahead = offset_latlon_e7(home, p.x - home.x + 4, p.y - home.y)
    here = offset_latlon_e7(home, p.x - home.x, p.y - home.y)
    items = [(0, MAV_FRAME_GLOBAL, 16, home.latitude, home.longitude, 0.0),
             (1, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, *ahead, 5.0),
             (2, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, *here, 5.0)]
    assert upload_positions(drv, items).type == 0
    assert drv.set_interval(42, 2.0).result == MAV_RESULT_ACCEPTED
    assert drv.command(300, [0, 0]).result == MAV_RESULT_ACCEPTED
    drv.wait("MISSION_CURRENT", lambda m: m.mission_state == MISSION_STATE_COMPLETE, max_sim_s=40.0,
             what="the two-item mission completed")
    assert horizontal_distance_m(drv.wait_settled(), (p.x, p.y)) < 1.0
    cursor = drv.mark()
    assert drv.command(224, [2]).result == MAV_RESULT_ACCEPTED  # DO_SET_MISSION_CURRENT 2: the last item again
    drv.wait("MISSION_CURRENT", lambda m: m.seq == 2, since=cursor, max_sim_s=2.0, what="MISSION_CURRENT seq 2")
    drv.run_for(3.0)
    assert horizontal_distance_m(drv.position(), (p.x, p.y)) < 1.0, "flew back to item 1 instead of resuming at 2"
    assert not any("Reached command #1" in t for _, _, t in drv.texts(since=cursor))
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    drv.local_target(1, MASK_POSITION, pos=(p.x, p.y, p.z))


def test_unknown_mission_types_are_unsupported(ground):
    """GCS::get_prot_for_mission_type is null beyond mission/fence/rally (MAV_MISSION_TYPE_ALL = 255 too):
    clear, list and item requests all get MISSION_ACK UNSUPPORTED, and nothing is cleared."""
    drv = ground
    for mission_type in (3, 255):
        for send in (lambda t: drv.conn.mav.mission_clear_all_send(1, 1, t),
                     lambda t: drv.conn.mav.mission_request_list_send(1, 1, t),
                     lambda t: drv.conn.mav.mission_request_int_send(1, 1, 0, t)):
            cursor = drv.mark()
            send(mission_type)
            ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg
            assert (ack.type, ack.mission_type) == (3, mission_type), ack  # MAV_MISSION_UNSUPPORTED
