"""The vehicle's command verbs: take-off, land, reposition, yaw, speed changes, pause/resume, "fly to here".

Each answers a MAV_RESULT (or True/False) after ArduCopter's checks; speed limits are m/s here, cm/s only at
the cascade's edge (``speeds.py``).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.mavlink_vocab import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    mode_name,
)
from sim_bridge.endpoint import speeds
from sim_bridge.endpoint.copter import ACCEPTED, DENIED, FAILED, GuidedSubmode, Mode
from sim_bridge.endpoint.geo import check_latlng
from sim_bridge.endpoint.modes import guided
from sim_bridge.endpoint.modes.auto import CMD_CONDITION_YAW, CMD_WAYPOINT
from sim_bridge.endpoint.modes.guided import GuidedTarget

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")


def takeoff(vehicle: Vehicle, alt_above_home_m: float) -> int:
    """MAV_CMD_NAV_TAKEOFF in GUIDED (Mode::do_user_takeoff): FAILED unless armed, landed and climbing."""
    if vehicle.mode not in (Mode.GUIDED, Mode.LOITER, Mode.POSHOLD):
        log.info("takeoff refused: mode %s has no user takeoff", mode_name(vehicle.mode))
        return FAILED
    if not vehicle.armed:
        log.info("takeoff refused: disarmed")
        return FAILED
    if not vehicle.landed:
        log.info("takeoff refused: already flying")
        return FAILED
    if not math.isfinite(alt_above_home_m) or alt_above_home_m <= vehicle.altitude_above_home_m():
        log.info("takeoff refused: target altitude %.2f m not above the vehicle", alt_above_home_m)
        return FAILED
    pos = vehicle.position_ned_m
    target = np.array([pos[0], pos[1], vehicle.home_ned_m[2] - alt_above_home_m])
    vehicle.takeoff_target_ned_m = target
    if vehicle.mode == Mode.GUIDED:
        vehicle.guided = GuidedTarget(submode=GuidedSubmode.TAKEOFF, position_ned_m=target.copy(),
                                      updated_s=vehicle.time_s)
    vehicle.sim.set_target(0, position_ned_m=target, yaw_rad=vehicle.yaw_rad)
    vehicle.wp_target_ned_m = target.copy()
    log.info("takeoff to %.1f m above home", alt_above_home_m)
    return ACCEPTED


def land_command(vehicle: Vehicle) -> int:
    """MAV_CMD_NAV_LAND: switch to LAND."""
    return ACCEPTED if vehicle.set_mode(Mode.LAND) else FAILED


def reposition(vehicle: Vehicle, lat_e7: float, lon_e7: float, alt_m: float, frame: int, change_mode: bool) -> int:
    """MAV_CMD_DO_REPOSITION as GCS_MAVLINK_Copter::handle_command_int_do_reposition: DENIED outside GUIDED
    without the CHANGE_MODE flag, for an invalid lat/lon or frame, and for a location Location::sanitize
    would change (lat = lon = 0, or altitude 0 in a relative/terrain frame: "here" is not a target);
    then ModeGuided::set_destination(..., use_yaw=false): param4 (yaw) is ignored, the heading is kept.
    Altitude NaN keeps the current altitude (a sim-bridge choice: ArduPilot's int cast is undefined)."""
    if vehicle.mode != Mode.GUIDED and not change_mode:
        return DENIED
    if not check_latlng(lat_e7, lon_e7):
        return DENIED
    if frame not in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                     MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                     MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        return DENIED
    relative = frame not in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
    if (int(lat_e7) == 0 and int(lon_e7) == 0) or (relative and math.isfinite(alt_m) and int(alt_m * 100) == 0):
        log.info("DO_REPOSITION refused: location needs sanitizing (lat/lon 0 or relative altitude 0)")
        return DENIED
    target = vehicle.ned_from_global(lat_e7, lon_e7, alt_m if math.isfinite(alt_m) else 0.0, frame)
    if target is None:
        return FAILED
    if not math.isfinite(alt_m):
        target[2] = vehicle.position_ned_m[2]
    if vehicle.mode != Mode.GUIDED and not vehicle.set_mode(Mode.GUIDED):
        return FAILED
    guided.set_target(vehicle, GuidedSubmode.POS, position=target)
    return ACCEPTED


def condition_yaw(vehicle: Vehicle, angle_deg: float, rate_dps: float, direction: float, relative: float) -> int:
    """MAV_CMD_CONDITION_YAW as GCS_MAVLINK_Copter::handle_MAV_CMD_CONDITION_YAW: only the parameters are
    checked (angle 0..360, param4 0 or 1, else FAILED) and it is ACCEPTED in any mode, as ArduPilot hands
    it to the mode's auto_yaw whatever the mode; the vehicle turns only where yaw is under auto control
    (GUIDED, AUTO, flying). The turn rate is the attitude controller's (param2 is not honoured)."""
    if not (math.isfinite(angle_deg) and 0.0 <= angle_deg <= 360.0 and relative in (0.0, 1.0)):
        return FAILED
    if vehicle.mode not in (Mode.GUIDED, Mode.AUTO) or not vehicle.flying():
        log.info("CONDITION_YAW accepted in %s (no auto yaw here: heading unchanged)", mode_name(vehicle.mode))
        return ACCEPTED
    if relative == 1.0:
        yaw = vehicle.yaw_rad + math.radians(angle_deg) * (-1.0 if direction < 0 else 1.0)
    else:
        yaw = math.radians(angle_deg)
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    if vehicle.mode == Mode.GUIDED:
        vehicle.guided.yaw_rad, vehicle.guided.yaw_rate_radps = yaw, None
    vehicle.sim.set_target(0, yaw_rad=yaw)
    log.info("yaw to %.0f deg (CONDITION_YAW)", math.degrees(yaw) % 360.0)
    return ACCEPTED


def change_speed(vehicle: Vehicle, speed_type: int, speed_mps: float) -> int:
    """MAV_CMD_DO_CHANGE_SPEED after GCS_MAVLINK_Copter::handle_MAV_CMD_DO_CHANGE_SPEED's checks: the mode's
    set_speed_xy/up/down_cms. Only AUTO, GUIDED and RTL implement them (Mode's default returns false →
    FAILED). They change wp_nav's / pos_control's limits, not WPNAV_SPEED*: here a runtime override of the
    cascade's limit, kept until the mode changes (the mode's init loads the defaults again).

    :param speed_type: 0 airspeed (treated as ground speed) or 1 ground speed, 2 climb, 3 descent
    :param speed_mps: > 0
    """
    if vehicle.mode not in (Mode.AUTO, Mode.GUIDED, Mode.RTL):
        log.info("DO_CHANGE_SPEED refused: %s has no speed change", mode_name(vehicle.mode))
        return FAILED
    name = {0: "WPNAV_SPEED", 1: "WPNAV_SPEED", 2: "WPNAV_SPEED_UP", 3: "WPNAV_SPEED_DN"}[speed_type]
    speeds.override(vehicle, {**vehicle.speed_overrides_mps, name: speed_mps})
    log.info("DO_CHANGE_SPEED: %s limit %.2f m/s in %s (parameter unchanged)", name, speed_mps,
             mode_name(vehicle.mode))
    return ACCEPTED


def pause(vehicle: Vehicle) -> bool:
    """Mode::pause: GUIDED always (ModeGuided::pause, then pause_control_run: stop and hold); AUTO only while
    flying to a waypoint that is not yet reached (ModeAuto::pause → wp_nav->set_pause: the vehicle stops);
    every other mode refuses."""
    if vehicle.mode == Mode.GUIDED:
        vehicle.guided_paused = True
        if vehicle.flying():
            vehicle.sim.brake(0)
        log.info("GUIDED paused")
        return True
    if vehicle.mode == Mode.AUTO:
        return vehicle.mission.pause()
    return False


def resume(vehicle: Vehicle) -> bool:
    """Mode::resume: GUIDED and AUTO go on with their target; other modes refuse."""
    if vehicle.mode == Mode.GUIDED:
        if vehicle.guided_paused:
            vehicle.guided_paused = False
            g = vehicle.guided
            if g.submode != GuidedSubmode.TAKEOFF and (not g.timed_out or g.submode == GuidedSubmode.POS):
                guided.apply(vehicle)
            log.info("GUIDED resumed")
        return True
    if vehicle.mode == Mode.AUTO:
        vehicle.mission.resume()
        return True
    return False


def guided_request(vehicle: Vehicle, item: Any) -> bool:
    """GCS_MAVLINK_Copter::handle_guided_request → ModeAuto::do_guided for a MISSION_ITEM_INT with current 2
    ("fly to here"): only in GUIDED; NAV_WAYPOINT → ModeGuided::set_destination (heading kept), CONDITION_YAW
    → do_yaw; any other command is refused (MISSION_ACK ERROR)."""
    if vehicle.mode != Mode.GUIDED:
        log.info("guided request (mission item current=2) refused: not in GUIDED")
        return False
    if item.command == CMD_WAYPOINT:
        target = vehicle.ned_from_global(*item.xy_int(), item.z, item.frame)  # degE7, as Location stores it
        if target is None:
            return False
        guided.set_target(vehicle, GuidedSubmode.POS, position=target)
        log.info("guided request: fly to %.7f, %.7f, %.1f m (frame %d)", item.x, item.y, item.z, item.frame)
        return True
    if item.command == CMD_CONDITION_YAW:
        condition_yaw(vehicle, item.param1, item.param2, item.param3, item.param4)
        return True
    return False
