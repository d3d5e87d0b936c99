"""The evaluation's scenarios: the paper's square, sweep, Langley and single-leg conditions, the rotated square,
random multi-leg paths in random gusty winds (held-out seeds), the square near the tilt limit, the square flown
by a vehicle unlike the one trained for (model mismatch) and a user's own mission, each a set of seeded runs
(starts, velocities, winds) that every controller flies alike."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from supervisor.learning.batch import TRAINING_TARGET_NED_M
from supervisor.learning.fly import LegSpec, RunSpec, WindChange

SCENARIOS = ("single", "square", "sweep", "langley", "rotated", "random", "tilt", "mismatch", "mission")
# what `supervisor evaluate` flies without --scenario; "mission" only with --mission FILE
DEFAULT_SCENARIOS = SCENARIOS[:-1]
EXAMPLES_DIR = Path(__file__).resolve().parents[3] / "mission" / "examples"
SQUARE_HEADINGS_DEG = tuple(range(0, 360, 45))
PATH_WIND_N = 5.0  # the square's, Langley's and the mismatch's steady wind (the T-18's; weight_scale for others)
# the "rotated" scenario: the square turned about its first corner, so that no leg runs along a N/E axis or a
# diagonal (the paper's square does, which hides anything that depends on the bearing, e.g. per-axis clipping)
ROTATED_SQUARE_DEG = 30.0
SWEEP_HEADINGS_DEG = (0, 90, 180, 270)
SWEEP_FORCES_N = (0.0, 2.0, 4.0, 5.0, 6.0, 8.0, 10.0)
# random paths: winds uniform in 0..RANDOM_MAX_FORCE_N from any heading, gusts uniform in 0..RANDOM_MAX_GUSTS_N rms
RANDOM_MAX_FORCE_N = 20.0
RANDOM_MAX_GUSTS_N = 3.0
RANDOM_LEGS = (2, 6)  # legs per random path, inclusive
RANDOM_MIN_LEG_M = 2.0
# the held-out stream of the random paths: training draws from default_rng(seed) (or its own SeedSequence keys),
# never from a key carrying this tag, so no evaluation path is a training path whatever the seed
HELD_OUT_TAG = 0x4E1D_0E7A
TILT_FRACTION = 0.9  # the tilt-limit square: a steady wind needing this share of ANGLE_MAX to hold position
MISMATCH_MASS_SCALE = 1.2  # model mismatch: the vehicle is 20 % heavier ...
MISMATCH_MOTOR_LAG_SCALE = 2.0  # ... and its motors twice as slow as the airframe the policy was trained on


def tilt_limit_force_n(angle_max_cdeg: float, fraction: float = TILT_FRACTION,
                       airframe: Mapping[str, object] | str | None = None) -> float:
    """The steady wind force (N) the vehicle (``airframe``; None: the T-18) must lean ``fraction`` of ANGLE_MAX
    into to hold: m g tan(f * ANGLE_MAX)."""
    from sim_bridge.airframe import resolve_airframe

    fields = resolve_airframe(airframe)
    mass_kg, g_mpss = float(fields["mass_kg"]), float(fields["gravity_mpss"])
    return mass_kg * g_mpss * math.tan(fraction * math.radians(angle_max_cdeg / 100.0))


def weight_scale(airframe: Mapping[str, object] | str | None) -> float:
    """The flown vehicle's weight over the T-18's. The scenarios' wind forces are the T-18's; another airframe
    flies them times this, so every vehicle is asked the same lean (5 N on the T-18 is 1.4 N on the 3 kg octa:
    the 1.6 m/s wind of the SITL comparison)."""
    from sim_bridge.airframe import TAROT_T18, resolve_airframe

    fields = resolve_airframe(airframe)
    return (float(fields["mass_kg"]) * float(fields["gravity_mpss"])
            / (float(TAROT_T18["mass_kg"]) * float(TAROT_T18["gravity_mpss"])))


def mismatched_airframe(airframe: str | None, mass_scale: float, motor_lag_scale: float) -> dict[str, object]:
    """The vehicle the model-mismatch scenario flies: ``airframe`` (None: the T-18) heavier by ``mass_scale`` and
    with motors slower by ``motor_lag_scale``; inertia, thrust and the autopilot's hover throttle stay the
    airframe's, as a payload the autopilot was not told about would leave them. Given to BatchSim as its airframe."""
    from sim_bridge.airframe import scaled_airframe

    return scaled_airframe(airframe, mass_scale=mass_scale, motor_lag_scale=motor_lag_scale)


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
    mismatch: tuple[float, float] | None = None  # (mass scale, motor lag scale) of the flown vehicle


