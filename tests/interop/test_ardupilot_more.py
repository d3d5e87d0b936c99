"""More places where sim-bridge must answer as ArduPilot Copter 4.6's source does: fence and rally transfers
(MissionItemProtocol_Fence / _Rally), guided "fly to here" mission items (GCS_MAVLINK::handle_mission_item),
DO_CHANGE_SPEED and DO_PAUSE_CONTINUE (GCS_MAVLINK_Copter), the take-off target report, PARAM_SET with NaN
(GCS_MAVLINK::handle_param_set) and the --home option.

pymavlink over real loopback sockets; sim-bridge runs in lock-step, every wait has a simulated and a wall deadline.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import pytest

from tests.interop.mavdriver import (
    AUTO,
    GUIDED,
    LOITER,
    MASK_POSITION,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    Driver,
    download_items,
    horizontal_distance_m,
    speed_mps,
    upload_items,
    vehicle_on_ground,
)
from tests.interop.mavdriver import offset_latlon_e7 as offset
from tests.simproc import SimBridge

FENCE, RALLY = 1, 2
MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED_FRAME = 0, 1, 2
MAV_MISSION_UNSUPPORTED, MAV_MISSION_NO_SPACE, MAV_MISSION_INVALID_PARAM1 = 3, 4, 6
FENCE_RETURN, POLY_INCL, CIRCLE_EXCL, RALLY_POINT = 5000, 5001, 5004, 5100


@pytest.fixture(scope="module")
def ground():
    """A lock-step vehicle on the ground with its position estimate ready."""
    with vehicle_on_ground(seed=41) as drv:
        yield drv


@pytest.fixture(scope="module")
def flight():
    """A lock-step vehicle hovering 5 m up in GUIDED; ``drv.takeoff_reports`` holds the
    POSITION_TARGET_LOCAL_NED seen during the take-off."""
    with SimBridge(lockstep=True, seed=42) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.arm_when_ready()
        cursor = drv.mark()
        drv.takeoff(5.0, tolerance_m=0.3)
        drv.takeoff_reports = [r.msg for r in drv.find("POSITION_TARGET_LOCAL_NED", since=cursor)]
        drv.wait_settled()
        yield drv


def upload_typed(drv: Driver, mission_type: int, items: list[tuple[int, int, float, int, int, float]]) -> Any:
    """Upload (frame, command, param1, lat_e7, lon_e7, z) items of ``mission_type``; returns the MISSION_ACK."""
    def send(seq: int) -> None:
        frame, command, p1, lat, lon, z = items[seq]
        drv.conn.mav.mission_item_int_send(1, 1, seq, frame, command, 0, 1, p1, 0, 0, 0, lat, lon, z, mission_type)

    return upload_items(drv, len(items), send, mission_type)


# --- 1. fence and rally points ------------------------------------------------------------------------------
@pytest.mark.parametrize("mission_type", [FENCE, RALLY])
def test_empty_fence_and_rally_upload_accepted(ground, mission_type):
    """MissionItemProtocol::handle_mission_count: COUNT 0 → transfer_is_complete → ACCEPTED of that type
    (QGC uploads both after the mission; UNSUPPORTED made a plan upload fail)."""
    ack = upload_typed(ground, mission_type, [])
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, mission_type), ack
    assert download_items(ground, mission_type) == []


def test_fence_upload_download_validate_and_clear(ground):
    """MissionItemProtocol_Fence: frames 0/5/3/6/10/11, commands 5000-5004; stored only once complete and
    valid (AC_PolyFence_loader::validate_fence); read back in frame 0 with z 0 and param1 the vertex count."""
    drv = ground
    home = drv.last("HOME_POSITION")
    square = [(6, POLY_INCL, 4.0, *offset(home, n, e), 10.0) for n, e in ((50, 50), (50, -50), (-50, -50), (-50, 50))]
    items = square + [(5, FENCE_RETURN, 0.0, *offset(home, 0, 0), 0.0), (0, CIRCLE_EXCL, 7.5, *offset(home, 20, 0), 0)]
    assert upload_typed(drv, FENCE, items).type == MAV_MISSION_ACCEPTED
    got = download_items(drv, FENCE)
    assert [(m.frame, m.command, m.param1, m.x, m.y, m.z, m.mission_type) for m in got] == \
        [(0, c, p1, lat, lon, 0.0, FENCE) for _, c, p1, lat, lon, _ in items]
    # a polygon whose vertex count does not match its items: the whole fence is refused, the old one kept
    cursor = drv.mark()
    bad = [(6, POLY_INCL, 4.0, *offset(home, n, e), 0.0) for n, e in ((50, 50), (50, -50), (-50, -50))]
    assert upload_typed(drv, FENCE, bad).type == MAV_MISSION_ERROR
    drv.pump(0.1)
    assert any("Fence validation failed" in t for _, _, t in drv.texts(since=cursor)), drv.texts(since=cursor)
    assert len(download_items(drv, FENCE)) == len(items)
    # per item: an unsupported frame, command, or a non-finite param1 ends the upload with that result
    assert upload_typed(drv, FENCE, [(2, POLY_INCL, 3.0, 0, 0, 0)]).type == MAV_MISSION_UNSUPPORTED_FRAME
    assert upload_typed(drv, FENCE, [(0, 16, 0.0, *offset(home, 1, 1), 0)]).type == MAV_MISSION_UNSUPPORTED
    assert upload_typed(drv, FENCE, [(0, POLY_INCL, 300.0, *offset(home, 1, 1), 0)]).type == \
        MAV_MISSION_INVALID_PARAM1
    assert len(download_items(drv, FENCE)) == len(items)
    # max_items: MIN(255, storage / 8) → NO_SPACE
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 71, FENCE)
    ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg
    assert (ack.type, ack.mission_type) == (MAV_MISSION_NO_SPACE, FENCE)
    cursor = drv.mark()
    drv.conn.mav.mission_clear_all_send(1, 1, FENCE)
    ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, FENCE)
    assert download_items(drv, FENCE) == []


def test_rally_upload_download_and_limits(ground):
    """MissionItemProtocol_Rally: only MAV_CMD_NAV_RALLY_POINT in frame 3/6, altitude an int16 of metres,
    "Rally points received"; read back in frame 3. The mission (type 0) is a separate list."""
    drv = ground
    home = drv.last("HOME_POSITION")
    cursor = drv.mark()
    items = [(6, RALLY_POINT, 0.0, *offset(home, 30, 0), 30.7), (3, RALLY_POINT, 0.0, *offset(home, 0, 30), 15.0)]
    assert upload_typed(drv, RALLY, items).type == MAV_MISSION_ACCEPTED
    drv.pump(0.1)
    assert any(t == "Rally points received" for _, _, t in drv.texts(since=cursor)), drv.texts(since=cursor)
    got = download_items(drv, RALLY)
    assert [(m.frame, m.command, m.x, m.y, m.z) for m in got] == \
        [(3, RALLY_POINT, items[0][3], items[0][4], 30.0), (3, RALLY_POINT, items[1][3], items[1][4], 15.0)]
    assert upload_typed(drv, RALLY, [(0, RALLY_POINT, 0.0, *offset(home, 1, 1), 5)]).type == \
        MAV_MISSION_UNSUPPORTED_FRAME
    assert upload_typed(drv, RALLY, [(6, 16, 0.0, *offset(home, 1, 1), 5)]).type == MAV_MISSION_UNSUPPORTED
    # AP_Rally::truncate(count) at MISSION_COUNT: a refused first item leaves nothing beyond it
    assert len(download_items(drv, RALLY)) == 1
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 47, RALLY)
    assert drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg.type == MAV_MISSION_NO_SPACE
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, 0)
    assert drv.wait("MISSION_COUNT", lambda m: m.mission_type == 0, since=cursor, max_sim_s=1.0).msg.count <= 1
    cursor = drv.mark()
    drv.conn.mav.mission_clear_all_send(1, 1, RALLY)
    assert drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg.type == MAV_MISSION_ACCEPTED
    assert download_items(drv, RALLY) == []


# --- 2. MISSION_ITEM_INT current 2 / 3 ------------------------------------------------------------------------
def guided_item(drv: Driver, current: int, frame: int, command: int, lat: int, lon: int, z: float,
                params: tuple[float, float, float, float] = (0, 0, 0, 0)) -> Any:
    cursor = drv.mark()
    drv.conn.mav.mission_item_int_send(1, 1, 0, frame, command, current, 0, *params, lat, lon, z, 0)
    return drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0, what=f"MISSION_ACK for current={current}").msg


def test_mission_item_current_2_flies_there_in_guided_only(flight):
    """GCS_MAVLINK::handle_mission_item → handle_guided_request → ModeAuto::do_guided: GUIDED only, NAV_WAYPOINT
    → set_destination → ACK ACCEPTED (type 0); other commands and other modes → ERROR. The mission is untouched."""
    drv = flight
    home = drv.last("HOME_POSITION")
    start = drv.position()
    lat, lon = offset(home, start.x - home.x + 6, start.y - home.y)
    ack = guided_item(drv, 2, 6, 16, lat, lon, 7.0)
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, 0), ack
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (start.x + 6, start.y)) < 0.3
                  and abs(-drv.position().z - 7.0) < 0.3, 30.0, "the guided 'fly to here' target")
    assert guided_item(drv, 2, 6, 21, lat, lon, 7.0).type == MAV_MISSION_ERROR  # NAV_LAND: not do_guided's
    assert guided_item(drv, 2, 6, 16, 91 * 10**7, lon, 7.0).type == 10  # MAV_MISSION_INVALID_PARAM5_X
    assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
    assert guided_item(drv, 2, 6, 16, lat, lon, 5.0).type == MAV_MISSION_ERROR
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    drv.local_target(1, MASK_POSITION, pos=(start.x, start.y, start.z))
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (start.x, start.y)) < 0.3, 30.0, "back")


def test_mission_item_current_3_is_acked_but_copter_ignores_it(flight):
    """current = 3 → handle_change_alt_request, which ArduCopter leaves unimplemented ("To-Do"): ACCEPTED,
    the altitude target does not change."""
    drv = flight
    home = drv.last("HOME_POSITION")
    alt0 = -drv.position().z
    ack = guided_item(drv, 3, 6, 16, home.latitude, home.longitude, alt0 + 4.0)
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, 0), ack
    drv.run_for(3.0)
    assert abs(-drv.position().z - alt0) < 0.3


# --- 3. DO_CHANGE_SPEED / DO_PAUSE_CONTINUE --------------------------------------------------------------------
def test_do_change_speed_limits_guided_without_changing_the_parameter(flight):
    """GCS_MAVLINK_Copter::handle_MAV_CMD_DO_CHANGE_SPEED: param2 not > 0 → DENIED (-1/-2 too); SPEED_TYPE 4
    DENIED; ModeGuided::set_speed_xy_cms limits pos_control; WPNAV_SPEED itself is unchanged; modes without
    set_speed_* (LOITER) → FAILED."""
    drv = flight
    assert drv.command(178, [1, 0]).result == MAV_RESULT_DENIED
    assert drv.command(178, [1, -1]).result == MAV_RESULT_DENIED
    assert drv.command(178, [1, -2]).result == MAV_RESULT_DENIED
    assert drv.command(178, [4, 1.0]).result == MAV_RESULT_DENIED
    wpnav = drv.param_read("WPNAV_SPEED").param_value
    assert drv.command(178, [1, 1.0, -1, 0]).result == MAV_RESULT_ACCEPTED
    assert drv.param_read("WPNAV_SPEED").param_value == wpnav
    start = drv.position()
    drv.local_target(1, MASK_POSITION, pos=(start.x + 12, start.y, start.z))
    peak = 0.0
    for _ in range(60):
        drv.run_for(0.2)
        peak = max(peak, math.hypot(drv.position().vx, drv.position().vy))
    assert 0.8 < peak < 1.15, f"peak ground speed {peak:.2f} m/s with a 1 m/s DO_CHANGE_SPEED"
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (start.x + 12, start.y)) < 0.3, 30.0, "arrive")
    drv.wait_settled()
    assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
    assert drv.command(178, [1, 2.0]).result == MAV_RESULT_FAILED
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    # a new mode starts from the parameter again
    start = drv.position()
    drv.local_target(1, MASK_POSITION, pos=(start.x - 12, start.y, start.z))
    peak = 0.0
    for _ in range(30):
        drv.run_for(0.2)
        peak = max(peak, math.hypot(drv.position().vx, drv.position().vy))
    assert peak > 2.0, f"peak {peak:.2f} m/s: the override should end with the mode"
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (start.x - 12, start.y)) < 0.3, 30.0, "arrive")
    drv.wait_settled()


def test_pause_continue_in_guided_and_refused_in_loiter(flight):
    """handle_command_pause_continue: GUIDED pause stops and holds, resume flies on; LOITER has no pause →
    "Failed to pause", FAILED; param1 other than 0/1 → DENIED."""
    drv = flight
    start = drv.position()
    drv.local_target(1, MASK_POSITION, pos=(start.x, start.y + 15, start.z))
    drv.run_for(3.0)
    assert drv.command(193, [0]).result == MAV_RESULT_ACCEPTED
    drv.run_for(4.0)
    held = drv.position()
    assert speed_mps(held) < 0.2 and horizontal_distance_m(held, (start.x, start.y + 15)) > 3.0, held
    drv.run_for(2.0)
    assert horizontal_distance_m(drv.position(), (held.x, held.y)) < 0.2
    assert drv.command(193, [1]).result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: horizontal_distance_m(drv.position(), (start.x, start.y + 15)) < 0.3, 30.0, "resumed")
    assert drv.command(193, [2]).result == MAV_RESULT_DENIED
    assert drv.set_mode(LOITER).result == MAV_RESULT_ACCEPTED
    cursor = drv.mark()
    assert drv.command(193, [0]).result == MAV_RESULT_FAILED
    drv.pump(0.1)
    assert any(t == "Failed to pause" for _, _, t in drv.texts(since=cursor))
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    assert AUTO == 3  # AUTO's pause (wp_nav->set_pause) is exercised in the WP submode only


# --- 4. the take-off target report -------------------------------------------------------------------------
def test_takeoff_submode_reports_zero_position_target(flight):
    """send_position_target_local_ned in SubMode::TakeOff reports get_target_pos(), unset by the take-off:
    x = y = z = 0 with mask 0x0DF8, as the reference recording shows (42.3-57.7 s)."""
    reports = flight.takeoff_reports
    assert len(reports) >= 5, reports
    assert all((m.type_mask, m.x, m.y, m.z) == (MASK_POSITION, 0.0, 0.0, 0.0) for m in reports), reports[:3]


# --- 5. --home with negative coordinates --------------------------------------------------------------------------
def test_home_option_takes_negative_coordinates():
    """`sim-bridge --home -35.1,149.1,600` (no '='): the vehicle's home is there."""
    with SimBridge("--home", "-35.1,-149.1,600", lockstep=True, seed=43) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        home = drv.wait("HOME_POSITION", max_sim_s=30.0).msg
        assert (round(home.latitude / 1e7, 4), round(home.longitude / 1e7, 4), round(home.altitude / 1e3)) == \
            (-35.1, -149.1, 600), home
    assert sys.executable


