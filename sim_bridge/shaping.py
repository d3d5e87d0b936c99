"""ArduPilot's pure shaping maths (AP_Math/control.cpp), compiled: stateless functions with dt passed explicitly
(sqrt controller, kinematic shaping of position/velocity/acceleration, lean angles, filter coefficients).

Every function here depends on ``math`` only, so numba's cache of them (keyed on this file) is never stale; the
stateful cascade that calls them is ``sim_bridge.autopilot`` (position loop) and ``sim_bridge.attitude``.
Frames: NED, FRD, radians, SI.
"""

from __future__ import annotations

import math

from numba import njit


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
        tx, ty = limit_length(tx, ty, accel_max)
    else:
        ux, uy = vix / vin, viy / vin
        a_dir = ux * tx + uy * ty
        cx, cy = tx - ux * a_dir, ty - uy * a_dir
        if a_dir * a_dir <= cx * cx + cy * cy:
            tx, ty = limit_length(tx, ty, accel_max)
        else:
            cx, cy = limit_length(cx, cy, accel_max / math.sqrt(2.0))
            a_max_dir = math.sqrt(max(0.0, accel_max * accel_max - cx * cx - cy * cy))
            a_dir = min(a_max_dir, max(-a_max_dir, a_dir))
            tx, ty = cx + ux * a_dir, cy + uy * a_dir
    tx += aix
    ty += aiy
    if limit_total:
        tx, ty = limit_length(tx, ty, accel_max)
    dx, dy = limit_length(tx - ax, ty - ay, jerk_max * dt)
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
        tx, ty = limit_length(tx, ty, vel_max)
    tx += vix
    ty += viy
    if limit_total:
        tx, ty = limit_length(tx, ty, vel_max)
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
        ax, ay = limit_length(ax, ay, accel_max)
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


@njit(cache=True, error_model="numpy", inline="always")
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def limit_length(x: float, y: float, max_len: float) -> tuple[float, float]:
    n = math.sqrt(x * x + y * y)
    if max_len > 0.0 and n > max_len:
        return x * max_len / n, y * max_len / n
    return x, y