def random_path_runs(n: int, box_m: float, rng: np.random.Generator, force_scale: float = 1.0) -> list[RunSpec]:
    """n random multi-leg flights: 2-6 legs of 2 m .. box at turns uniform in 0..180 deg either way, split by the
    mission package's leg planner, each in its own wind (0..20 N from any heading) with gusts (0..3 N rms), both
    times ``force_scale`` (weight_scale), from a random start near the first point (as path_runs)."""
    from supervisor.learning.common.paths import PATH_ALTITUDE_NED_M

    runs = []
    for k in range(n):
        bearing = rng.uniform(-math.pi, math.pi)
        points = [np.array([0.0, 0.0, PATH_ALTITUDE_NED_M])]
        for _ in range(int(rng.integers(RANDOM_LEGS[0], RANDOM_LEGS[1] + 1))):
            length = rng.uniform(RANDOM_MIN_LEG_M, box_m)
            points.append(points[-1] + length * np.array([math.cos(bearing), math.sin(bearing), 0.0]))
            bearing += math.radians(rng.uniform(-180.0, 180.0))
        path = np.array(points)
        start = path[0] + rng.uniform(-box_m / 4, box_m / 4, 3)
        velocity = rng.uniform(-1.5, 1.5, 3)
        force = rng.uniform(0.0, RANDOM_MAX_FORCE_N) * force_scale
        heading_deg = rng.uniform(0.0, 360.0)
        gusts = rng.uniform(0.0, RANDOM_MAX_GUSTS_N) * force_scale
        runs.append(RunSpec(_legs(path, box_m, start), start, velocity, force, math.radians(heading_deg),
                            label=f"random #{k} {force:.1f}N@{heading_deg:.0f} gusts {gusts:.1f}N",
                            gusts_rms_n=gusts))
    return runs


@dataclass(frozen=True)
class UserMission:
    """A user's mission and winds (`supervisor evaluate --mission FILE --wind F@DEG ...`): one condition per wind,
    each flown as the legs the daemon would plan (mission.legs.mission_legs) from random starts near the path."""

    path: Path
    winds: tuple[tuple[float, float], ...]  # (force_n, from_heading_deg)
    gusts_rms_n: float = 0.0
    changes: tuple[tuple[float, float, float], ...] = ()  # (time_s, force_n, from_heading_deg)
    starts: int = 5


def mission_runs(mission_file: Path, box_m: float, force_n: float, heading_deg: float, starts: int,
                 rng: np.random.Generator, gusts_rms_n: float = 0.0,
                 changes: Sequence[WindChange] = ()) -> list[RunSpec]:
    """Runs of a mission file's legs as the daemon plans them (mission.legs.mission_legs from the vehicle's
    position, the mission's own box unless the policy's differs), from random starts near the first path point."""
    from mission.formats import load_mission
    from mission.legs import mission_legs

    mission = load_mission(mission_file)
    first = np.array(mission.path_ned_m()[0][1], dtype=float)
    runs = []
    for k in range(starts):
        start = first + rng.uniform(-box_m / 4, box_m / 4, 3)
        start[2] = min(start[2], -2.0)
        legs = [LegSpec(np.asarray(leg.start_ned_m, float), np.asarray(leg.target_ned_m, float), leg.is_item_end)
                for leg in mission_legs(mission, box_m=box_m, start_ned_m=start)]
        if not legs:
            raise ValueError(f"--mission {mission_file}: the mission has no positions to fly")
        runs.append(RunSpec(legs, start, rng.uniform(-1.5, 1.5, 3), force_n, math.radians(heading_deg),
                            wind_changes=tuple(changes), label=f"mission {force_n:g}N@{heading_deg:g} #{k}",
                            gusts_rms_n=gusts_rms_n))
    return runs


