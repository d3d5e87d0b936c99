"""The ArduPilot Copter 4.x-style autopilot cascade, compiled.

Two layers, as ArduPilot keeps them (AP_Math/control.cpp vs AC_PosControl / AC_AttitudeControl):

* pure shaping maths — stateless functions with dt explicit: ``sqrt_controller``, ``inv_sqrt_controller``,
  ``stopping_distance``, ``shape_accel``, ``shape_vel_accel``, ``shape_pos_vel_accel`` (1-D and xy),
  ``update_pos_vel_accel``, ``limit_accel_xy``, ``accel_to_lean_angles``;
* the stateful cascade — ``position_update`` (position P through the sqrt controller, velocity PID with a
  real integrator, acceleration -> lean angles, altitude P -> climb rate -> vertical acceleration target;
  runs at SIM_POS_RATE_HZ) and ``attitude_update`` (vertical acceleration PID -> throttle with hover scaling
  and tilt boost, attitude input shaping, attitude P through the sqrt controller, body-rate PID, motor mix;
  runs at SIM_ATT_RATE_HZ). They read and write one vehicle's controller-state row (layout ``C_*``) and
  read the target row (``T_*``) and the parameter vector (SI, ``params.PARAM_NAMES`` order).

Frames: NED, FRD, radians, SI. ArduPilot works in NEU centimetres; the maths is the same with z flipped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bridge.params import PARAM_INDEX
from sim_bridge.physics import (
    LIMIT_RP,
    LIMIT_THR_HIGH,
    LIMIT_THR_LOW,
    LIMIT_YAW,
    X_POS,
    X_QUAT,
    X_RATE,
    X_VEL,
    allocate,
)

# numba's cache of the functions below is keyed on this file only; they also compile in code and constants of
# these files, whose digest is kept here so that editing them invalidates the cache (checked by the tests).
KERNEL_SOURCE_FILES = ("physics.py", "params.py")
KERNEL_SOURCES_SHA256 = "13da3cfe8f4b9b810e9c0f99767396e54f02d1a214ac03d3f7cfbbaed56926a9"

# ---- parameter vector indices (SI values) ----
P_PSC_POSXY_P = PARAM_INDEX["PSC_POSXY_P"]
P_PSC_VELXY_P = PARAM_INDEX["PSC_VELXY_P"]
P_PSC_VELXY_I = PARAM_INDEX["PSC_VELXY_I"]
P_PSC_VELXY_D = PARAM_INDEX["PSC_VELXY_D"]
P_PSC_VELXY_IMAX = PARAM_INDEX["PSC_VELXY_IMAX"]
P_PSC_VELXY_FF = PARAM_INDEX["PSC_VELXY_FF"]
P_PSC_VELXY_FLTE = PARAM_INDEX["PSC_VELXY_FLTE"]
P_PSC_VELXY_FLTD = PARAM_INDEX["PSC_VELXY_FLTD"]
P_PSC_JERK_XY = PARAM_INDEX["PSC_JERK_XY"]
P_PSC_POSZ_P = PARAM_INDEX["PSC_POSZ_P"]
P_PSC_VELZ_P = PARAM_INDEX["PSC_VELZ_P"]
P_PSC_VELZ_I = PARAM_INDEX["PSC_VELZ_I"]
P_PSC_VELZ_IMAX = PARAM_INDEX["PSC_VELZ_IMAX"]
P_PSC_ACCZ_P = PARAM_INDEX["PSC_ACCZ_P"]
P_PSC_ACCZ_I = PARAM_INDEX["PSC_ACCZ_I"]
P_PSC_ACCZ_D = PARAM_INDEX["PSC_ACCZ_D"]
P_PSC_ACCZ_IMAX = PARAM_INDEX["PSC_ACCZ_IMAX"]
P_PSC_ACCZ_FLTE = PARAM_INDEX["PSC_ACCZ_FLTE"]
P_PSC_JERK_Z = PARAM_INDEX["PSC_JERK_Z"]
P_ATC_ANG_RLL_P = PARAM_INDEX["ATC_ANG_RLL_P"]
P_ATC_ANG_PIT_P = PARAM_INDEX["ATC_ANG_PIT_P"]
P_ATC_ANG_YAW_P = PARAM_INDEX["ATC_ANG_YAW_P"]
P_ATC_ACCEL_R_MAX = PARAM_INDEX["ATC_ACCEL_R_MAX"]
P_ATC_ACCEL_P_MAX = PARAM_INDEX["ATC_ACCEL_P_MAX"]
P_ATC_ACCEL_Y_MAX = PARAM_INDEX["ATC_ACCEL_Y_MAX"]
P_ATC_INPUT_TC = PARAM_INDEX["ATC_INPUT_TC"]
P_ATC_RATE_FF_ENAB = PARAM_INDEX["ATC_RATE_FF_ENAB"]
P_ATC_RATE_R_MAX = PARAM_INDEX["ATC_RATE_R_MAX"]
P_ATC_RATE_P_MAX = PARAM_INDEX["ATC_RATE_P_MAX"]
P_ATC_RATE_Y_MAX = PARAM_INDEX["ATC_RATE_Y_MAX"]
P_ATC_SLEW_YAW = PARAM_INDEX["ATC_SLEW_YAW"]
P_ATC_RAT_RLL_P = PARAM_INDEX["ATC_RAT_RLL_P"]
P_ATC_RAT_RLL_I = PARAM_INDEX["ATC_RAT_RLL_I"]
P_ATC_RAT_RLL_D = PARAM_INDEX["ATC_RAT_RLL_D"]
P_ATC_RAT_RLL_IMAX = PARAM_INDEX["ATC_RAT_RLL_IMAX"]
P_ATC_RAT_RLL_FLTD = PARAM_INDEX["ATC_RAT_RLL_FLTD"]
P_ATC_RAT_PIT_P = PARAM_INDEX["ATC_RAT_PIT_P"]
P_ATC_RAT_PIT_I = PARAM_INDEX["ATC_RAT_PIT_I"]
P_ATC_RAT_PIT_D = PARAM_INDEX["ATC_RAT_PIT_D"]
P_ATC_RAT_PIT_IMAX = PARAM_INDEX["ATC_RAT_PIT_IMAX"]
P_ATC_RAT_PIT_FLTD = PARAM_INDEX["ATC_RAT_PIT_FLTD"]
P_ATC_RAT_YAW_P = PARAM_INDEX["ATC_RAT_YAW_P"]
P_ATC_RAT_YAW_I = PARAM_INDEX["ATC_RAT_YAW_I"]
P_ATC_RAT_YAW_IMAX = PARAM_INDEX["ATC_RAT_YAW_IMAX"]
P_ATC_RAT_YAW_FLTE = PARAM_INDEX["ATC_RAT_YAW_FLTE"]
P_ANGLE_MAX = PARAM_INDEX["ANGLE_MAX"]
P_WPNAV_SPEED = PARAM_INDEX["WPNAV_SPEED"]
P_WPNAV_ACCEL = PARAM_INDEX["WPNAV_ACCEL"]
P_WPNAV_SPEED_UP = PARAM_INDEX["WPNAV_SPEED_UP"]
P_WPNAV_SPEED_DN = PARAM_INDEX["WPNAV_SPEED_DN"]
P_WPNAV_ACCEL_Z = PARAM_INDEX["WPNAV_ACCEL_Z"]
P_MOT_THST_HOVER = PARAM_INDEX["MOT_THST_HOVER"]
P_MOT_SPIN_ARM = PARAM_INDEX["MOT_SPIN_ARM"]
P_MOT_SPIN_MIN = PARAM_INDEX["MOT_SPIN_MIN"]

# ---- derived constants appended to the parameter vector (see derived_constants) ----
D_BASE = len(PARAM_INDEX)
D_A_VXY_E = D_BASE  # low-pass coefficients at the loop's own period
D_A_VXY_D = D_BASE + 1
D_A_AZ_E = D_BASE + 2
D_A_RLL_D = D_BASE + 3
D_A_PIT_D = D_BASE + 4
D_A_YAW_E = D_BASE + 5
N_DERIVED = 6

# ---- controller state row ----
C_POS_T = 0  # (3) shaped position target, m NED (ArduPilot _pos_target)
C_VEL_D = 3  # (3) shaped desired velocity (_vel_desired)
C_ACC_D = 6  # (3) shaped desired acceleration (_accel_desired)
C_VEL_T = 9  # (3) velocity target = P correction + desired (_vel_target)
C_ACC_T = 12  # (3) acceleration target after the velocity PID and limits (_accel_target)
C_VXY_I = 15  # (2) velocity-xy integrator, m/s^2
C_VXY_E = 17  # (2) filtered velocity error
C_VXY_DRV = 19  # (2) filtered derivative of the velocity error
C_VXY_LIM = 21  # (2) direction the acceleration was limited in last update (anti-windup)
C_VZ_I = 23  # climb-rate integrator, m/s^2
C_AZ_I = 24  # vertical-acceleration integrator, throttle fraction
C_AZ_E = 25  # filtered vertical-acceleration error (up positive), m/s^2
C_AZ_ELAST = 26  # previous filtered error (for the D term)
C_THR = 27  # throttle before tilt boost (thrust fraction of maximum)
C_ROLL_D = 28  # desired roll from the position loop, rad
C_PITCH_D = 29  # desired pitch
C_YAW_D = 30  # desired yaw
C_ATT_T = 31  # (3) attitude target (shaped) roll, pitch, yaw
C_ATT_RT = 34  # (3) attitude target Euler rates (shaped), rad/s
C_RATE_I = 37  # (3) rate-PID integrators (output fraction)
C_RATE_E = 40  # (3) filtered rate errors
C_RATE_DRV = 43  # (3) filtered derivatives
C_RATE_T = 46  # (3) body-rate targets, rad/s
C_OUT = 49  # (4) roll, pitch, yaw outputs (fraction of full differential), boosted throttle
C_MIX_FLAGS = 53  # motor-limit flags of the last mix
C_FIRST = 54  # 1 right after a reset: the inner-loop filters start from their input
C_FIRST_POS = 55  # the same for the position/velocity loop
C_ATT_SC = 56  # (6) sin, cos of half of each attitude-target angle, advanced incrementally (see attitude_update)
NC = 62

# ---- target row ----
T_POS = 0  # (3) commanded position, NaN on velocity-controlled axes
T_VEL = 3  # (3) commanded velocity (feed-forward when the position is given)
T_ACC = 6  # (3) commanded acceleration feed-forward
T_YAW = 9  # commanded heading, rad (NaN: none)
T_YAW_RATE = 10  # commanded yaw rate, rad/s (NaN: none)
NT = 11

# ArduPilot's fixed attitude-controller acceleration clamp for the angle P stage (AC_AttitudeControl.h)
_ACCEL_RP_CONTROLLER_MIN_RADSS = math.radians(40.0)
_ACCEL_RP_CONTROLLER_MAX_RADSS = math.radians(720.0)
_ACCEL_Y_CONTROLLER_MIN_RADSS = math.radians(10.0)
_ACCEL_Y_CONTROLLER_MAX_RADSS = math.radians(120.0)
_ANGLE_BOOST_MIN_COS = 0.5  # ArduPilot caps the tilt compensation of the throttle (AP_MotorsMulticopter)


# =====================================================================================================
# Pure shaping maths (stateless, dt explicit)
# =====================================================================================================

@njit(cache=True, error_model="numpy", inline="always")
def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """ArduPilot's sqrt_controller: linear (error*p) while |error| <= lim/p^2, else
    sign * sqrt(2 lim (|error| - lim/(2p^2))); with p = 0, sign * sqrt(2 lim |error|); with lim <= 0 plain
    error*p. Clamped to |error|/dt when dt > 0 so that one step never overshoots.
    """
    if second_ord_lim <= 0.0:
        out = error * p
    elif p == 0.0:
        out = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error != 0.0 else 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            out = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear_dist))
        elif error < -linear_dist:
            out = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear_dist))
        else:
            out = error * p
    if dt > 0.0:
        lim = abs(error) / dt
        out = min(lim, max(-lim, out))
    return out


@njit(cache=True, error_model="numpy")
def sqrt_controller_xy(ex: float, ey: float, p: float, second_ord_lim: float, dt: float) -> tuple[float, float]:
    """sqrt_controller applied to the length of a 2-D error, direction kept."""
    length = math.sqrt(ex * ex + ey * ey)
    if length <= 0.0:
        return 0.0, 0.0
    out = sqrt_controller(length, p, second_ord_lim, dt)
    return ex * out / length, ey * out / length


@njit(cache=True, error_model="numpy")
def inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """The error at which sqrt_controller(error, p, d_max) returns ``output`` (ArduPilot's inverse)."""
    if d_max > 0.0 and p == 0.0:
        return output * output / (2.0 * d_max)
    if d_max <= 0.0 and p != 0.0:
        return output / p
    if d_max <= 0.0 and p == 0.0:
        return 0.0
    linear_velocity = d_max / p
    if abs(output) < linear_velocity:
        return output / p
    linear_dist = d_max / (p * p)
    stop = 0.5 * linear_dist + output * output / (2.0 * d_max)
    return stop if output > 0.0 else -stop


@njit(cache=True, error_model="numpy")
def stopping_distance(velocity: float, p: float, accel_max: float) -> float:
    """Distance the sqrt-controller deceleration path needs from ``velocity``: v/p if v < a/p, else
    a/(2p^2) + v^2/(2a) (signed like velocity)."""
    return inv_sqrt_controller(velocity, p, accel_max)


@njit(cache=True, error_model="numpy")
def shape_accel(accel_input: float, accel: float, jerk_max: float, dt: float) -> float:
    """Move accel towards accel_input by at most jerk_max*dt; returns the new accel."""
    if dt <= 0.0:
        return accel
    d = accel_input - accel
    step = jerk_max * dt
    return accel + min(step, max(-step, d))


@njit(cache=True, error_model="numpy")
def shape_vel_accel(vel_input: float, accel_input: float, vel: float, accel: float, accel_min: float,
                    accel_max: float, jerk_max: float, dt: float, limit_total: bool) -> float:
    """Jerk-limited acceleration that takes vel to vel_input (1-D); returns the new accel."""
    vel_error = vel_input - vel
    kpa = jerk_max / accel_max if vel_error > 0.0 else jerk_max / (-accel_min)
    accel_target = sqrt_controller(vel_error, kpa, jerk_max, dt)
    accel_target = min(accel_max, max(accel_min, accel_target)) + accel_input
    if limit_total:
        accel_target = min(accel_max, max(accel_min, accel_target))
    return shape_accel(accel_target, accel, jerk_max, dt)


@njit(cache=True, error_model="numpy")
def shape_pos_vel_accel(pos_input: float, vel_input: float, accel_input: float, pos: float, vel: float,
                        accel: float, vel_min: float, vel_max: float, accel_min: float, accel_max: float,
                        jerk_max: float, dt: float, limit_total: bool) -> float:
    """Jerk-limited acceleration that takes (pos, vel) to (pos_input, vel_input) (1-D); returns new accel.
    The position correction uses sqrt_controller(e, 0.5 jerk/accel, 0.5 accel), clamped to [vel_min, vel_max]."""
    pos_error = pos_input - pos
    if pos_error > 0.0:
        accel_tc_max = -0.5 * accel_min
        kpv = 0.5 * jerk_max / (-accel_min)
    else:
        accel_tc_max = 0.5 * accel_max
        kpv = 0.5 * jerk_max / accel_max
    vel_target = sqrt_controller(pos_error, kpv, accel_tc_max, dt)
    vel_target = min(vel_max, max(vel_min, vel_target)) + vel_input
    if limit_total:
        vel_target = min(vel_max, max(vel_min, vel_target))
    return shape_vel_accel(vel_target, accel_input, vel, accel, accel_min, accel_max, jerk_max, dt, limit_total)


@njit(cache=True, error_model="numpy")
def shape_vel_accel_xy(vix: float, viy: float, aix: float, aiy: float, vx: float, vy: float, ax: float,
                       ay: float, accel_max: float, jerk_max: float, dt: float,
                       limit_total: bool) -> tuple[float, float]:
    """2-D shape_vel_accel: the correction is limited keeping 1/sqrt(2) of accel_max for the cross-track
    component (ArduPilot's cornering rule); the change of acceleration is limited to jerk_max*dt."""
    kpa = jerk_max / accel_max
    tx, ty = sqrt_controller_xy(vix - vx, viy - vy, kpa, jerk_max, dt)
    vin = math.sqrt(vix * vix + viy * viy)
    if vin <= 0.0:
        tx, ty = _limit_length(tx, ty, accel_max)
    else:
        ux, uy = vix / vin, viy / vin
        a_dir = ux * tx + uy * ty
        cx, cy = tx - ux * a_dir, ty - uy * a_dir
        if a_dir * a_dir <= cx * cx + cy * cy:
            tx, ty = _limit_length(tx, ty, accel_max)
        else:
            cx, cy = _limit_length(cx, cy, accel_max / math.sqrt(2.0))
            a_max_dir = math.sqrt(max(0.0, accel_max * accel_max - cx * cx - cy * cy))
            a_dir = min(a_max_dir, max(-a_max_dir, a_dir))
            tx, ty = cx + ux * a_dir, cy + uy * a_dir
    tx += aix
    ty += aiy
    if limit_total:
        tx, ty = _limit_length(tx, ty, accel_max)
    dx, dy = _limit_length(tx - ax, ty - ay, jerk_max * dt)
    return ax + dx, ay + dy


@njit(cache=True, error_model="numpy")
def shape_pos_vel_accel_xy(pix: float, piy: float, vix: float, viy: float, aix: float, aiy: float, px: float,
                           py: float, vx: float, vy: float, ax: float, ay: float, vel_max: float,
                           accel_max: float, jerk_max: float, dt: float, limit_total: bool) -> tuple[float, float]:
    """2-D shape_pos_vel_accel (kinematic shaping of a horizontal position target); returns new accel."""
    kpv = 0.5 * jerk_max / accel_max
    accel_tc_max = 0.5 * accel_max  # reduced braking acceleration leaves room for cornering
    tx, ty = sqrt_controller_xy(pix - px, piy - py, kpv, accel_tc_max, dt)
    if vel_max > 0.0:
        tx, ty = _limit_length(tx, ty, vel_max)
    tx += vix
    ty += viy
    if limit_total:
        tx, ty = _limit_length(tx, ty, vel_max)
    return shape_vel_accel_xy(tx, ty, aix, aiy, vx, vy, ax, ay, accel_max, jerk_max, dt, limit_total)


@njit(cache=True, error_model="numpy")
def update_pos_vel_accel(pos: float, vel: float, accel: float, dt: float) -> tuple[float, float]:
    """Advance a kinematic state by dt at constant acceleration; returns (pos, vel)."""
    return pos + vel * dt + 0.5 * accel * dt * dt, vel + accel * dt


@njit(cache=True, error_model="numpy")
def limit_accel_xy(vx: float, vy: float, ax: float, ay: float, accel_max: float) -> tuple[float, float, bool]:
    """Limit |a| to accel_max keeping the cross-track part first (ArduPilot's limit_accel_xy).
    Returns (ax, ay, limited)."""
    if accel_max <= 0.0 or ax * ax + ay * ay <= accel_max * accel_max:
        return ax, ay, False
    vn = math.sqrt(vx * vx + vy * vy)
    if vn <= 0.0:
        ax, ay = _limit_length(ax, ay, accel_max)
        return ax, ay, True
    ux, uy = vx / vn, vy / vn
    a_dir = ux * ax + uy * ay
    cx, cy = ax - ux * a_dir, ay - uy * a_dir
    cn = math.sqrt(cx * cx + cy * cy)
    if cn > accel_max:
        cx, cy = cx * accel_max / cn, cy * accel_max / cn
        a_dir = 0.0
    else:
        a_max_dir = math.sqrt(max(0.0, accel_max * accel_max - cn * cn))
        a_dir = min(a_max_dir, max(-a_max_dir, a_dir))
    return cx + ux * a_dir, cy + uy * a_dir, True


@njit(cache=True, error_model="numpy")
def accel_to_lean_angles(ax_ned: float, ay_ned: float, yaw: float, g: float) -> tuple[float, float]:
    """Horizontal NED acceleration -> (roll, pitch) at the given heading (ArduPilot's accel_to_lean_angles)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    a_fwd = ax_ned * cy + ay_ned * sy
    a_right = -ax_ned * sy + ay_ned * cy
    pitch = math.atan(-a_fwd / g)
    roll = math.atan(a_right * math.cos(pitch) / g)
    return roll, pitch


@njit(cache=True, error_model="numpy")
def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """First-order low-pass coefficient (1 = no filtering when cutoff_hz <= 0)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (dt + rc)


def derived_constants(p_si: np.ndarray, dt_pos: float, dt_att: float) -> np.ndarray:
    """The parameter vector with the derived constants the loops use appended (filter coefficients at each
    loop's period), so the compiled loops do not recompute them every step.

    :param p_si: parameters in SI, params.PARAM_NAMES order
    :param dt_pos: position/velocity loop period, s
    :param dt_att: attitude/rate loop period, s
    """
    out = np.empty(D_BASE + N_DERIVED)
    out[:D_BASE] = p_si
    out[D_A_VXY_E] = lowpass_alpha(p_si[P_PSC_VELXY_FLTE], dt_pos)
    out[D_A_VXY_D] = lowpass_alpha(p_si[P_PSC_VELXY_FLTD], dt_pos)
    out[D_A_AZ_E] = lowpass_alpha(p_si[P_PSC_ACCZ_FLTE], dt_att)
    out[D_A_RLL_D] = lowpass_alpha(p_si[P_ATC_RAT_RLL_FLTD], dt_att)
    out[D_A_PIT_D] = lowpass_alpha(p_si[P_ATC_RAT_PIT_FLTD], dt_att)
    out[D_A_YAW_E] = lowpass_alpha(p_si[P_ATC_RAT_YAW_FLTE], dt_att)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def _limit_length(x: float, y: float, max_len: float) -> tuple[float, float]:
    n = math.sqrt(x * x + y * y)
    if max_len > 0.0 and n > max_len:
        return x * max_len / n, y * max_len / n
    return x, y


# =====================================================================================================
# Stateful cascade (one vehicle's rows)
# =====================================================================================================

@njit(cache=True, error_model="numpy")
def controller_reset(c: np.ndarray, s: np.ndarray, roll: float, pitch: float, yaw: float,
                     throttle: float) -> None:
    """Zero integrators and filters; start the shaped trajectory at the vehicle's position and velocity.

    :param s: the vehicle's physics state row (physics.X_*)
    """
    for k in range(NC):
        c[k] = 0.0
    for k in range(3):
        c[C_POS_T + k] = s[X_POS + k]
        c[C_VEL_D + k] = s[X_VEL + k]
        c[C_VEL_T + k] = s[X_VEL + k]
    c[C_ROLL_D] = roll
    c[C_PITCH_D] = pitch
    c[C_YAW_D] = yaw
    c[C_ATT_T] = roll
    c[C_ATT_T + 1] = pitch
    c[C_ATT_T + 2] = yaw
    c[C_THR] = throttle
    c[C_FIRST] = 1.0
    c[C_FIRST_POS] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _filter_error(c: np.ndarray, i_err: int, i_drv: int, err: float, alpha_e: float, alpha_d: float, first: bool,
                  dt: float) -> None:
    """AC_PID's input stage: low-pass the error (FLTE) and its derivative (FLTD) in c[i_err], c[i_drv]."""
    if first:
        c[i_err] = err
        c[i_drv] = 0.0
    else:
        e_new = c[i_err] + alpha_e * (err - c[i_err])
        drv = (e_new - c[i_err]) / dt
        c[i_drv] += alpha_d * (drv - c[i_drv])
        c[i_err] = e_new


@njit(cache=True, error_model="numpy")
def position_update(c: np.ndarray, t: np.ndarray, s: np.ndarray, yaw: float, p: np.ndarray, g: float,
                    dt: float) -> None:
    """One run of the position/velocity loops (AC_PosControl update_xy_controller + update_z_controller),
    preceded by the kinematic shaping of the GUIDED target (input_pos_xyz / input_vel_accel).

    :param c: controller state row (updated)
    :param t: target row (a position target with a velocity is advanced along it, as GUIDED does)
    :param s: the vehicle's physics state row (position NED m, velocity NED m/s, ...; physics.X_*)
    :param yaw: vehicle heading, rad
    :param p: parameter vector, SI
    :param g: gravity, m/s^2
    :param dt: this loop's period, s
    """
    vmax = p[P_WPNAV_SPEED]
    amax = p[P_WPNAV_ACCEL]
    jerk = p[P_PSC_JERK_XY]
    v_up = p[P_WPNAV_SPEED_UP]
    v_dn = p[P_WPNAV_SPEED_DN]
    az_max = p[P_WPNAV_ACCEL_Z]
    jerk_z = p[P_PSC_JERK_Z]

    # GUIDED advances a position target along its own velocity / acceleration
    for k in range(3):
        if not math.isnan(t[T_POS + k]):
            t[T_POS + k], t[T_VEL + k] = update_pos_vel_accel(t[T_POS + k], t[T_VEL + k], t[T_ACC + k], dt)

    # advance the shaped trajectory (ArduPilot: update_pos_vel_accel_xy before shaping). While the last
    # acceleration was limited (tilt), the trajectory does not run further ahead in the limited direction:
    # it waits for the vehicle instead of building up an error that would be caught up with an overshoot.
    lx = c[C_VXY_LIM]
    ly = c[C_VXY_LIM + 1]
    dpx = c[C_VEL_D] * dt + 0.5 * c[C_ACC_D] * dt * dt
    dpy = c[C_VEL_D + 1] * dt + 0.5 * c[C_ACC_D + 1] * dt * dt
    dvx = c[C_ACC_D] * dt
    dvy = c[C_ACC_D + 1] * dt
    if lx != 0.0 or ly != 0.0:
        pex = c[C_POS_T] - s[X_POS]
        pey = c[C_POS_T + 1] - s[X_POS + 1]
        if dpx * lx + dpy * ly > 0.0 and pex * lx + pey * ly > 0.0:
            dpx = 0.0
            dpy = 0.0
        if dvx * lx + dvy * ly > 0.0 and c[C_VXY_E] * lx + c[C_VXY_E + 1] * ly > 0.0:
            dvx = 0.0
            dvy = 0.0
    c[C_POS_T] += dpx
    c[C_POS_T + 1] += dpy
    c[C_VEL_D] += dvx
    c[C_VEL_D + 1] += dvy
    c[C_POS_T + 2], c[C_VEL_D + 2] = update_pos_vel_accel(c[C_POS_T + 2], c[C_VEL_D + 2], c[C_ACC_D + 2], dt)

    # ---- horizontal shaping ----
    have_x = not math.isnan(t[T_POS])
    have_y = not math.isnan(t[T_POS + 1])
    if have_x and have_y:
        c[C_ACC_D], c[C_ACC_D + 1] = shape_pos_vel_accel_xy(
            t[T_POS], t[T_POS + 1], t[T_VEL], t[T_VEL + 1], t[T_ACC], t[T_ACC + 1],
            c[C_POS_T], c[C_POS_T + 1], c[C_VEL_D], c[C_VEL_D + 1], c[C_ACC_D], c[C_ACC_D + 1],
            vmax, amax, jerk, dt, False)
    elif not have_x and not have_y:
        vx, vy = _limit_length(t[T_VEL], t[T_VEL + 1], vmax)
        c[C_ACC_D], c[C_ACC_D + 1] = shape_vel_accel_xy(
            vx, vy, t[T_ACC], t[T_ACC + 1], c[C_VEL_D], c[C_VEL_D + 1], c[C_ACC_D], c[C_ACC_D + 1],
            amax, jerk, dt, False)
    else:  # one horizontal axis position-, the other velocity-controlled: shape each on its own
        for k in range(2):
            if not math.isnan(t[T_POS + k]):
                c[C_ACC_D + k] = shape_pos_vel_accel(
                    t[T_POS + k], t[T_VEL + k], t[T_ACC + k], c[C_POS_T + k], c[C_VEL_D + k], c[C_ACC_D + k],
                    -vmax, vmax, -amax, amax, jerk, dt, False)
            else:
                vk = min(vmax, max(-vmax, t[T_VEL + k]))
                c[C_ACC_D + k] = shape_vel_accel(vk, t[T_ACC + k], c[C_VEL_D + k], c[C_ACC_D + k],
                                                 -amax, amax, jerk, dt, False)

    # ---- horizontal position P (sqrt controller; error capped where the correction reaches vmax) ----
    kp = p[P_PSC_POSXY_P]
    ex = c[C_POS_T] - s[X_POS]
    ey = c[C_POS_T + 1] - s[X_POS + 1]
    err_max = inv_sqrt_controller(vmax, kp, amax)
    en = math.sqrt(ex * ex + ey * ey)
    if err_max > 0.0 and en > err_max:
        ex *= err_max / en
        ey *= err_max / en
        c[C_POS_T] = s[X_POS] + ex  # ArduPilot moves the target with the clipped error
        c[C_POS_T + 1] = s[X_POS + 1] + ey
    cvx, cvy = sqrt_controller_xy(ex, ey, kp, amax, dt)
    c[C_VEL_T] = cvx + c[C_VEL_D]
    c[C_VEL_T + 1] = cvy + c[C_VEL_D + 1]

    # ---- horizontal velocity PID (AC_PID_2D) with a real integrator, anti-windup and IMAX ----
    a_e = p[D_A_VXY_E]
    a_d = p[D_A_VXY_D]
    first = c[C_FIRST_POS] != 0.0
    c[C_FIRST_POS] = 0.0
    for k in range(2):
        _filter_error(c, C_VXY_E + k, C_VXY_DRV + k, c[C_VEL_T + k] - s[X_VEL + k], a_e, a_d, first, dt)
    di0 = c[C_VXY_E] * p[P_PSC_VELXY_I] * dt
    di1 = c[C_VXY_E + 1] * p[P_PSC_VELXY_I] * dt
    # do not let the integrator grow in the direction the output is limited in
    i_len = math.sqrt(c[C_VXY_I] ** 2 + c[C_VXY_I + 1] ** 2)
    ix = c[C_VXY_I] + di0
    iy = c[C_VXY_I + 1] + di1
    if di0 * c[C_VXY_LIM] + di1 * c[C_VXY_LIM + 1] > 0.0:
        ix, iy = _limit_length(ix, iy, i_len)
    ix, iy = _limit_length(ix, iy, p[P_PSC_VELXY_IMAX])
    c[C_VXY_I] = ix
    c[C_VXY_I + 1] = iy
    acc0 = (p[P_PSC_VELXY_P] * c[C_VXY_E] + ix + p[P_PSC_VELXY_D] * c[C_VXY_DRV]
            + p[P_PSC_VELXY_FF] * c[C_VEL_T] + c[C_ACC_D])
    acc1 = (p[P_PSC_VELXY_P] * c[C_VXY_E + 1] + iy + p[P_PSC_VELXY_D] * c[C_VXY_DRV + 1]
            + p[P_PSC_VELXY_FF] * c[C_VEL_T + 1] + c[C_ACC_D + 1])

    # ---- acceleration -> lean angles, limited by ANGLE_MAX ----
    angle_max = p[P_ANGLE_MAX]
    a_tilt_max = g * math.tan(angle_max)
    ax, ay, limited = limit_accel_xy(c[C_VEL_D], c[C_VEL_D + 1], acc0, acc1, a_tilt_max)
    if limited:
        c[C_VXY_LIM] = acc0
        c[C_VXY_LIM + 1] = acc1
    else:
        c[C_VXY_LIM] = 0.0
        c[C_VXY_LIM + 1] = 0.0
    c[C_ACC_T] = ax
    c[C_ACC_T + 1] = ay
    roll, pitch = accel_to_lean_angles(ax, ay, yaw, g)
    c[C_ROLL_D] = min(angle_max, max(-angle_max, roll))
    c[C_PITCH_D] = min(angle_max, max(-angle_max, pitch))

    # ---- vertical: shaping, altitude P (sqrt controller), climb-rate PI -> acceleration target ----
    if not math.isnan(t[T_POS + 2]):
        c[C_ACC_D + 2] = shape_pos_vel_accel(
            t[T_POS + 2], t[T_VEL + 2], t[T_ACC + 2], c[C_POS_T + 2], c[C_VEL_D + 2], c[C_ACC_D + 2],
            -v_up, v_dn, -az_max, az_max, jerk_z, dt, False)
    else:
        vz = min(v_dn, max(-v_up, t[T_VEL + 2]))
        c[C_ACC_D + 2] = shape_vel_accel(vz, t[T_ACC + 2], c[C_VEL_D + 2], c[C_ACC_D + 2], -az_max, az_max,
                                         jerk_z, dt, False)
    kpz = p[P_PSC_POSZ_P]
    ez = c[C_POS_T + 2] - s[X_POS + 2]
    ez_lo = -inv_sqrt_controller(v_up, kpz, az_max)
    ez_hi = inv_sqrt_controller(v_dn, kpz, az_max)
    if ez < ez_lo or ez > ez_hi:
        ez = min(ez_hi, max(ez_lo, ez))
        c[C_POS_T + 2] = s[X_POS + 2] + ez
    c[C_VEL_T + 2] = sqrt_controller(ez, kpz, az_max, dt) + c[C_VEL_D + 2]
    evz = c[C_VEL_T + 2] - s[X_VEL + 2]
    thr_lim = c[C_MIX_FLAGS]
    # NED: a negative acceleration (up) needs more thrust; stop integrating into a throttle limit
    dvi = evz * p[P_PSC_VELZ_I] * dt
    blocked = ((int(thr_lim) & LIMIT_THR_HIGH) != 0 and dvi < 0.0) or ((int(thr_lim) & LIMIT_THR_LOW) != 0
                                                                        and dvi > 0.0)
    if not blocked:
        c[C_VZ_I] = min(p[P_PSC_VELZ_IMAX], max(-p[P_PSC_VELZ_IMAX], c[C_VZ_I] + dvi))
    c[C_ACC_T + 2] = p[P_PSC_VELZ_P] * evz + c[C_VZ_I] + c[C_ACC_D + 2]


@njit(cache=True, error_model="numpy", inline="always")
def _rate_pid(c: np.ndarray, k: int, target: float, meas: float, kp: float, ki: float, kd: float, imax: float,
              alpha_e: float, alpha_d: float, limited: bool, first: bool, dt: float) -> float:
    """AC_PID for one body axis; integrator frozen while the mixer is limited unless it would shrink."""
    _filter_error(c, C_RATE_E + k, C_RATE_DRV + k, target - meas, alpha_e, alpha_d, first, dt)
    e = c[C_RATE_E + k]
    i = c[C_RATE_I + k]
    if not limited or (i > 0.0 and e < 0.0) or (i < 0.0 and e > 0.0):
        i = min(imax, max(-imax, i + e * ki * dt))
    c[C_RATE_I + k] = i
    return kp * e + i + kd * c[C_RATE_DRV + k]


@njit(cache=True, error_model="numpy")
def attitude_update(c: np.ndarray, t: np.ndarray, s: np.ndarray, accel_z_ned: float, p: np.ndarray, dt: float,
                    refresh: bool, thrust_max_n: float,
                    tau_scale: np.ndarray, mix: np.ndarray, f_min: float, f_max: float, k_thrust: float,
                    omega_out: np.ndarray) -> None:
    """One run of the inner loops: vertical-acceleration PID -> throttle, attitude input shaping, attitude P
    (sqrt controller) -> body-rate targets, rate PID -> roll/pitch/yaw outputs, motor mix -> rotor speeds.

    :param s: the vehicle's physics state row (attitude quaternion, body rates; physics.X_*)
    :param accel_z_ned: measured kinematic vertical acceleration, NED, m/s^2
    :param refresh: recompute the attitude target's trigonometry from scratch (the position loop ran)
    :param thrust_max_n: total thrust at full throttle
    :param tau_scale: (3,) body torque (N m) of a full (1.0) roll / pitch / yaw output
    :param mix: (8, 4) allocation matrix
    :param f_min: rotor thrust floor in flight, N
    :param f_max: rotor thrust ceiling, N
    :param omega_out: (8,) rotor speed commands (written)
    """
    first = c[C_FIRST] != 0.0
    flags = int(c[C_MIX_FLAGS])

    # ---- vertical acceleration PID -> throttle around the hover throttle ----
    err_up = -(c[C_ACC_T + 2] - accel_z_ned)
    if first:
        c[C_AZ_E] = err_up
        c[C_AZ_ELAST] = err_up
    else:
        c[C_AZ_ELAST] = c[C_AZ_E]
        c[C_AZ_E] += p[D_A_AZ_E] * (err_up - c[C_AZ_E])
    e = c[C_AZ_E]
    di = e * p[P_PSC_ACCZ_I] * dt
    if not (((flags & LIMIT_THR_HIGH) != 0 and di > 0.0) or ((flags & LIMIT_THR_LOW) != 0 and di < 0.0)):
        c[C_AZ_I] = min(p[P_PSC_ACCZ_IMAX], max(-p[P_PSC_ACCZ_IMAX], c[C_AZ_I] + di))
    thr = (p[P_MOT_THST_HOVER] + p[P_PSC_ACCZ_P] * e + c[C_AZ_I]
           + p[P_PSC_ACCZ_D] * (e - c[C_AZ_ELAST]) / dt)
    thr = min(1.0, max(0.0, thr))
    c[C_THR] = thr
    q1, q2 = s[X_QUAT + 1], s[X_QUAT + 2]
    cos_tilt = max(_ANGLE_BOOST_MIN_COS, 1.0 - 2.0 * (q1 * q1 + q2 * q2))  # body z . earth z = cos(roll)cos(pitch)
    thr_boost = min(1.0, thr / cos_tilt)

    # ---- yaw target ----
    if not math.isnan(t[T_YAW_RATE]):
        c[C_YAW_D] = wrap_pi(c[C_YAW_D] + t[T_YAW_RATE] * dt)
    elif not math.isnan(t[T_YAW]):
        c[C_YAW_D] = t[T_YAW]

    # ---- attitude input shaping (input_euler_angle_roll_pitch_yaw with ATC_INPUT_TC) ----
    tc = p[P_ATC_INPUT_TC]
    shaping = p[P_ATC_RATE_FF_ENAB] > 0.5 and tc > 0.0
    desired0 = c[C_ROLL_D]
    desired1 = c[C_PITCH_D]
    desired2 = c[C_YAW_D]
    acc_max0 = p[P_ATC_ACCEL_R_MAX]
    acc_max1 = p[P_ATC_ACCEL_P_MAX]
    acc_max2 = p[P_ATC_ACCEL_Y_MAX]
    rmax0 = p[P_ATC_RATE_R_MAX]
    rmax1 = p[P_ATC_RATE_P_MAX]
    rmax2 = p[P_ATC_RATE_Y_MAX] if p[P_ATC_RATE_Y_MAX] > 0.0 else p[P_ATC_SLEW_YAW]
    for k in range(3):
        desired = desired0 if k == 0 else (desired1 if k == 1 else desired2)
        acc_max = acc_max0 if k == 0 else (acc_max1 if k == 1 else acc_max2)
        rmax = rmax0 if k == 0 else (rmax1 if k == 1 else rmax2)
        if shaping:
            err = wrap_pi(desired - c[C_ATT_T + k])
            rate = sqrt_controller(err, 1.0 / max(tc, 0.01), acc_max, dt)
            if rmax > 0.0:
                rate = min(rmax, max(-rmax, rate))
            if acc_max > 0.0:  # acceleration-limit the change of the shaped rate
                step = acc_max * dt
                rate = min(c[C_ATT_RT + k] + step, max(c[C_ATT_RT + k] - step, rate))
            c[C_ATT_RT + k] = rate
            raw = c[C_ATT_T + k] + rate * dt
            c[C_ATT_T + k] = wrap_pi(raw)
            # sin/cos of the half angle: rotated by the small increment (Taylor terms to d^7: exact in double
            # for |d| <= 0.01), recomputed from scratch on every position-loop tick, after a wrap or a reset
            d = 0.5 * rate * dt
            if first or refresh or raw != c[C_ATT_T + k] or abs(d) > 0.01:
                c[C_ATT_SC + 2 * k] = math.sin(0.5 * c[C_ATT_T + k])
                c[C_ATT_SC + 2 * k + 1] = math.cos(0.5 * c[C_ATT_T + k])
            elif d != 0.0:
                d2 = d * d
                sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
                cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)))
                sh = c[C_ATT_SC + 2 * k]
                ch = c[C_ATT_SC + 2 * k + 1]
                c[C_ATT_SC + 2 * k] = sh * cd + ch * sd
                c[C_ATT_SC + 2 * k + 1] = ch * cd - sh * sd
        else:
            c[C_ATT_RT + k] = 0.0
            c[C_ATT_T + k] = desired
            c[C_ATT_SC + 2 * k] = math.sin(0.5 * desired)
            c[C_ATT_SC + 2 * k + 1] = math.cos(0.5 * desired)

    # ---- attitude error (quaternion, body frame) -> rate targets through the sqrt controller ----
    # target quaternion from the target Euler angles (half-angle sines/cosines reused for the feed-forward)
    sr2, cr2 = c[C_ATT_SC], c[C_ATT_SC + 1]
    sp2, cp2 = c[C_ATT_SC + 2], c[C_ATT_SC + 3]
    sy2, cy2 = c[C_ATT_SC + 4], c[C_ATT_SC + 5]
    tw = cr2 * cp2 * cy2 + sr2 * sp2 * sy2
    tx = sr2 * cp2 * cy2 - cr2 * sp2 * sy2
    ty = cr2 * sp2 * cy2 + sr2 * cp2 * sy2
    tz = cr2 * cp2 * sy2 - sr2 * sp2 * cy2
    qw, qx, qy, qz = s[X_QUAT], -s[X_QUAT + 1], -s[X_QUAT + 2], -s[X_QUAT + 3]  # conjugate of the measured one
    ew = qw * tw - qx * tx - qy * ty - qz * tz
    ex = qw * tx + qx * tw + qy * tz - qz * ty
    ey = qw * ty - qx * tz + qy * tw + qz * tx
    ez = qw * tz + qx * ty - qy * tx + qz * tw
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    vn = math.sqrt(ex * ex + ey * ey + ez * ez)
    # rotation vector = axis * 2 atan2(vn, ew); for errors below ~5.7 deg (t < 0.05) by the atan series,
    # whose first omitted term t^13 / 13 is below double precision
    t_half = vn / ew
    if t_half < 0.05:
        t2 = t_half * t_half
        scale = 2.0 / ew * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0 - t2 / 11.0)))))
    else:
        scale = 2.0 * math.atan2(vn, ew) / vn
    err_b0, err_b1, err_b2 = ex * scale, ey * scale, ez * scale
    # Euler-rate feed-forward turned into body rates at the target attitude
    sr, cr = 2.0 * sr2 * cr2, cr2 * cr2 - sr2 * sr2
    sp, cp = 2.0 * sp2 * cp2, cp2 * cp2 - sp2 * sp2
    rd0, rd1, rd2 = c[C_ATT_RT], c[C_ATT_RT + 1], c[C_ATT_RT + 2]
    ff0 = rd0 - sp * rd2
    ff1 = cr * rd1 + sr * cp * rd2
    ff2 = -sr * rd1 + cr * cp * rd2
    lim_rp_lo, lim_rp_hi = _ACCEL_RP_CONTROLLER_MIN_RADSS, _ACCEL_RP_CONTROLLER_MAX_RADSS
    c[C_RATE_T] = sqrt_controller(err_b0, p[P_ATC_ANG_RLL_P], min(lim_rp_hi, max(lim_rp_lo, 0.5 * acc_max0)),
                                  dt) + ff0
    c[C_RATE_T + 1] = sqrt_controller(err_b1, p[P_ATC_ANG_PIT_P],
                                      min(lim_rp_hi, max(lim_rp_lo, 0.5 * acc_max1)), dt) + ff1
    c[C_RATE_T + 2] = sqrt_controller(err_b2, p[P_ATC_ANG_YAW_P],
                                      min(_ACCEL_Y_CONTROLLER_MAX_RADSS,
                                          max(_ACCEL_Y_CONTROLLER_MIN_RADSS, 0.5 * acc_max2)), dt) + ff2
    if rmax0 > 0.0:
        c[C_RATE_T] = min(rmax0, max(-rmax0, c[C_RATE_T]))
    if rmax1 > 0.0:
        c[C_RATE_T + 1] = min(rmax1, max(-rmax1, c[C_RATE_T + 1]))
    if p[P_ATC_RATE_Y_MAX] > 0.0:
        c[C_RATE_T + 2] = min(p[P_ATC_RATE_Y_MAX], max(-p[P_ATC_RATE_Y_MAX], c[C_RATE_T + 2]))

    # ---- body-rate PIDs ----
    lim_rp = (flags & LIMIT_RP) != 0
    lim_y = (flags & LIMIT_YAW) != 0
    out_r = _rate_pid(c, 0, c[C_RATE_T], s[X_RATE], p[P_ATC_RAT_RLL_P], p[P_ATC_RAT_RLL_I], p[P_ATC_RAT_RLL_D],
                      p[P_ATC_RAT_RLL_IMAX], 1.0, p[D_A_RLL_D], lim_rp, first, dt)
    out_p = _rate_pid(c, 1, c[C_RATE_T + 1], s[X_RATE + 1], p[P_ATC_RAT_PIT_P], p[P_ATC_RAT_PIT_I],
                      p[P_ATC_RAT_PIT_D], p[P_ATC_RAT_PIT_IMAX], 1.0, p[D_A_PIT_D], lim_rp, first, dt)
    out_y = _rate_pid(c, 2, c[C_RATE_T + 2], s[X_RATE + 2], p[P_ATC_RAT_YAW_P], p[P_ATC_RAT_YAW_I], 0.0,
                      p[P_ATC_RAT_YAW_IMAX], p[D_A_YAW_E], 1.0, lim_y, first, dt)
    c[C_OUT] = out_r
    c[C_OUT + 1] = out_p
    c[C_OUT + 2] = out_y
    c[C_OUT + 3] = thr_boost

    # ---- motor mix ----
    flags = allocate(thr_boost * thrust_max_n, out_r * tau_scale[0], out_p * tau_scale[1], out_y * tau_scale[2],
                     mix, f_min, f_max, k_thrust, omega_out)
    c[C_MIX_FLAGS] = float(flags)
    c[C_FIRST] = 0.0