# --- 6. PARAM_SET NaN / Inf -------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_param_set_non_finite_is_dropped_silently(ground, value):
    """GCS_MAVLINK::handle_param_set: `vp == nullptr || isnan || isinf` → return: no PARAM_VALUE, value kept."""
    drv = ground
    before = drv.param_read("WPNAV_SPEED").param_value
    cursor = drv.mark()
    drv.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", value, 9)
    drv.run_for(0.5)
    assert drv.find("PARAM_VALUE", since=cursor) == []
    assert drv.texts(since=cursor) == []
    assert drv.param_read("WPNAV_SPEED").param_value == before


def test_arming_is_refused_during_a_gcs_failsafe_until_the_gcs_is_back():
    """AP_Arming_Copter::gcs_failsafe_check: with FS_GCS_ENABLE set and SYSID_MYGCS silent for FS_GCS_TIMEOUT,
    arming fails with "GCS failsafe on" (forcing it skips the pre-arm checks); heartbeats again clear it."""
    with vehicle_on_ground(seed=43) as drv:
        drv.param_set("FS_GCS_ENABLE", 1, param_type=2)
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.gcs_heartbeat = False
        cursor = drv.mark()
        drv.run_until(lambda: drv.heartbeat().system_status == 5, 10.0, "the GCS failsafe (system_status 5)")
        assert drv.arm().result == MAV_RESULT_FAILED
        assert (2, "Arm: GCS failsafe on") in [(sev, text) for _, sev, text in drv.texts(since=cursor)]
        assert not drv.armed()
        drv.gcs_heartbeat = True
        drv.run_until(lambda: drv.heartbeat().system_status != 5, 5.0, "the GCS failsafe cleared")
        assert drv.arm().result == MAV_RESULT_ACCEPTED


