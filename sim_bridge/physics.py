"""Rigid-body physics of one octorotor, compiled: forces, RK4 step, ground contact and motor allocation.

Everything here works on one vehicle's row of the batched state arrays (no allocation in the hot path);
``sim_bridge.core`` loops over vehicles and steps inside one compiled call. NED earth frame, FRD body frame,
quaternion (w, x, y, z) rotating body vectors into NED.

Physics state row (``NX`` float64 values): position NED (m), velocity NED (m/s), quaternion, body rates p q r
(rad/s), rotor speeds (rad/s, the lagged actual speeds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# physics state layout
X_POS = 0
X_VEL = 3
X_QUAT = 6
X_RATE = 10
X_ROTOR = 13
N_ROTORS = 8
NX = X_ROTOR + N_ROTORS

# airframe vector layout (see airframe.airframe_vector)
AF_MASS = 0
AF_IXX = 1
AF_IYY = 2
AF_IZZ = 3
AF_G = 4
AF_KT = 5
AF_KD = 6
AF_WMAX = 7
AF_MOTOR_TC = 8
AF_DRAG_LIN = 9  # 3 values, body axes
AF_DRAG_QUAD = 12  # 3 values
AF_ANG_DRAG = 15
N_AF = 16

# mixer limit flags (bitmask returned by allocate)
LIMIT_RP = 1
LIMIT_YAW = 2
LIMIT_THR_LOW = 4
LIMIT_THR_HIGH = 8


@njit(cache=True)
def quat_to_dcm(q: np.ndarray, r: np.ndarray) -> None:
    """Fill r (3x3) with the body->NED rotation of unit quaternion q (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def quat_to_euler(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion; yaw in [-pi, pi]."""
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = 2.0 * (q0 * q2 - q3 * q1)
    s = min(1.0, max(-1.0, s))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


@njit(cache=True)
def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@njit(cache=True)
def derivative(s: np.ndarray, rotor_cmd: np.ndarray, force_ext_ned: np.ndarray, wind_vel_ned: np.ndarray,
               af: np.ndarray, geom: np.ndarray, motor_lag: bool, body_drag: bool, r: np.ndarray,
               ds: np.ndarray) -> None:
    """Time derivative ds of physics state s.

    :param s: state row (NX)
    :param rotor_cmd: commanded rotor speeds (rad/s); the actual speeds are s[X_ROTOR:]
    :param force_ext_ned: external force (wind), N, NED
    :param wind_vel_ned: air velocity over ground (m/s, NED) the drag acts against
    :param af: airframe vector
    :param geom: (8, 3) rotor x, y (m, FRD) and yaw-torque sign
    :param r: 3x3 scratch for the rotation matrix
    :param ds: output (NX)
    """
    quat_to_dcm(s[X_QUAT:X_QUAT + 4], r)
    kt = af[AF_KT]
    kd = af[AF_KD]
    thrust = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for j in range(N_ROTORS):
        w = s[X_ROTOR + j]
        f = kt * w * w
        thrust += f
        # thrust acts along -z at (x_j, y_j, 0): torque = r x F = (-y_j f, x_j f, 0)
        tx -= geom[j, 1] * f
        ty += geom[j, 0] * f
        tz += geom[j, 2] * kd * w * w
        if motor_lag:
            ds[X_ROTOR + j] = (rotor_cmd[j] - w) / af[AF_MOTOR_TC]
        else:
            ds[X_ROTOR + j] = 0.0
    # forces in the body frame: thrust along -z, drag against the relative air
    fbx = 0.0
    fby = 0.0
    fbz = -thrust
    if body_drag:
        ax = s[X_VEL] - wind_vel_ned[0]
        ay = s[X_VEL + 1] - wind_vel_ned[1]
        az = s[X_VEL + 2] - wind_vel_ned[2]
        ub = r[0, 0] * ax + r[1, 0] * ay + r[2, 0] * az
        vb = r[0, 1] * ax + r[1, 1] * ay + r[2, 1] * az
        wb = r[0, 2] * ax + r[1, 2] * ay + r[2, 2] * az
        fbx -= af[AF_DRAG_LIN] * ub + af[AF_DRAG_QUAD] * abs(ub) * ub
        fby -= af[AF_DRAG_LIN + 1] * vb + af[AF_DRAG_QUAD + 1] * abs(vb) * vb
        fbz -= af[AF_DRAG_LIN + 2] * wb + af[AF_DRAG_QUAD + 2] * abs(wb) * wb
    inv_m = 1.0 / af[AF_MASS]
    for k in range(3):
        ds[X_POS + k] = s[X_VEL + k]
        ds[X_VEL + k] = (r[k, 0] * fbx + r[k, 1] * fby + r[k, 2] * fbz + force_ext_ned[k]) * inv_m
    ds[X_VEL + 2] += af[AF_G]
    # quaternion kinematics: qdot = 0.5 q (x) (0, omega)
    qw, qx, qy, qz = s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3]
    p, q, rr = s[X_RATE], s[X_RATE + 1], s[X_RATE + 2]
    ds[X_QUAT] = 0.5 * (-qx * p - qy * q - qz * rr)
    ds[X_QUAT + 1] = 0.5 * (qw * p + qy * rr - qz * q)
    ds[X_QUAT + 2] = 0.5 * (qw * q - qx * rr + qz * p)
    ds[X_QUAT + 3] = 0.5 * (qw * rr + qx * q - qy * p)
    # Euler's equations, diagonal inertia
    ixx, iyy, izz = af[AF_IXX], af[AF_IYY], af[AF_IZZ]
    cd = af[AF_ANG_DRAG]
    ds[X_RATE] = (tx - (izz - iyy) * q * rr - cd * p) / ixx
    ds[X_RATE + 1] = (ty - (ixx - izz) * p * rr - cd * q) / iyy
    ds[X_RATE + 2] = (tz - (iyy - ixx) * p * q - cd * rr) / izz


@njit(cache=True)
def rk4_step(s: np.ndarray, rotor_cmd: np.ndarray, force_ext_ned: np.ndarray, wind_vel_ned: np.ndarray,
             af: np.ndarray, geom: np.ndarray, motor_lag: bool, body_drag: bool, dt: float,
             work: np.ndarray, r: np.ndarray) -> None:
    """Advance s in place by one RK4 step of dt (inputs held over the step); renormalise the quaternion.

    :param work: (6, NX) scratch
    """
    if not motor_lag:
        for j in range(N_ROTORS):
            s[X_ROTOR + j] = rotor_cmd[j]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    derivative(s, rotor_cmd, force_ext_ned, wind_vel_ned, af, geom, motor_lag, body_drag, r, k1)
    for m in range(NX):
        tmp[m] = s[m] + 0.5 * dt * k1[m]
    derivative(tmp, rotor_cmd, force_ext_ned, wind_vel_ned, af, geom, motor_lag, body_drag, r, k2)
    for m in range(NX):
        tmp[m] = s[m] + 0.5 * dt * k2[m]
    derivative(tmp, rotor_cmd, force_ext_ned, wind_vel_ned, af, geom, motor_lag, body_drag, r, k3)
    for m in range(NX):
        tmp[m] = s[m] + dt * k3[m]
    derivative(tmp, rotor_cmd, force_ext_ned, wind_vel_ned, af, geom, motor_lag, body_drag, r, k4)
    for m in range(NX):
        s[m] += dt / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
    norm = math.sqrt(s[X_QUAT] ** 2 + s[X_QUAT + 1] ** 2 + s[X_QUAT + 2] ** 2 + s[X_QUAT + 3] ** 2)
    for m in range(4):
        s[X_QUAT + m] /= norm


@njit(cache=True)
def ground_contact(s: np.ndarray) -> bool:
    """Keep the vehicle on or above z = 0. Returns True when it is resting on the ground after the step.

    On contact the vehicle sits level (yaw kept), does not sink (z = 0, no downward speed) and does not skate
    (horizontal speed zeroed by static friction); rotation stops. It leaves the ground when thrust lifts it.
    """
    if s[X_POS + 2] < 0.0:
        return False
    s[X_POS + 2] = 0.0
    for k in range(3):
        s[X_VEL + k] = 0.0
        s[X_RATE + k] = 0.0
    _, _, yaw = quat_to_euler(s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3])
    s[X_QUAT] = math.cos(0.5 * yaw)
    s[X_QUAT + 1] = 0.0
    s[X_QUAT + 2] = 0.0
    s[X_QUAT + 3] = math.sin(0.5 * yaw)
    return True


@njit(cache=True)
def allocate(thrust_n: float, tau_x: float, tau_y: float, tau_z: float, mix: np.ndarray, f_min: float,
             f_max: float, k_thrust: float, omega_out: np.ndarray) -> int:
    """Rotor speeds for [thrust, tau_x, tau_y, tau_z], saturating as ArduPilot's mixer does.

    Per-rotor thrust f_j = mix[j] . [T, tx, ty, tz] (mix = pseudo-inverse of the 4x8 effectiveness matrix).
    Priority: roll/pitch first (scaled down only if they alone exceed the range), then total thrust (shifted
    just enough to fit the roll/pitch differential), then yaw (scaled to the headroom left).

    :param f_min: smallest rotor thrust (N) in flight
    :param f_max: largest rotor thrust (N)
    :param omega_out: (8,) rotor speed commands, rad/s
    :returns: bitmask of LIMIT_* flags
    """
    flags = 0
    rp_min = 1e300
    rp_max = -1e300
    for j in range(N_ROTORS):
        rp = mix[j, 1] * tau_x + mix[j, 2] * tau_y
        rp_min = min(rp_min, rp)
        rp_max = max(rp_max, rp)
    span = f_max - f_min
    rp_scale = 1.0
    base = thrust_n * mix[0, 0]  # equal share of thrust per rotor (symmetric airframe)
    if rp_max - rp_min > span:
        rp_scale = span / (rp_max - rp_min)
        base = f_min - rp_min * rp_scale
        flags |= LIMIT_RP
    else:
        lo = f_min - rp_min
        hi = f_max - rp_max
        if base < lo:
            base = lo
            flags |= LIMIT_THR_LOW
        elif base > hi:
            base = hi
            flags |= LIMIT_THR_HIGH
    yaw_scale = 1.0
    for j in range(N_ROTORS):
        f = base + rp_scale * (mix[j, 1] * tau_x + mix[j, 2] * tau_y)
        y = mix[j, 3] * tau_z
        if y > 0.0 and f + y > f_max:
            yaw_scale = min(yaw_scale, max(0.0, (f_max - f) / y))
        elif y < 0.0 and f + y < f_min:
            yaw_scale = min(yaw_scale, max(0.0, (f_min - f) / y))
    if yaw_scale < 1.0:
        flags |= LIMIT_YAW
    for j in range(N_ROTORS):
        f = base + rp_scale * (mix[j, 1] * tau_x + mix[j, 2] * tau_y) + yaw_scale * mix[j, 3] * tau_z
        f = min(f_max, max(f_min, f))
        omega_out[j] = math.sqrt(f / k_thrust)
    return flags


def mixer_matrix(geom: np.ndarray, k_thrust: float, k_drag: float) -> np.ndarray:
    """(8, 4) pseudo-inverse of the effectiveness matrix: per-rotor thrust from [T, tx, ty, tz]."""
    eff = np.vstack([np.ones(N_ROTORS), -geom[:, 1], geom[:, 0], geom[:, 2] * k_drag / k_thrust])
    return np.ascontiguousarray(np.linalg.pinv(eff))
