"""The ArduPilot Copter 4.x-style autopilot's state and its position loop, compiled: the parameter-vector, controller
row and target row layouts (``P_*``, ``C_*``, ``T_*``), controller reset, and AC_PosControl's ``position_update``.

The cascade, as ArduPilot keeps it (AP_Math/control.cpp vs AC_PosControl / AC_AttitudeControl):

* pure shaping maths (``sim_bridge.shaping``) — stateless functions with dt explicit: ``sqrt_controller``,
  ``inv_sqrt_controller``, ``stopping_distance``, ``shape_accel``, ``shape_vel_accel``, ``shape_pos_vel_accel``
  (1-D and xy), ``update_pos_vel_accel``, ``limit_accel_xy``, ``accel_to_lean_angles``;
* the stateful cascade — ``position_update`` here (position P through the sqrt controller, velocity PID with a
  real integrator, acceleration -> lean angles, altitude P -> climb rate -> vertical acceleration target;
  runs at SIM_POS_RATE_HZ) and ``sim_bridge.attitude.attitude_update`` (vertical acceleration PID -> throttle
  with hover scaling and tilt boost, attitude input shaping, attitude P through the sqrt controller, body-rate
  PID, motor mix; runs at SIM_ATT_RATE_HZ). They read and write one vehicle's controller-state row (layout
  ``C_*``) and read the target row (``T_*``) and the parameter vector (SI, ``params.PARAM_NAMES`` order).

Frames: NED, FRD, radians, SI. ArduPilot works in NEU centimetres; the maths is the same with z flipped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bridge.params import PARAM_INDEX
from sim_bridge.physics import LIMIT_THR_HIGH, LIMIT_THR_LOW, X_POS, X_VEL
from sim_bridge.shaping import (
    accel_to_lean_angles,
    inv_sqrt_controller,
    limit_accel_xy,
    limit_length,
    lowpass_alpha,
    shape_pos_vel_accel,
    shape_pos_vel_accel_xy,
    shape_vel_accel,
    shape_vel_accel_xy,
    sqrt_controller,
    sqrt_controller_xy,
    update_pos_vel_accel,
)

# numba's cache of the functions below is keyed on this file only; they also compile in code and constants of
# these files, whose digest is kept here so that editing them invalidates the cache (checked by the tests).
KERNEL_SOURCE_FILES = ("physics.py", "params.py", "shaping.py")
KERNEL_SOURCES_SHA256 = "7ca1c92aa5c9c784037b559cba0f6bc6d6fc63481994fb6b3d6c3a1b9d8de6cd"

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


# =====================================================================================================
# Stateful cascade (one vehicle's rows): reset and the position loop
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
def filter_error(c: np.ndarray, i_err: int, i_drv: int, err: float, alpha_e: float, alpha_d: float, first: bool,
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
        vx, vy = limit_length(t[T_VEL], t[T_VEL + 1], vmax)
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
        filter_error(c, C_VXY_E + k, C_VXY_DRV + k, c[C_VEL_T + k] - s[X_VEL + k], a_e, a_d, first, dt)
    di0 = c[C_VXY_E] * p[P_PSC_VELXY_I] * dt
    di1 = c[C_VXY_E + 1] * p[P_PSC_VELXY_I] * dt
    # do not let the integrator grow in the direction the output is limited in
    i_len = math.sqrt(c[C_VXY_I] ** 2 + c[C_VXY_I + 1] ** 2)
    ix = c[C_VXY_I] + di0
    iy = c[C_VXY_I + 1] + di1
    if di0 * c[C_VXY_LIM] + di1 * c[C_VXY_LIM + 1] > 0.0:
        ix, iy = limit_length(ix, iy, i_len)
    ix, iy = limit_length(ix, iy, p[P_PSC_VELXY_IMAX])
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
