"""The inner loops of the ArduPilot-style cascade, compiled (AC_AttitudeControl + AP_MotorsMulticopter): vertical
acceleration PID -> throttle, attitude input shaping and P, body-rate PID, and the motor mix -> rotor speeds.

One vehicle's rows as ``sim_bridge.autopilot`` lays them out; the shaping maths is ``sim_bridge.shaping``.
Frames: NED, FRD, radians, SI.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bridge.autopilot import (
    C_ACC_T,
    C_ATT_RT,
    C_ATT_SC,
    C_ATT_T,
    C_AZ_E,
    C_AZ_ELAST,
    C_AZ_I,
    C_FIRST,
    C_MIX_FLAGS,
    C_OUT,
    C_PITCH_D,
    C_RATE_DRV,
    C_RATE_E,
    C_RATE_I,
    C_RATE_T,
    C_ROLL_D,
    C_THR,
    C_YAW_D,
    D_A_AZ_E,
    D_A_PIT_D,
    D_A_RLL_D,
    D_A_YAW_E,
    P_ATC_ACCEL_P_MAX,
    P_ATC_ACCEL_R_MAX,
    P_ATC_ACCEL_Y_MAX,
    P_ATC_ANG_PIT_P,
    P_ATC_ANG_RLL_P,
    P_ATC_ANG_YAW_P,
    P_ATC_INPUT_TC,
    P_ATC_RAT_PIT_D,
    P_ATC_RAT_PIT_I,
    P_ATC_RAT_PIT_IMAX,
    P_ATC_RAT_PIT_P,
    P_ATC_RAT_RLL_D,
    P_ATC_RAT_RLL_I,
    P_ATC_RAT_RLL_IMAX,
    P_ATC_RAT_RLL_P,
    P_ATC_RAT_YAW_I,
    P_ATC_RAT_YAW_IMAX,
    P_ATC_RAT_YAW_P,
    P_ATC_RATE_FF_ENAB,
    P_ATC_RATE_P_MAX,
    P_ATC_RATE_R_MAX,
    P_ATC_RATE_Y_MAX,
    P_ATC_SLEW_YAW,
    P_MOT_THST_HOVER,
    P_PSC_ACCZ_D,
    P_PSC_ACCZ_I,
    P_PSC_ACCZ_IMAX,
    P_PSC_ACCZ_P,
    T_YAW,
    T_YAW_RATE,
    filter_error,
)
from sim_bridge.physics import LIMIT_RP, LIMIT_THR_HIGH, LIMIT_THR_LOW, LIMIT_YAW, X_QUAT, X_RATE, allocate
from sim_bridge.shaping import sqrt_controller, wrap_pi

# numba's cache of the functions below is keyed on this file only; they also compile in code and constants of
# these files, whose digest is kept here so that editing them invalidates the cache (checked by the tests).
KERNEL_SOURCE_FILES = ("autopilot.py", "physics.py", "params.py", "shaping.py")
KERNEL_SOURCES_SHA256 = "1fd2fe7335f037eab6b8de6351e8e6b12bb8eed6b6c21393c47994380eed017f"

# ArduPilot's fixed attitude-controller acceleration clamp for the angle P stage (AC_AttitudeControl.h)
_ACCEL_RP_CONTROLLER_MIN_RADSS = math.radians(40.0)
_ACCEL_RP_CONTROLLER_MAX_RADSS = math.radians(720.0)
_ACCEL_Y_CONTROLLER_MIN_RADSS = math.radians(10.0)
_ACCEL_Y_CONTROLLER_MAX_RADSS = math.radians(120.0)
_ANGLE_BOOST_MIN_COS = 0.5  # ArduPilot caps the tilt compensation of the throttle (AP_MotorsMulticopter)


@njit(cache=True, error_model="numpy", inline="always")
def _rate_pid(c: np.ndarray, k: int, target: float, meas: float, kp: float, ki: float, kd: float, imax: float,
              alpha_e: float, alpha_d: float, limited: bool, first: bool, dt: float) -> float:
    """AC_PID for one body axis; integrator frozen while the mixer is limited unless it would shrink."""
    filter_error(c, C_RATE_E + k, C_RATE_DRV + k, target - meas, alpha_e, alpha_d, first, dt)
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
