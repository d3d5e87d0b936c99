"""The safety guard: the ONE function every setpoint passes before it is sent (DESIGN.md section 4).

``guard_setpoint`` checks, in order: the vehicle is inside the corridor around its leg (else BRAKE and send
nothing); the yaw to send is finite (else send nothing); the candidate is finite (else the plain leg target);
its offset from the leg target is within the contract's reach; the offset changes no faster than the rate
limit; the setpoint itself lies inside the corridor; and, last, every field it returns to be sent is finite.
It is pure (no I/O, no clock), so it is tested exhaustively on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class GuardLimits:
    """:param max_offset_m: the largest per-axis shift from the leg target (box * scaling_factor).
    :param max_offset_rate_mps: the largest change of the offset per second (norm).
    :param corridor_half_width_m: how far the vehicle and the setpoint may be from the leg segment."""

    max_offset_m: float
    max_offset_rate_mps: float
    corridor_half_width_m: float


@dataclass
class GuardVerdict:
    """What to do: send ``setpoint_ned_m`` with ``yaw_rad`` (None = yaw not sent; a setpoint of None = send
    nothing), or ``brake``; ``events`` says why."""

    setpoint_ned_m: np.ndarray | None
    offset_ned_m: np.ndarray
    brake: bool = False
    fallback: bool = False
    events: list[str] = field(default_factory=list)
    yaw_rad: float | None = None


def _closest_on_segment(p: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    # plain floats: numpy's per-call overhead dominates for 3-vectors, and this runs at every setpoint
    ab = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    denom = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]
    if denom == 0.0:
        return a
    t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2]) / denom
    t = min(max(t, 0.0), 1.0)
    return (a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2])


def _dist(p: tuple[float, ...], q: tuple[float, ...]) -> float:
    return math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)


def _vec(x: np.ndarray) -> tuple[float, ...]:
    if isinstance(x, np.ndarray) and x.ndim == 1:
        return tuple(x.astype(float, copy=False).tolist())
    return tuple(float(v) for v in np.asarray(x, float).reshape(-1))


def distance_to_segment_m(point_ned_m: np.ndarray, start_ned_m: np.ndarray, end_ned_m: np.ndarray) -> float:
    """Shortest distance from a point to the segment start→end (3-D)."""
    p, a, b = _vec(point_ned_m), _vec(start_ned_m), _vec(end_ned_m)
    return _dist(p, _closest_on_segment(p, a, b))


def guard_setpoint(
    candidate_ned_m: np.ndarray,
    leg_start_ned_m: np.ndarray,
    leg_target_ned_m: np.ndarray,
    vehicle_ned_m: np.ndarray,
    previous_offset_ned_m: np.ndarray | None,
    dt_s: float,
    limits: GuardLimits,
    yaw_rad: float | None = None,
) -> GuardVerdict:
    """Make a candidate setpoint safe to send, or say it must not be sent.

    :param candidate_ned_m: what the policy (or the plain leg) asks for, NED m.
    :param leg_start_ned_m: where the leg begins.
    :param leg_target_ned_m: the leg's target waypoint.
    :param vehicle_ned_m: the vehicle's latest position.
    :param previous_offset_ned_m: the offset sent last on this leg (None on a leg's first setpoint, which
        may then take any offset within reach).
    :param dt_s: autopilot seconds since that previous setpoint (>= 0).
    :param limits: the limits; see ``GuardLimits``.
    :param yaw_rad: the yaw to send with the setpoint (None: none sent). The guard has no yaw to fall back
        on: a non-finite one sends nothing (the caller picks a finite yaw to hold, see the executor).
    """
    start, target, vehicle = _vec(leg_start_ned_m), _vec(leg_target_ned_m), _vec(vehicle_ned_m)
    zero = np.zeros(3)
    if not all(math.isfinite(v) for v in vehicle):
        return GuardVerdict(None, zero, events=["no finite vehicle position: nothing sent"])
    off_leg_m = _dist(vehicle, _closest_on_segment(vehicle, start, target))
    if off_leg_m > limits.corridor_half_width_m:
        return GuardVerdict(None, zero, brake=True, events=[
            f"corridor breach: vehicle {off_leg_m:.2f} m from its leg (limit {limits.corridor_half_width_m:.2f} m)"])
    if yaw_rad is not None and not math.isfinite(yaw_rad):
        return GuardVerdict(None, zero, events=[f"non-finite yaw {yaw_rad} rad for the setpoint: nothing sent"])
    events: list[str] = []
    fallback = False
    candidate = _vec(candidate_ned_m)
    if len(candidate) != 3 or not all(math.isfinite(v) for v in candidate):
        events.append("non-finite setpoint from the policy: flying the plain leg target")
        candidate = target
        fallback = True
    reach = limits.max_offset_m
    raw = [c - t for c, t in zip(candidate, target, strict=True)]
    offset = [min(max(o, -reach), reach) for o in raw]
    if any(abs(o - r) > 1e-9 for o, r in zip(offset, raw, strict=True)):
        events.append(f"offset {[round(r, 3) for r in raw]} m clipped to the policy's reach ±{reach:.2f} m")
    if previous_offset_ned_m is not None:
        prev = _vec(previous_offset_ned_m)
        max_step = limits.max_offset_rate_mps * max(dt_s, 0.0)
        step = [o - p for o, p in zip(offset, prev, strict=True)]
        step_norm = math.sqrt(sum(d * d for d in step))
        if step_norm > max_step:
            offset = [p + d * (max_step / step_norm) for p, d in zip(prev, step, strict=True)]
            events.append(f"offset change {step_norm:.2f} m rate-limited to {max_step:.2f} m")
    setpoint = tuple(t + o for t, o in zip(target, offset, strict=True))
    nearest = _closest_on_segment(setpoint, start, target)
    out_m = _dist(setpoint, nearest)
    if out_m > limits.corridor_half_width_m:
        k = limits.corridor_half_width_m / out_m
        setpoint = tuple(n + (s - n) * k for s, n in zip(setpoint, nearest, strict=True))
        offset = [s - t for s, t in zip(setpoint, target, strict=True)]
        events.append(f"setpoint pulled into the corridor ({out_m:.2f} m > {limits.corridor_half_width_m:.2f} m)")
    # the last word on what goes out: a non-finite leg, previous offset or dt must not reach the autopilot
    # (ArduPilot stops the vehicle on a NaN target, and sim-bridge refuses it)
    if not all(math.isfinite(v) for v in (*setpoint, *offset)):
        return GuardVerdict(None, zero, events=[f"non-finite setpoint {[round(v, 3) for v in setpoint]} m "
                                                "(leg, previous offset or dt not finite): nothing sent"])
    return GuardVerdict(np.array(setpoint), np.array(offset), fallback=fallback, events=events, yaw_rad=yaw_rad)
