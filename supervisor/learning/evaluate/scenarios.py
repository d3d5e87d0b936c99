"""The evaluation's scenarios: the paper's square, sweep, Langley and single-leg conditions and the rotated
square, each a set of seeded runs (starts, velocities, winds) that every controller flies alike."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from supervisor.learning.batch import TRAINING_TARGET_NED_M
from supervisor.learning.fly import LegSpec, RunSpec, WindChange

SCENARIOS = ("single", "square", "sweep", "langley", "rotated")
EXAMPLES_DIR = Path(__file__).resolve().parents[3] / "mission" / "examples"
SQUARE_HEADINGS_DEG = tuple(range(0, 360, 45))
# the "rotated" scenario: the square turned about its first corner, so that no leg runs along a N/E axis or a
# diagonal (the paper's square does, which hides anything that depends on the bearing, e.g. per-axis clipping)
ROTATED_SQUARE_DEG = 30.0
SWEEP_HEADINGS_DEG = (0, 90, 180, 270)
SWEEP_FORCES_N = (0.0, 2.0, 4.0, 5.0, 6.0, 8.0, 10.0)


def mission_path_ned_m(path: str | Path) -> np.ndarray:
    """The flown path (N, 3) of a mission file, in the mission's local NED frame (via the mission package)."""
    from mission.formats import load_mission  # the mission package's file loader

    mission = load_mission(path)
    return np.array([p for _, p in mission.path_ned_m()], dtype=float)


def _legs(path_ned_m: np.ndarray, box_m: float, start_ned_m: np.ndarray) -> list[LegSpec]:
    from mission.legs import plan_legs

    return [LegSpec(leg.start_ned_m, leg.target_ned_m, leg.is_item_end)
            for leg in plan_legs(path_ned_m, box_m, start_ned_m)]


def path_runs(path_ned_m: np.ndarray, box_m: float, winds: Sequence[tuple[float, float]], starts_per_wind: int,
              rng: np.random.Generator, label: str, changes: Sequence[Sequence[WindChange]] | None = None,
              offset_m: float | None = None) -> list[RunSpec]:
    """Runs of one path under each (force_n, from_heading_deg), each from its own random start."""
    half = box_m / 4 if offset_m is None else offset_m
    runs = []
    for w, (force, heading_deg) in enumerate(winds):
        for k in range(starts_per_wind):
            start = path_ned_m[0] + rng.uniform(-half, half, 3)
            start[2] = min(start[2], -2.0)
            velocity = rng.uniform(-1.5, 1.5, 3)
            runs.append(RunSpec(_legs(path_ned_m, box_m, start), start, velocity, force, math.radians(heading_deg),
                                wind_changes=changes[w] if changes else (),
                                label=f"{label} {force:g}N@{heading_deg:g} #{k}"))
    return runs


def single_leg_runs(n: int, box_m: float, force_n: float, heading_deg: float,
                    rng: np.random.Generator) -> list[RunSpec]:
    """Training-distribution legs: start uniform in the box around the target, velocity +-1.5 m/s."""
    runs = []
    for k in range(n):
        start = TRAINING_TARGET_NED_M + rng.uniform(-box_m / 2, box_m / 2, 3)
        runs.append(RunSpec([LegSpec(start, TRAINING_TARGET_NED_M.copy())], start, rng.uniform(-1.5, 1.5, 3),
                            force_n, math.radians(heading_deg), label=f"leg {force_n:g}N@{heading_deg:g} #{k}"))
    return runs


@dataclass
class Condition:
    """A set of runs flown by every controller: scenario, condition label, the runs, and grouping keys."""

    scenario: str
    label: str
    runs: list[RunSpec]
    force_n: float = 0.0
    heading_deg: float = 0.0


def rotated_about_first(path_ned_m: np.ndarray, angle_rad: float) -> np.ndarray:
    """The path turned by angle_rad (clockwise seen from above, i.e. from north towards east) about its first point."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return path_ned_m[0] + (path_ned_m - path_ned_m[0]) @ rot.T


def build_conditions(scenarios: Sequence[str], box_m: float, seed: int, wind: tuple[float, float] = (5.0, 90.0),
                     single_n: int = 30, square_starts: int = 10, sweep_starts: int = 5, rotated_starts: int = 5,
                     sweep_forces_n: Sequence[float] = SWEEP_FORCES_N) -> list[Condition]:
    """Every condition of the chosen scenarios, with their random starts drawn from ``seed``. Each scenario
    draws from its own stream, so a subset (``--scenario square``) flies exactly the runs of the full set."""

    def stream(name: str) -> np.random.Generator:
        return np.random.default_rng([seed, SCENARIOS.index(name)])

    conds: list[Condition] = []
    if "single" in scenarios:
        rng = stream("single")
        conds.append(Condition("single", "no wind", single_leg_runs(single_n, box_m, 0.0, 0.0, rng)))
        conds.append(Condition("single", f"{wind[0]:g} N from {wind[1]:g} deg",
                               single_leg_runs(single_n, box_m, wind[0], wind[1], rng), *wind))
    if "square" in scenarios or "sweep" in scenarios or "rotated" in scenarios:
        square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    for name, turn_deg, starts, tag in (("square", 0.0, square_starts, "sq"),
                                        ("rotated", ROTATED_SQUARE_DEG, rotated_starts, "rot")):
        if name not in scenarios:
            continue
        rng = stream(name)
        path = rotated_about_first(square, math.radians(turn_deg))
        conds.append(Condition(name, "no wind", path_runs(path, box_m, [(0.0, 0.0)], starts, rng, tag)))
        for h in SQUARE_HEADINGS_DEG:
            conds.append(Condition(name, f"5 N from {h} deg", path_runs(path, box_m, [(5.0, h)], starts, rng, tag),
                                   5.0, h))
    if "sweep" in scenarios:
        rng = stream("sweep")
        for h in SWEEP_HEADINGS_DEG:
            for f in sweep_forces_n:
                conds.append(Condition("sweep", f"{f:g} N from {h} deg",
                                       path_runs(square, box_m, [(f, h)], sweep_starts, rng, "sweep"), f, h))
    if "langley" in scenarios:
        rng = stream("langley")
        path = mission_path_ned_m(EXAMPLES_DIR / "langley.yaml")
        total_len = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        switch_s = 0.5 * total_len / 3.0
        for label, force, heading, changes in (
                ("no wind", 0.0, 0.0, None),
                ("5 N from 0 deg", 5.0, 0.0, None),
                (f"5 N from 0 deg from t = {switch_s:.0f} s", 0.0, 0.0, [[WindChange(switch_s, 5.0, 0.0)]])):
            conds.append(Condition("langley", label,
                                   path_runs(path, box_m, [(force, heading)], 1, rng, "langley", changes, 0.5),
                                   5.0 if changes else force, heading))
    return conds