def rotated_about_first(path_ned_m: np.ndarray, angle_rad: float) -> np.ndarray:
    """The path turned by angle_rad (clockwise seen from above, i.e. from north towards east) about its first point."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return path_ned_m[0] + (path_ned_m - path_ned_m[0]) @ rot.T


def build_conditions(scenarios: Sequence[str], box_m: float, seed: int, wind: tuple[float, float] | None = None,
                     single_n: int = 30, square_starts: int = 10, sweep_starts: int = 5, rotated_starts: int = 5,
                     sweep_forces_n: Sequence[float] = SWEEP_FORCES_N, random_paths: int = 24,
                     tilt_starts: int = 3, mismatch_starts: int = 3, angle_max_cdeg: float | None = None,
                     mission: UserMission | None = None,
                     airframe: Mapping[str, object] | str | None = None) -> list[Condition]:
    """Every condition of the chosen scenarios, with their random starts drawn from ``seed``. Each scenario
    draws from its own stream, so a subset (``--scenario square``) flies exactly the runs of the full set.

    :param angle_max_cdeg: ANGLE_MAX the tilt-limit wind is computed for (default sim_bridge.params' default)
    :param mission: the user's mission and winds, flown as the scenario "mission"
    :param wind: the single legs' wind (force N, from deg), as given (default 5 N from 90 deg, scaled)
    :param airframe: the flown vehicle (None: the T-18): the scenarios' winds (not a given ``wind`` nor the
        mission's, which are the user's) are scaled to its weight (weight_scale)
    """
    scale = weight_scale(airframe)
    five_n = PATH_WIND_N * scale  # the single legs' too by default
    if wind is None:
        wind = (five_n, 90.0)

    def stream(name: str) -> np.random.Generator:
        if name == "random":
            return np.random.default_rng([seed, SCENARIOS.index(name), HELD_OUT_TAG])
        return np.random.default_rng([seed, SCENARIOS.index(name)])

    conds: list[Condition] = []
    if "single" in scenarios:
        rng = stream("single")
        conds.append(Condition("single", "no wind", single_leg_runs(single_n, box_m, 0.0, 0.0, rng)))
        conds.append(Condition("single", f"{wind[0]:.3g} N from {wind[1]:g} deg",
                               single_leg_runs(single_n, box_m, wind[0], wind[1], rng), *wind))
    if {"square", "sweep", "rotated", "tilt", "mismatch"} & set(scenarios):
        square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    for name, turn_deg, starts, tag in (("square", 0.0, square_starts, "sq"),
                                        ("rotated", ROTATED_SQUARE_DEG, rotated_starts, "rot")):
        if name not in scenarios:
            continue
        rng = stream(name)
        path = rotated_about_first(square, math.radians(turn_deg))
        conds.append(Condition(name, "no wind", path_runs(path, box_m, [(0.0, 0.0)], starts, rng, tag)))
        for h in SQUARE_HEADINGS_DEG:
            conds.append(Condition(name, f"{five_n:.3g} N from {h} deg",
                                   path_runs(path, box_m, [(five_n, h)], starts, rng, tag), five_n, h))
    if "sweep" in scenarios:
        rng = stream("sweep")
        for h in SWEEP_HEADINGS_DEG:
            for f in (f_t18 * scale for f_t18 in sweep_forces_n):
                conds.append(Condition("sweep", f"{f:.3g} N from {h} deg",
                                       path_runs(square, box_m, [(f, h)], sweep_starts, rng, "sweep"), f, h))
    if "langley" in scenarios:
        rng = stream("langley")
        path = mission_path_ned_m(EXAMPLES_DIR / "langley.yaml")
        total_len = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        switch_s = 0.5 * total_len / 3.0
        for label, force, heading, changes in (
                ("no wind", 0.0, 0.0, None),
                (f"{five_n:.3g} N from 0 deg", five_n, 0.0, None),
                (f"{five_n:.3g} N from 0 deg from t = {switch_s:.0f} s", 0.0, 0.0,
                 [[WindChange(switch_s, five_n, 0.0)]])):
            conds.append(Condition("langley", label,
                                   path_runs(path, box_m, [(force, heading)], 1, rng, "langley", changes, 0.5),
                                   five_n if changes else force, heading))
    if "random" in scenarios:
        rng = stream("random")
        conds.append(Condition("random", f"{random_paths} paths, 0-{RANDOM_MAX_FORCE_N * scale:.3g} N, gusts "
                               f"0-{RANDOM_MAX_GUSTS_N * scale:.3g} N rms",
                               random_path_runs(random_paths, box_m, rng, scale), RANDOM_MAX_FORCE_N * scale / 2))
    if "tilt" in scenarios:
        from sim_bridge.params import default_params

        rng = stream("tilt")
        angle = default_params()["ANGLE_MAX"] if angle_max_cdeg is None else angle_max_cdeg
        force = tilt_limit_force_n(angle, airframe=airframe)
        for h in SQUARE_HEADINGS_DEG:
            conds.append(Condition("tilt", f"{force:.1f} N from {h} deg",
                                   path_runs(square, box_m, [(force, h)], tilt_starts, rng, "tilt"), force, h))
    if "mismatch" in scenarios:
        rng = stream("mismatch")
        mm = (MISMATCH_MASS_SCALE, MISMATCH_MOTOR_LAG_SCALE)
        for h in SQUARE_HEADINGS_DEG:
            conds.append(Condition("mismatch", f"{five_n:.3g} N from {h} deg",
                                   path_runs(square, box_m, [(five_n, h)], mismatch_starts, rng, "mm"), five_n, h,
                                   mm))
    if mission is not None:
        rng = stream("mission")
        changes = [WindChange(t, f, math.radians(h)) for t, f, h in mission.changes]
        tail = "".join(f", then {f:g} N from {h:g} deg at t = {t:g} s" for t, f, h in mission.changes)
        gust = f", gusts {mission.gusts_rms_n:g} N rms" if mission.gusts_rms_n > 0 else ""
        for force, heading in mission.winds:
            conds.append(Condition("mission", f"{force:g} N from {heading:g} deg{gust}{tail}",
                                   mission_runs(mission.path, box_m, force, heading, mission.starts, rng,
                                                mission.gusts_rms_n, changes), force, heading))
    return conds
