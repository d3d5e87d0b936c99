"""Beyond authority: telling a wind the vehicle cannot fly against from a leg that is merely slow.

A multirotor holds against a steady wind force F by leaning atan(F / (m g)); ArduPilot caps the lean at
ANGLE_MAX, so a wind that needs all of it (or more) leaves nothing to manoeuvre with: the vehicle sits at the
limit and drifts downwind, and a leg upwind or across the wind is never reached (on the T-18 with ANGLE_MAX 15 deg,
a 28.5 N wind drifts it downwind at 0.86 m/s with the lean pinned at 15.00 deg). Flying on would only time out
leg after leg, or leave the corridor.

``AuthorityMonitor`` is fed one telemetry sample at a time (autopilot time, attitude, ground velocity, position,
the current leg's target) and says so once all of these held over the last ``window_s``:

- the lean (the tilt of the body's down axis from vertical, acos(cos roll cos pitch)) stayed at or above
  ``lean_fraction`` of ANGLE_MAX;
- the vehicle made no progress toward the leg's target: its mean closing speed (ground velocity along the
  horizontal direction to the target) was at most ``min_progress_mps``;
- and it was not recovering soon enough: at its acceleration toward the target (the least-squares trend of the
  ground velocity over the window, along the direction to the target) it would take more than ``recover_s`` to
  get back to ``min_progress_mps`` (never, when it does not accelerate toward the target). This tells a vehicle
  beyond authority (a steady drift, or an overshoot downwind slowed by drag alone: at 100 % of ANGLE_MAX a T-18
  passing a waypoint at 3 m/s brakes at ~0.1 m/s² and would need ~60 m to stop) from one that overshot with a
  little authority left (braking at ~0.2-0.3 m/s² at 90 %, back within ~3 s), which comes back by itself. (Not
  the trend of the closing speed itself: passing beside the target, the geometry makes that fall while the
  vehicle brakes.)

A brief gust at the limit does not last the window; a saturated lean while the vehicle still closes on its
target (the first second of a leg, a leg downwind) makes progress. Pure and numpy-only: the daemon imports it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

# ArduPilot's ANGLE_MAX range (cdeg; Copter's parameter table): outside it the value read is not a lean limit
ANGLE_MAX_RANGE_CDEG = (1000.0, 8000.0)


def angle_max_rad(angle_max_cdeg: float) -> float:
    """ArduPilot's ANGLE_MAX (centidegrees) in radians.

    :raises ValueError: outside ArduPilot's range 1000..8000 cdeg (or not finite).
    """
    lo, hi = ANGLE_MAX_RANGE_CDEG
    if not (math.isfinite(angle_max_cdeg) and lo <= angle_max_cdeg <= hi):
        raise ValueError(f"ANGLE_MAX {angle_max_cdeg:g} cdeg is outside ArduPilot's range {lo:g}..{hi:g} cdeg")
    return math.radians(angle_max_cdeg / 100.0)


def lean_rad(roll_rad: float, pitch_rad: float) -> float:
    """The tilt of the body's down axis from vertical (rad), whatever the yaw."""
    c = math.cos(roll_rad) * math.cos(pitch_rad)
    return math.acos(min(1.0, max(-1.0, c)))


@dataclass(frozen=True)
class AuthorityLimits:
    """:param angle_max_rad: the autopilot's ANGLE_MAX (rad), > 0.
    :param lean_fraction: the share of ANGLE_MAX counted as "at the limit", in (0, 1].
    :param window_s: how long (autopilot s) every condition must hold, > 0.
    :param min_progress_mps: a mean closing speed toward the target at most this is no progress.
    :param recover_s: a vehicle whose acceleration toward the target would take longer than this to bring its
        closing speed back to ``min_progress_mps`` is not recovering, > 0."""

    angle_max_rad: float
    lean_fraction: float = 0.9
    window_s: float = 3.0
    min_progress_mps: float = 0.1
    recover_s: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.angle_max_rad) and 0.0 < self.angle_max_rad < math.pi / 2):
            raise ValueError(f"angle_max_rad must be in (0, pi/2), got {self.angle_max_rad!r}")
        if not 0.0 < self.lean_fraction <= 1.0:
            raise ValueError(f"lean_fraction must be in (0, 1], got {self.lean_fraction!r}")
        if not (math.isfinite(self.window_s) and self.window_s > 0.0):
            raise ValueError(f"window_s must be > 0, got {self.window_s!r}")
        if not math.isfinite(self.min_progress_mps):
            raise ValueError(f"min_progress_mps must be finite, got {self.min_progress_mps!r}")
        if not (math.isfinite(self.recover_s) and self.recover_s > 0.0):
            raise ValueError(f"recover_s must be > 0, got {self.recover_s!r}")


