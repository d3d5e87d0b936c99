"""Telemetry messages built from the vehicle state, with ArduPilot's field conventions and conditions.

Each builder returns a pymavlink message or None when ArduPilot would not send it now (LOCAL_POSITION_NED
before the EKF origin, HOME_POSITION before home, POSITION_TARGET_LOCAL_NED outside GUIDED, ...).
Timestamps are simulated time. Values a simulator does not have are fixed and labelled here: the battery
is a full 6S pack at 25.2 V (no consumption model), GPS has 10 satellites and HDOP 1.21.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint.copter import MISSION_MODES, SUBMODE_REPORT_MASK, GuidedSubmode, Mode
from sim_bridge.endpoint.vehicle import Vehicle

# SYS_STATUS sensor bits as ArduPilot SITL Copter reports them (reference session): present / enabled /
# health before GPS, with GPS but no position estimate, and ready to arm (PREARM_CHECK 1<<28 healthy)
_SENSORS_PRESENT = 0x5371FC2F
_SENSORS_ENABLED = 0x5361FC2F
_HEALTH_NO_GPS = 0x47519C0F
_HEALTH_GPS = 0x4771FC2F
_HEALTH_READY = 0x5771FC2F
_GPS_BIT = 0x20

# SYSTEM_TIME's unix time is simulated too: a fixed epoch (2026-01-01T00:00:00Z) plus simulated time, so
# lock-step runs stay bit-identical
SIM_EPOCH_UNIX_S = 1767225600

BATTERY_VOLTAGE_MV = 25200
BATTERY_CELLS = 6

AUTOPILOT_CAPABILITIES = 0xFBEF  # what ArduPilot 4.6 advertises (MISSION_INT, PARAM_FLOAT, COMMAND_INT, ...)
# GCS_MAVLINK::send_autopilot_version: major<<24 | minor<<16 | patch<<8 | FIRMWARE_VERSION_TYPE; 4.6.0-dev is
# type DEV = 0, so 0x04060000 (67502080), as the reference recording shows
FLIGHT_SW_VERSION = 0x04060000

# EKF_STATUS_REPORT flags (EKF_STATUS_FLAGS)
_EKF_ATTITUDE_ONLY = 0x0001 | 0x0004 | 0x0010 | 0x0080  # attitude, vert vel, vert pos abs, const pos mode
_EKF_GOOD = 0x0001 | 0x0002 | 0x0004 | 0x0008 | 0x0010 | 0x0020 | 0x0100 | 0x0200


def time_boot_ms(v: Vehicle) -> int:
    return int(round(v.time_s * 1000.0)) & 0xFFFFFFFF


def time_usec(v: Vehicle) -> int:
    return int(round(v.time_s * 1e6))


def heartbeat(v: Vehicle) -> Any:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, v.base_mode(), int(v.mode),
        v.system_status(), 3)


def sys_status(v: Vehicle) -> Any:
    if not v.gps_fix:
        health = _HEALTH_NO_GPS
        present = _SENSORS_PRESENT & ~_GPS_BIT
    elif not v.position_ok:
        health, present = _HEALTH_GPS, _SENSORS_PRESENT
    else:
        health, present = _HEALTH_READY, _SENSORS_PRESENT
    return mavlink.MAVLink_sys_status_message(
        present, _SENSORS_ENABLED & present, health, 0, BATTERY_VOLTAGE_MV, 0, 100, 0, 0, 0, 0, 0, 0)


def attitude(v: Vehicle) -> Any:
    roll, pitch, yaw = (float(x) for x in v.euler_rad)
    p, q, r = (float(x) for x in v.rates_body_radps)
    return mavlink.MAVLink_attitude_message(time_boot_ms(v), roll, pitch, yaw, p, q, r)


def _heading_cdeg(v: Vehicle) -> int:
    return int(round(math.degrees(v.yaw_rad) * 100.0)) % 36000


def global_position_int(v: Vehicle) -> Any:
    vel = v.velocity_ned_mps
    if v.origin is None:
        return mavlink.MAVLink_global_position_int_message(time_boot_ms(v), 0, 0, 0, 0, int(vel[0] * 100),
                                                           int(vel[1] * 100), int(vel[2] * 100), _heading_cdeg(v))
    lat, lon, alt_m = v.global_from_ned(v.position_ned_m)
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms(v), lat, lon, int(round(alt_m * 1000)), int(round(v.altitude_above_home_m() * 1000)),
        int(round(vel[0] * 100)), int(round(vel[1] * 100)), int(round(vel[2] * 100)), _heading_cdeg(v))


def local_position_ned(v: Vehicle) -> Any | None:
    # ArduPilot sends it once the EKF has a relative position (it uses GPS), not already at origin set
    if v.origin is None or not v.position_ok:
        return None
    pos, vel = v.position_ned_m, v.velocity_ned_mps
    return mavlink.MAVLink_local_position_ned_message(time_boot_ms(v), pos[0], pos[1], pos[2],
                                                      vel[0], vel[1], vel[2])


def gps_raw_int(v: Vehicle) -> Any:
    if not v.gps_fix or v.origin is None:
        fix, lat, lon, alt_mm, sats = (3, 0, 0, 0, 10) if v.gps_fix else (0, 0, 0, 0, 0)
        if v.gps_fix:
            lat, lon, alt_mm = v.start_location.lat_e7, v.start_location.lon_e7, int(
                v.start_location.alt_amsl_m * 1000)
    else:
        fix, sats = 3, 10
        lat, lon, alt_m = v.global_from_ned(v.position_ned_m)
        alt_mm = int(round(alt_m * 1000))
    vel = v.velocity_ned_mps
    ground_cms = int(round(math.hypot(vel[0], vel[1]) * 100))
    cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100)) % 36000 if ground_cms > 0 else 0
    return mavlink.MAVLink_gps_raw_int_message(time_usec(v), fix, lat, lon, alt_mm, 121 if fix else 65535,
                                               200 if fix else 65535, ground_cms, cog, sats)


def vfr_hud(v: Vehicle) -> Any:
    vel = v.velocity_ned_mps
    ground = float(math.hypot(vel[0], vel[1]))
    alt = v.global_from_ned(v.position_ned_m)[2] if v.origin is not None else 0.0
    # throttle: the collective thrust command as a fraction of full thrust, as ArduPilot reports it
    throttle = int(round(100.0 * float(v.sim.throttle[0]))) if v.armed else 0
    return mavlink.MAVLink_vfr_hud_message(ground, ground, _heading_cdeg(v) // 100, max(0, min(100, throttle)),
                                           alt, -vel[2])


def extended_sys_state(v: Vehicle) -> Any:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_MC, v.landed_state())


def home_position(v: Vehicle) -> Any | None:
    if v.home is None:
        return None
    h = v.home_ned_m
    nan = float("nan")
    return mavlink.MAVLink_home_position_message(
        v.home.lat_e7, v.home.lon_e7, int(round(v.home.alt_amsl_m * 1000)), h[0], h[1], h[2],
        [nan, nan, nan, nan], 0.0, 0.0, 0.0, time_usec(v))


def gps_global_origin(v: Vehicle) -> Any | None:
    if v.origin is None:
        return None
    return mavlink.MAVLink_gps_global_origin_message(v.origin.lat_e7, v.origin.lon_e7,
                                                     int(round(v.origin.alt_amsl_m * 1000)), time_usec(v))


def battery_status(v: Vehicle) -> Any:
    cell_mv = BATTERY_VOLTAGE_MV // BATTERY_CELLS
    voltages = [cell_mv] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
    return mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_UNKNOWN,
                                                  mavlink.MAV_BATTERY_TYPE_LIPO, 32767, voltages, -1, -1, -1, 100)


def ekf_status_report(v: Vehicle) -> Any:
    flags = _EKF_GOOD if v.position_ok else _EKF_ATTITUDE_ONLY
    return mavlink.MAVLink_ekf_status_report_message(flags, 0.02, 0.02, 0.02, 0.02, 0.0)


def position_target_local_ned(v: Vehicle) -> Any | None:
    if v.mode != Mode.GUIDED:
        return None
    g = v.guided
    mask = SUBMODE_REPORT_MASK[g.submode]
    # TakeOff reports ModeGuided::get_target_pos(), which the take-off (auto_takeoff's own target) leaves
    # unset: zeros, as the reference recording shows throughout a GUIDED take-off
    pos = v.guided_pos_report_ned_m if g.submode in (GuidedSubmode.POS, GuidedSubmode.POSVELACCEL) else np.zeros(3)
    vel = g.velocity_ned_mps if g.submode in (GuidedSubmode.VELACCEL, GuidedSubmode.POSVELACCEL) else np.zeros(3)
    acc = g.accel_ned_mpss if g.submode != GuidedSubmode.POS and g.submode != GuidedSubmode.TAKEOFF else np.zeros(3)
    return mavlink.MAVLink_position_target_local_ned_message(
        time_boot_ms(v), mavlink.MAV_FRAME_LOCAL_NED, mask, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2],
        acc[0], acc[1], acc[2], 0.0, 0.0)


def position_target_global_int(v: Vehicle) -> Any | None:
    target = v.wp_target_ned_m
    if target is None or v.origin is None or not v.armed:
        return None
    lat, lon, alt_m = v.global_from_ned(target)
    return mavlink.MAVLink_position_target_global_int_message(
        time_boot_ms(v), mavlink.MAV_FRAME_GLOBAL, 0xFDF8, lat, lon, alt_m, 0, 0, 0, 0, 0, 0, 0, 0)


def wind(v: Vehicle) -> Any:
    speed = 0.0 if v.params.get("SIM_WIND_FORCE") > 0 else v.params.get("SIM_WIND_SPD")
    return mavlink.MAVLink_wind_message(v.params.get("SIM_WIND_DIR") % 360.0, speed, 0.0)


def system_time(v: Vehicle) -> Any:
    unix_us = (SIM_EPOCH_UNIX_S * 1_000_000 + time_usec(v)) if v.gps_fix else 0
    return mavlink.MAVLink_system_time_message(unix_us, time_boot_ms(v))


def mission_current(v: Vehicle) -> Any:
    """GCS_MAVLINK::send_mission_current: total excludes home; mission_state from GCS_MAVLINK::mission_state
    (NO_MISSION without items, ACTIVE running, COMPLETE after the last item, else NOT_STARTED); mission_mode
    1 in a mode that runs the mission (Mode::requires_mission(): AUTO), else 0."""
    m = v.mission
    items = len(m.items)
    if m.paused and v.mode == Mode.AUTO:
        state = mavlink.MISSION_STATE_PAUSED  # GCS_MAVLINK_Copter::mission_state: mode_auto.paused()
    elif items <= 1:
        state = mavlink.MISSION_STATE_NO_MISSION
    elif m.complete:
        state = mavlink.MISSION_STATE_COMPLETE
    elif m.active:
        state = mavlink.MISSION_STATE_ACTIVE
    else:
        state = mavlink.MISSION_STATE_NOT_STARTED
    mission_mode = 1 if v.mode in MISSION_MODES else 0
    return mavlink.MAVLink_mission_current_message(m.current_seq, max(items - 1, 0), state, mission_mode)


def attitude_quaternion(v: Vehicle) -> Any:
    """GCS_MAVLINK::send_attitude_quaternion: body-to-NED quaternion (w, x, y, z), body rates, no offset."""
    w, x, y, z = (float(c) for c in v.sim.quaternion[0])
    p, q, r = (float(c) for c in v.rates_body_radps)
    return mavlink.MAVLink_attitude_quaternion_message(time_boot_ms(v), w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0])


def nav_controller_output(v: Vehicle) -> Any:
    """GCS_MAVLINK_Copter::send_nav_controller_output: the attitude controller's target roll/pitch (deg) and
    yaw as nav_bearing (deg), bearing (deg) and distance (m) to the waypoint of modes that have one (0 in
    the others, as Mode::wp_bearing()/wp_distance() default to), altitude error (m, target above the vehicle
    positive; 0 while the vertical axis is velocity-controlled). xtrack_error: 0 (no path-line tracking here)."""
    roll, pitch, yaw = (math.degrees(float(a)) for a in v.sim.target_attitude_rad[0])
    pos = v.position_ned_m
    wp = v.wp_target_ned_m if v.armed else None
    bearing, dist = 0, 0
    if wp is not None:
        dn, de = float(wp[0] - pos[0]), float(wp[1] - pos[1])
        dist = min(int(math.hypot(dn, de)), 65535)
        bearing = int(round(math.degrees(math.atan2(de, dn)))) % 360 if dist > 0 else 0
    target_down = float(v.sim.target_position_ned_m[0][2]) if v.armed else math.nan
    alt_error = float(pos[2] - target_down) if math.isfinite(target_down) else 0.0
    nav_bearing = int(round(yaw))
    nav_bearing = nav_bearing - 360 if nav_bearing > 180 else nav_bearing
    return mavlink.MAVLink_nav_controller_output_message(roll, pitch, nav_bearing, bearing, dist, alt_error, 0.0, 0.0)


def vibration(v: Vehicle) -> Any:
    """VIBRATION (GCS_MAVLINK::send_vibration): the simulated airframe is a rigid body with ideal rotors and no
    IMU noise, so there is no vibration to report: levels 0 m/s/s and no accelerometer clipping (labelled,
    like the battery)."""
    return mavlink.MAVLink_vibration_message(time_usec(v), 0.0, 0.0, 0.0, 0, 0, 0)


PWM_MIN_US, PWM_MAX_US = 1000, 2000  # MOT_PWM_MIN/MAX as SITL uses them


def servo_output_raw(v: Vehicle) -> Any:
    """SERVO_OUTPUT_RAW (port 0): servo1..8 are the eight motors in the simulator's rotor order (not
    ArduPilot's OCTA motor numbering), PWM linear in the commanded rotor speed (1000 µs stopped, 2000 µs at
    the maximum speed); servo9..16 are not outputs here (0, as ArduPilot reports unused channels)."""
    w_max = float(v.sim.airframe["rotor_speed_max_radps"])
    cmd = v.sim.rotor_command_radps[0]
    pwm = [int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * min(max(float(w) / w_max, 0.0), 1.0)))
           for w in cmd[:8]]
    return mavlink.MAVLink_servo_output_raw_message(time_usec(v) & 0xFFFFFFFF, 0, *pwm, *([0] * 8))


def rc_channels(v: Vehicle) -> Any:
    """RC_CHANNELS (GCS_MAVLINK::send_rc_channels): the receiver's channel count (SITL's 16), each channel's
    input with overrides applied, rssi 255 (no RSSI source)."""
    from sim_bridge.endpoint.rc import RC_CHANNELS

    return mavlink.MAVLink_rc_channels_message(time_boot_ms(v), RC_CHANNELS, *v.rc_channels(), 255)


def timesync_request(v: Vehicle) -> Any:
    return mavlink.MAVLink_timesync_message(0, int(round(v.time_s * 1e9)))


def autopilot_version(v: Vehicle) -> Any:
    return mavlink.MAVLink_autopilot_version_message(
        AUTOPILOT_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, list(b"simbrdg1"), [0] * 8, [0] * 8, 0, 0,
        0x53494D42524447, list(b"sim-bridge\0\0\0\0\0\0\0\0"))


Builder = Callable[[Vehicle], Any]

# every message the endpoint can stream (SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM / REQUEST_MESSAGE)
BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    mavlink.MAVLINK_MSG_ID_WIND: wind,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    mavlink.MAVLINK_MSG_ID_VIBRATION: vibration,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: rc_channels,
}

# REQUEST_DATA_STREAM groups (ArduCopter GCS_Mavlink.cpp STREAM_*_msgs), restricted to what is simulated
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
                                              mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                                              mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                                              mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mavlink.MAVLINK_MSG_ID_RC_CHANNELS),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: (),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_WIND, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
                                     mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
                                     mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                                     mavlink.MAVLINK_MSG_ID_VIBRATION),
}
