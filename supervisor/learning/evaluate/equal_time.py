"""Equal-time comparison: a controller that trades flight time for accuracy is judged against PID-only flown at
the same time (a WPNAV_SPEED sweep) and against the hand-written ``ref-line`` at the same time (a lookahead
sweep), not against PID-only at full speed (DESIGN.md §2, "How a flight is judged").

A family's runs on a scenario give one point each (flight time / kinematic minimum, mean path deviation); the
points sorted by time are its time-deviation curve, read linearly between points and, outside them, along the
nearest segment (then flagged: "outside the curve").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from supervisor.learning.evaluate.controllers import REFERENCE_PREFIX, SLOW_PID_PREFIX
from supervisor.learning.evaluate.scenarios import Condition

LINE_REFERENCE = f"{REFERENCE_PREFIX}line"


def in_pid_family(name: str) -> bool:
    """PID-only and its speed sweep (``pid@V``)."""
    return name == "pid" or name.startswith(SLOW_PID_PREFIX)


def in_line_family(name: str) -> bool:
    """``ref-line`` and its lookahead sweep (``ref-line@L``)."""
    return name == LINE_REFERENCE or name.startswith(LINE_REFERENCE + "@")


def judged(scenario: str) -> Callable[[Condition], bool]:
    """The conditions of a scenario the equal-time comparison pools: the square and the rotated square (and the
    single legs) in wind only (their calm runs are the calm-air goal's), everything else whole."""
    if scenario in ("square", "rotated", "single"):
        return lambda c: c.force_n > 0
    return lambda c: True


@dataclass(frozen=True)
class Reading:
    """A curve read at a time: the value, whether the time lies within the curve's points, and why not."""

    value: float
    inside: bool

    @property
    def note(self) -> str:
        return "" if self.inside else "outside the curve"


def curve(points: Sequence[tuple[float, float]]) -> np.ndarray:
    """(k, 2) points (time, deviation) -> sorted by time, non-finite points dropped, equal times averaged."""
    pts = np.array([p for p in points if np.all(np.isfinite(p))], dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return pts
    times = np.unique(pts[:, 0])
    return np.array([[t, pts[pts[:, 0] == t, 1].mean()] for t in times])


def read(points: Sequence[tuple[float, float]] | np.ndarray, t: float) -> Reading:
    """The curve through ``points`` at time ``t``: linear between neighbours; beyond its ends, the nearest segment
    extended, never below 0 (``inside`` False). Fewer than two distinct times, or a non-finite t: NaN."""
    c = curve(points)
    if len(c) < 2 or not np.isfinite(t):
        return Reading(float("nan"), False)
    ts, ds = c[:, 0], c[:, 1]
    if ts[0] <= t <= ts[-1]:
        return Reading(float(np.interp(t, ts, ds)), True)
    a, b = (0, 1) if t < ts[0] else (len(ts) - 2, len(ts) - 1)
    slope = (ds[b] - ds[a]) / (ts[b] - ts[a])
    return Reading(max(0.0, float(ds[a] + slope * (t - ts[a]))), False)  # a distance is never negative