class AuthorityMonitor:
    """Stateful detector; ``update`` once per telemetry sample, returns None or the reason (with figures)."""

    def __init__(self, limits: AuthorityLimits) -> None:
        self.limits = limits
        self._target: tuple[float, float] | None = None
        self._samples: deque[tuple[float, float, float, float, float]] = deque()  # t_s, lean, closing, v_n, v_e
        self._lean_since_s: float | None = None  # start of the current run of samples at the limit

    def reset(self) -> None:
        self._samples.clear()
        self._lean_since_s = None

    def update(self, t_s: float, roll_rad: float, pitch_rad: float, velocity_ned_mps: np.ndarray,
               position_ned_m: np.ndarray, target_ned_m: np.ndarray) -> str | None:
        """Feed one sample (autopilot time ``t_s``); a new target (the next leg), a clock that went back or a gap
        longer than the window starts the watch again. Non-finite samples are skipped (they prove nothing)."""
        lim = self.limits
        values = (t_s, roll_rad, pitch_rad, *velocity_ned_mps[:2], *position_ned_m[:2], *target_ned_m[:2])
        if not all(math.isfinite(float(v)) for v in values):
            return None
        target = (float(target_ned_m[0]), float(target_ned_m[1]))
        last_t = self._samples[-1][0] if self._samples else None
        if target != self._target or (last_t is not None and not last_t < t_s <= last_t + lim.window_s):
            self.reset()
            self._target = target
        lean = lean_rad(roll_rad, pitch_rad)
        dn, de = target[0] - float(position_ned_m[0]), target[1] - float(position_ned_m[1])
        dist = math.hypot(dn, de)
        vn, ve = float(velocity_ned_mps[0]), float(velocity_ned_mps[1])
        closing = (vn * dn + ve * de) / dist if dist > 1e-6 else 0.0
        if lean < lim.lean_fraction * lim.angle_max_rad:
            self._lean_since_s = None
        elif self._lean_since_s is None:
            self._lean_since_s = t_s
        self._samples.append((t_s, lean, closing, vn, ve))
        while self._samples and self._samples[0][0] < t_s - lim.window_s:
            self._samples.popleft()
        if self._lean_since_s is None or t_s - self._lean_since_s < lim.window_s:
            return None
        window = [s for s in self._samples if s[0] >= self._lean_since_s]
        if len(window) < 3:
            return None
        rows = np.array(window)
        mean_closing = float(rows[:, 2].mean())
        if mean_closing > lim.min_progress_mps:
            return None
        ts = rows[:, 0] - rows[0, 0]
        accel_ne = np.polyfit(ts, rows[:, 3:5], 1)[0] if ts[-1] > 0.0 else np.zeros(2)
        recovery = float(accel_ne[0] * dn + accel_ne[1] * de) / dist if dist > 1e-6 else 0.0
        if recovery > 0.0 and (lim.min_progress_mps - mean_closing) / recovery <= lim.recover_s:
            return None
        lean_min = min(s[1] for s in window)
        motion = (f"losing {-mean_closing:.2f} m/s" if mean_closing < 0 else f"closing only {mean_closing:.2f} m/s")
        return (f"beyond authority: lean {math.degrees(lean_min):.1f}° or more of ANGLE_MAX "
                f"{math.degrees(lim.angle_max_rad):.1f}° for {t_s - self._lean_since_s:.1f} s while {motion} "
                f"toward the leg's target ({dist:.1f} m away; the wind needs more tilt than the autopilot allows)")