def test_guid_options_wpnav_leaves_the_reported_position_target_as_it_was():
    """GUID_OPTIONS bit 6 (WPNavUsedForPosControl): ModeGuided::set_destination hands a position target to
    WPNav and returns before storing guided_pos_target_cm, which is what POSITION_TARGET_LOCAL_NED reports: the
    vehicle flies to the new target while the report keeps the last one stored without the option."""
    with SimBridge(lockstep=True, seed=44) as sim:
        drv = Driver(sim, sim.connect())
        drv.fly_to_hover(5.0)
        drv.local_target(1, MASK_POSITION, pos=(2.0, 0.0, -5.0))
        drv.run_for(1.0)
        assert (drv.last("POSITION_TARGET_LOCAL_NED").x, drv.last("POSITION_TARGET_LOCAL_NED").z) == (2.0, -5.0)
        drv.param_set("GUID_OPTIONS", 64, param_type=6)
        drv.local_target(1, MASK_POSITION, pos=(6.0, 3.0, -5.0))
        drv.run_until(lambda: horizontal_distance_m(drv.position(), (6.0, 3.0)) < 0.3, 20.0, "the vehicle at 6, 3")
        report = drv.last("POSITION_TARGET_LOCAL_NED")
        assert (report.type_mask, report.x, report.y, report.z) == (MASK_POSITION, 2.0, 0.0, -5.0)
        drv.param_set("GUID_OPTIONS", 0, param_type=6)
        drv.local_target(1, MASK_POSITION, pos=(6.0, 4.0, -5.0))
        drv.run_for(1.0)
        assert (drv.last("POSITION_TARGET_LOCAL_NED").x, drv.last("POSITION_TARGET_LOCAL_NED").y) == (6.0, 4.0)
