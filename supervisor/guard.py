"""The safety guard: the ONE function every setpoint passes before it is sent (DESIGN.md section 4).

``guard_setpoint`` checks, in order: the vehicle is inside the corridor around its leg (else BRAKE and send
nothing); the candidate is finite (else the plain leg target); its offset from the leg target is within the
contract's reach; the offset changes no faster than the rate limit; the setpoint itself lies inside the
corridor. It is pure (no I/O, no clock), so it is tested exhaustively on its own.
"""

from __future__ import annotations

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
    """What to do: send ``setpoint_ned_m`` (None = send nothing), or ``brake``; ``events`` says why."""

    setpoint_ned_m: np.ndarray | None
    offset_ned_m: np.ndarray
    brake: bool = False
    fallback: bool = False
    events: list[str] = field(default_factory=list)


def distance_to_segment_m(point_ned_m: np.ndarray, start_ned_m: np.ndarray, end_ned_m: np.ndarray) -> float:
    """Shortest distance from a point to the segment start→end (3-D)."""
    p = np.asarray(point_ned_m, float)
    a = np.asarray(start_ned_m, float)
    b = np.asarray(end_ned_m, float)
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else min(max(float((p - a) @ ab) / denom, 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _closest_on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else min(max(float((p - a) @ ab) / denom, 0.0), 1.0)
    return a + t * ab


def guard_setpoint(
    candidate_ned_m: np.ndarray,
    leg_start_ned_m: np.ndarray,
    leg_target_ned_m: np.ndarray,
    vehicle_ned_m: np.ndarray,
    previous_offset_ned_m: np.ndarray | None,
    dt_s: float,
    limits: GuardLimits,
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
    """
    start = np.asarray(leg_start_ned_m, float)
    target = np.asarray(leg_target_ned_m, float)
    vehicle = np.asarray(vehicle_ned_m, float)
    zero = np.zeros(3)
    if not np.all(np.isfinite(vehicle)):
        return GuardVerdict(None, zero, events=["no finite vehicle position: nothing sent"])
    off_leg_m = distance_to_segment_m(vehicle, start, target)
    if off_leg_m > limits.corridor_half_width_m:
        return GuardVerdict(None, zero, brake=True, events=[
            f"corridor breach: vehicle {off_leg_m:.2f} m from its leg (limit {limits.corridor_half_width_m:.2f} m)"])
    events: list[str] = []
    fallback = False
    candidate = np.asarray(candidate_ned_m, float)
    if candidate.shape != (3,) or not np.all(np.isfinite(candidate)):
        events.append("non-finite setpoint from the policy: flying the plain leg target")
        candidate = target.copy()
        fallback = True
    offset = candidate - target
    reach = limits.max_offset_m
    clipped = np.clip(offset, -reach, reach)
    if np.any(np.abs(clipped - offset) > 1e-9):
        events.append(f"offset {np.round(offset, 3).tolist()} m clipped to the policy's reach ±{reach:.2f} m")
    offset = clipped
    if previous_offset_ned_m is not None:
        prev = np.asarray(previous_offset_ned_m, float)
        max_step = limits.max_offset_rate_mps * max(dt_s, 0.0)
        step = offset - prev
        step_norm = float(np.linalg.norm(step))
        if step_norm > max_step:
            offset = prev + step * (max_step / step_norm)
            events.append(f"offset change {step_norm:.2f} m rate-limited to {max_step:.2f} m")
    setpoint = target + offset
    nearest = _closest_on_segment(setpoint, start, target)
    out_m = float(np.linalg.norm(setpoint - nearest))
    if out_m > limits.corridor_half_width_m:
        setpoint = nearest + (setpoint - nearest) * (limits.corridor_half_width_m / out_m)
        offset = setpoint - target
        events.append(f"setpoint pulled into the corridor ({out_m:.2f} m > {limits.corridor_half_width_m:.2f} m)")
    return GuardVerdict(setpoint, offset, fallback=fallback, events=events)
