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
N_RK = X_ROTOR  # the rigid-body part of the state integrated by RK4 (rotor speeds are solved exactly)
RK4_WORK = 5 * N_RK  # scratch size rk4_step needs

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
AF_INV_MASS = 16  # 1 / mass (derived: the hot path multiplies instead of dividing)
AF_INV_I = 17  # (3) 1 / Ixx, 1 / Iyy, 1 / Izz (derived)
N_AF = 20

# mixer limit flags (bitmask returned by allocate)
LIMIT_RP = 1
LIMIT_YAW = 2
LIMIT_THR_LOW = 4
LIMIT_THR_HIGH = 8


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def quat_to_euler(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion; yaw in [-pi, pi]."""
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = 2.0 * (q0 * q2 - q3 * q1)
    s = min(1.0, max(-1.0, s))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


@njit(cache=True, error_model="numpy")
def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@njit(cache=True, error_model="numpy", inline="always")
def rotor_wrench(s: np.ndarray, cmd: np.ndarray, lag: float, geom: np.ndarray, kt: float,
                 kd: float) -> tuple[float, float, float, float]:
    """Total thrust (N, along -z body) and body torques (N m) of rotors at speeds cmd + (w0 - cmd) * lag,
    w0 = s[X_ROTOR:] the rotor speeds at the start of the step.

    A rotor's thrust kt w^2 acts along -z at (x_j, y_j, 0): torque r x F = (-y_j f, x_j f, 0); its reaction
    torque about +z is sign_j kd w^2.
    """
    thrust = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for j in range(N_ROTORS):
        w = cmd[j] + (s[X_ROTOR + j] - cmd[j]) * lag
        w2 = w * w
        f = kt * w2
        thrust += f
        tx -= geom[j, 1] * f
        ty += geom[j, 0] * f
        tz += geom[j, 2] * w2
    return thrust, tx, ty, tz * kd


@njit(cache=True, error_model="numpy", inline="always")
def derivative(s: np.ndarray, so: int, thrust: float, tx: float, ty: float, tz: float, force_ext_ned: np.ndarray,
               wind_vel_ned: np.ndarray, af: np.ndarray, body_drag: bool, ds: np.ndarray, do: int) -> None:
    """Time derivative of the rigid-body state s[so:so+N_RK] under the rotor wrench (thrust, tx, ty, tz),
    written to ds[do:do+N_RK] (offsets instead of views keep the compiled hot path allocation-free).

    :param force_ext_ned: external force (wind), N, NED
    :param wind_vel_ned: air velocity over ground (m/s, NED) the drag acts against
    :param af: airframe vector
    """
    w, x, y, z = s[so + X_QUAT], s[so + X_QUAT + 1], s[so + X_QUAT + 2], s[so + X_QUAT + 3]
    p, q, rr = s[so + X_RATE], s[so + X_RATE + 1], s[so + X_RATE + 2]
    vx, vy, vz = s[so + X_VEL], s[so + X_VEL + 1], s[so + X_VEL + 2]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    fbx = 0.0
    fby = 0.0
    fbz = -thrust
    if body_drag:
        ax = vx - wind_vel_ned[0]
        ay = vy - wind_vel_ned[1]
        az = vz - wind_vel_ned[2]
        ub = r00 * ax + r10 * ay + r20 * az
        vb = r01 * ax + r11 * ay + r21 * az
        wb = r02 * ax + r12 * ay + r22 * az
        fbx -= af[AF_DRAG_LIN] * ub + af[AF_DRAG_QUAD] * abs(ub) * ub
        fby -= af[AF_DRAG_LIN + 1] * vb + af[AF_DRAG_QUAD + 1] * abs(vb) * vb
        fbz -= af[AF_DRAG_LIN + 2] * wb + af[AF_DRAG_QUAD + 2] * abs(wb) * wb
    inv_m = af[AF_INV_MASS]
    ds[do + X_POS] = vx
    ds[do + X_POS + 1] = vy
    ds[do + X_POS + 2] = vz
    ds[do + X_VEL] = (r00 * fbx + r01 * fby + r02 * fbz + force_ext_ned[0]) * inv_m
    ds[do + X_VEL + 1] = (r10 * fbx + r11 * fby + r12 * fbz + force_ext_ned[1]) * inv_m
    ds[do + X_VEL + 2] = (r20 * fbx + r21 * fby + r22 * fbz + force_ext_ned[2]) * inv_m + af[AF_G]
    # quaternion kinematics: qdot = 0.5 q (x) (0, omega)
    ds[do + X_QUAT] = 0.5 * (-x * p - y * q - z * rr)
    ds[do + X_QUAT + 1] = 0.5 * (w * p + y * rr - z * q)
    ds[do + X_QUAT + 2] = 0.5 * (w * q - x * rr + z * p)
    ds[do + X_QUAT + 3] = 0.5 * (w * rr + x * q - y * p)
    # Euler's equations, diagonal inertia
    ixx, iyy, izz = af[AF_IXX], af[AF_IYY], af[AF_IZZ]
    cd = af[AF_ANG_DRAG]
    ds[do + X_RATE] = (tx - (izz - iyy) * q * rr - cd * p) * af[AF_INV_I]
    ds[do + X_RATE + 1] = (ty - (ixx - izz) * p * rr - cd * q) * af[AF_INV_I + 1]
    ds[do + X_RATE + 2] = (tz - (iyy - ixx) * p * q - cd * rr) * af[AF_INV_I + 2]


@njit(cache=True, error_model="numpy")
def rk4_step(s: np.ndarray, rotor_cmd: np.ndarray, force_ext_ned: np.ndarray, wind_vel_ned: np.ndarray,
             af: np.ndarray, geom: np.ndarray, motor_lag: bool, body_drag: bool, dt: float,
             work: np.ndarray) -> None:
    """Advance s in place by one step of dt with the inputs held: rigid body by classic RK4 (float64), rotor
    speeds by the exact solution of the first-order lag (w = cmd + (w0 - cmd) exp(-t/tau)), evaluated at
    each RK4 stage time; then the quaternion is renormalised.

    :param work: flat scratch of at least 5 * N_RK values
    """
    kt = af[AF_KT]
    kd = af[AF_KD]
    if motor_lag:
        e_half = math.exp(-0.5 * dt / af[AF_MOTOR_TC])
        e_full = e_half * e_half
        t1, x1, y1, z1 = rotor_wrench(s, rotor_cmd, 1.0, geom, kt, kd)
        t2, x2, y2, z2 = rotor_wrench(s, rotor_cmd, e_half, geom, kt, kd)
        t4, x4, y4, z4 = rotor_wrench(s, rotor_cmd, e_full, geom, kt, kd)
    else:
        e_full = 0.0
        t1, x1, y1, z1 = rotor_wrench(s, rotor_cmd, 0.0, geom, kt, kd)
        t2, x2, y2, z2 = t1, x1, y1, z1
        t4, x4, y4, z4 = t1, x1, y1, z1
    k1 = 0
    k2 = N_RK
    k3 = 2 * N_RK
    k4 = 3 * N_RK
    tmp = 4 * N_RK
    h = 0.5 * dt
    derivative(s, 0, t1, x1, y1, z1, force_ext_ned, wind_vel_ned, af, body_drag, work, k1)
    for m in range(N_RK):
        work[tmp + m] = s[m] + h * work[k1 + m]
    derivative(work, tmp, t2, x2, y2, z2, force_ext_ned, wind_vel_ned, af, body_drag, work, k2)
    for m in range(N_RK):
        work[tmp + m] = s[m] + h * work[k2 + m]
    derivative(work, tmp, t2, x2, y2, z2, force_ext_ned, wind_vel_ned, af, body_drag, work, k3)
    for m in range(N_RK):
        work[tmp + m] = s[m] + dt * work[k3 + m]
    derivative(work, tmp, t4, x4, y4, z4, force_ext_ned, wind_vel_ned, af, body_drag, work, k4)
    sixth = dt / 6.0
    for m in range(N_RK):
        s[m] += sixth * (work[k1 + m] + 2.0 * work[k2 + m] + 2.0 * work[k3 + m] + work[k4 + m])
    qw, qx, qy, qz = s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3]
    inv_norm = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    for m in range(4):
        s[X_QUAT + m] *= inv_norm
    for j in range(N_ROTORS):
        s[X_ROTOR + j] = rotor_cmd[j] + (s[X_ROTOR + j] - rotor_cmd[j]) * e_full


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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
    inv_kt = 1.0 / k_thrust
    for j in range(N_ROTORS):
        f = base + rp_scale * (mix[j, 1] * tau_x + mix[j, 2] * tau_y) + yaw_scale * mix[j, 3] * tau_z
        f = min(f_max, max(f_min, f))
        omega_out[j] = math.sqrt(f * inv_kt)
    return flags


def mixer_matrix(geom: np.ndarray, k_thrust: float, k_drag: float) -> np.ndarray:
    """(8, 4) pseudo-inverse of the effectiveness matrix: per-rotor thrust from [T, tx, ty, tz]."""
    eff = np.vstack([np.ones(N_ROTORS), -geom[:, 1], geom[:, 0], geom[:, 2] * k_drag / k_thrust])
    return np.ascontiguousarray(np.linalg.pinv(eff))
