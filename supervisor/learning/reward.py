"""The paper's reward (eqs. 1 and 2), as pure batched functions.

Per RL step (one action held for ``steps_u`` physics steps):

    r = -dt_step - (|psi_1| - |psi_0|) + 10 |dr| - 10 |dr x u_hat|

* ``dt_step`` is the simulated time of that RL step in seconds (``steps_u * dt`` for a full step, less when
  the episode ends inside the step), so the time terms of an episode add up to its flight time in seconds.
  With the paper's scale (a good PID leg scores ~460-480 = +400 reached + 10 x distance - time) this is the
  reading that fits: a per-physics-step penalty of 0.01 would make the time term vanish.
* ``dr`` is the displacement over the step (m); the motion terms are in decimetres (x10). The advance term
  is unsigned, as the paper found a signed one worse.
* ``u_hat`` is the unit vector from the episode's (leg's) start to its target; the cross term penalises
  motion perpendicular to that line.
* yaw enters only through the turn term; it is never a tipping criterion (the paper's code counted it).

Terminal (eq. 2), added on the step that ends the episode:
reached (distance < 0.635 m, the arm length) +box*20; tipped (|roll| or |pitch| > 1.5*pi/12) or out of
bounds (any |x_i - target_i| > 1.5*box/2) -box*20; timed out (t > 20 s) -10*distance (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

# the geometry lives with the legs (mission.legs), the yardstick with the flight metrics (supervisor.metrics);
# the paper's names are kept here for the reward and the tests that reproduce it
from mission.legs import line_distance_m as cross_track_error_m  # noqa: F401 - the paper's XTE, re-exported
from mission.legs import (
    polyline_distance_m,
    segment_distance_m,  # noqa: F401 - re-exported
)
from supervisor.metrics import kinematic_minimum_time_s  # noqa: F401 - re-exported

MOTION_SCALE = 10.0  # metres -> decimetres for the advance and cross terms (the paper's scale)


class Outcome(IntEnum):
    """How an episode (a leg) stands after a step."""

    RUNNING = 0
    REACHED = 1
    TIPPED = 2
    OUT_OF_BOUNDS = 3
    TIMEOUT = 4


XTE_TO = ("line", "path")  # RewardConfig.xte_to


@dataclass(frozen=True)
class RewardConfig:
    """Episode-ending conditions and terminal rewards.

    :param bounding_box_m: edge of the training box (m); scales the terminal bonus/penalty and the bounds
    :param reach_radius_m: a waypoint counts as reached inside this distance (the T-18's arm length)
    :param tip_limit_rad: |roll| or |pitch| beyond this ends the episode as tipped (1.5 x the tilt limit)
    :param out_of_bounds_factor: |x_i - target_i| > factor * box / 2 on any axis ends the episode
    :param timeout_s: episode length limit (simulated seconds)
    :param motion_scale: factor on the advance and cross terms (10: decimetres)
    :param cross_weight: extra factor on the cross term only (1: the paper's reward)
    :param xte_weight: not in the paper (0 = off): a per-step penalty of xte_weight x (distance from the
        leg's start-target line at the step's end, m) x (seconds of the step), so holding a parallel line
        costs reward (the paper's cross term only charges motion across the line, not the offset)
    :param xte_to: what that penalty measures the distance to: "line" (the leg's start-target line, as above) or
        "path" (the planned path, as the product judges a flight: the nearer of the leg's segment and, on a leg
        of a chain, the previous leg's, so the capture transient after a turn, which is on the path, costs nothing)
    """

    bounding_box_m: float = 20.0
    reach_radius_m: float = 0.635
    tip_limit_rad: float = 1.5 * math.pi / 12
    out_of_bounds_factor: float = 1.5
    timeout_s: float = 20.0
    motion_scale: float = MOTION_SCALE
    cross_weight: float = 1.0
    xte_weight: float = 0.0
    xte_to: str = "line"

    def __post_init__(self) -> None:
        if self.xte_to not in XTE_TO:
            raise ValueError(f"RewardConfig.xte_to={self.xte_to!r}: expected one of {', '.join(XTE_TO)}")
        if not (math.isfinite(self.xte_weight) and self.xte_weight >= 0):
            raise ValueError(f"RewardConfig.xte_weight={self.xte_weight!r}: expected a finite value >= 0")
        if not (math.isfinite(self.cross_weight) and self.cross_weight >= 0):
            raise ValueError(f"RewardConfig.cross_weight={self.cross_weight!r}: expected a finite value >= 0")
        for name in ("bounding_box_m", "reach_radius_m", "tip_limit_rad", "out_of_bounds_factor", "timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"RewardConfig.{name}={value!r}: expected a finite value > 0")

    @property
    def terminal_bonus(self) -> float:
        """+ for reached, - for tipped / out of bounds: box x 20."""
        return self.bounding_box_m * 20.0

    @property
    def bound_m(self) -> float:
        return self.out_of_bounds_factor * self.bounding_box_m / 2.0


@dataclass(frozen=True)
class StepTerms:
    """The four per-step terms of the paper (each (n,) float64), the optional offset penalty and their sum."""

    time: np.ndarray
    turn: np.ndarray
    advance: np.ndarray
    cross: np.ndarray
    xte: np.ndarray | float = 0.0  # RewardConfig.xte_weight's term (0 unless enabled)

    @property
    def total(self) -> np.ndarray:
        return self.time + self.turn + self.advance + self.cross + self.xte


def path_distance_m(position_ned_m: np.ndarray, start_ned_m: np.ndarray, target_ned_m: np.ndarray,
                    previous_start_ned_m: np.ndarray) -> np.ndarray:
    """(n,) distance from each position to the planned path around its leg: the nearer of the leg's segment and
    the previous leg's (previous start to this start); a NaN previous start (a first leg) leaves the leg's alone.
    RewardConfig.xte_to "path": on a chain it is supervisor.metrics' path deviation (the same polyline_distance_m),
    whose nearest leg near a turn is one of these two."""
    chained = np.isfinite(previous_start_ned_m).all(axis=-1, keepdims=True)
    first = np.where(chained, previous_start_ned_m, start_ned_m)  # a first leg: a zero-length segment, no distance
    return polyline_distance_m(position_ned_m, np.stack([first, start_ned_m, target_ned_m], axis=-2))


def unit_vectors(start_ned_m: np.ndarray, target_ned_m: np.ndarray) -> np.ndarray:
    """u_hat = (target - start) / |target - start| per row; a zero-length leg gives the zero vector (no cross
    penalty is defined for it)."""
    d = np.asarray(target_ned_m, float) - np.asarray(start_ned_m, float)
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.divide(d, norm, out=np.zeros_like(d), where=norm > 1e-9)


def step_terms(position0_ned_m: np.ndarray, position1_ned_m: np.ndarray, yaw0_rad: np.ndarray,
               yaw1_rad: np.ndarray, u_hat: np.ndarray, step_time_s: np.ndarray | float,
               motion_scale: float = MOTION_SCALE, cross_weight: float = 1.0) -> StepTerms:
    """The per-step reward terms for a batch.

    :param position0_ned_m: (n, 3) position at the start of the step
    :param position1_ned_m: (n, 3) position at the end of the step (or at the episode's end inside it)
    :param yaw0_rad: (n,) yaw at the start of the step, in [-pi, pi)
    :param yaw1_rad: (n,) yaw at the end
    :param u_hat: (n, 3) unit vector from the leg start to its target
    :param step_time_s: simulated seconds of this step (scalar or (n,))
    :param motion_scale: factor on the motion terms (10 = decimetres)
    :param cross_weight: extra factor on the cross term (1 = the paper's)
    """
    dr = np.asarray(position1_ned_m, float) - np.asarray(position0_ned_m, float)
    n = dr.shape[0]
    time = -np.broadcast_to(np.asarray(step_time_s, float), (n,)).astype(float)
    turn = -(np.abs(np.asarray(yaw1_rad, float)) - np.abs(np.asarray(yaw0_rad, float)))
    advance = motion_scale * np.linalg.norm(dr, axis=-1)
    cross = -cross_weight * motion_scale * np.linalg.norm(np.cross(dr, np.asarray(u_hat, float)), axis=-1)
    return StepTerms(time=time, turn=turn, advance=advance, cross=cross)


def classify(position_error_ned_m: np.ndarray, euler_rad: np.ndarray, elapsed_s: np.ndarray,
             config: RewardConfig, corridor_distance_m: np.ndarray | None = None) -> np.ndarray:
    """Outcome per vehicle (int array of Outcome values). Precedence when several hold at once: tipped,
    out of bounds, reached, timed out (a crash is never excused by being close).

    :param position_error_ned_m: (n, 3) position minus the leg target
    :param euler_rad: (n, 3) roll, pitch, yaw (yaw is ignored)
    :param elapsed_s: (n,) simulated time since the episode began
    :param corridor_distance_m: (n,) distance to the leg's start-target segment. Given (chained legs of a
        longer path, which may be up to a box long and so start beyond the per-axis bound), out of bounds
        means leaving the corridor of half-width 1.5 * box / 2 around the segment; None (training, as the
        paper) means any |x_i - target_i| > 1.5 * box / 2.
    """
    err = np.asarray(position_error_ned_m, float)
    euler = np.asarray(euler_rad, float)
    elapsed = np.asarray(elapsed_s, float)
    outcome = np.full(err.shape[0], int(Outcome.RUNNING), dtype=np.int64)
    timed_out = elapsed > config.timeout_s - 1e-9
    outcome[timed_out] = Outcome.TIMEOUT
    reached = np.linalg.norm(err, axis=-1) < config.reach_radius_m
    outcome[reached] = Outcome.REACHED
    if corridor_distance_m is None:
        out = np.any(np.abs(err) > config.bound_m, axis=-1)
    else:
        out = ~(np.asarray(corridor_distance_m, float) <= config.bound_m)
    out |= ~np.all(np.isfinite(err), axis=-1)
    outcome[out] = Outcome.OUT_OF_BOUNDS
    tipped = np.any(np.abs(euler[:, :2]) > config.tip_limit_rad, axis=-1) | ~np.all(np.isfinite(euler), axis=-1)
    outcome[tipped] = Outcome.TIPPED
    return outcome


def terminal_reward(outcome: np.ndarray, distance_m: np.ndarray, config: RewardConfig) -> np.ndarray:
    """Bonus/penalty of eq. 2 per vehicle (0 while running).

    :param outcome: (n,) Outcome values
    :param distance_m: (n,) distance to the target at the end (used on timeout)
    """
    outcome = np.asarray(outcome)
    dist = np.nan_to_num(np.asarray(distance_m, float), nan=config.bound_m, posinf=config.bound_m)
    r = np.zeros(outcome.shape[0])
    r[outcome == Outcome.REACHED] = config.terminal_bonus
    r[(outcome == Outcome.TIPPED) | (outcome == Outcome.OUT_OF_BOUNDS)] = -config.terminal_bonus
    timeout = outcome == Outcome.TIMEOUT
    r[timeout] = -config.motion_scale * dist[timeout]
    return r
