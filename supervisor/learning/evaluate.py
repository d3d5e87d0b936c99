"""The paper's experiments, PID-only beside the learned supervisor on identical seeds, all batched.

Scenarios (``--scenario``, several allowed, default all):

* ``single``  - 30 training-distribution legs (random start in the box, random velocity, to the centre),
  without wind and in the evaluation wind (default 5 N from 90 deg); the paper's reward density plot.
* ``square``  - the square of ``mission/examples/square.yaml`` under 5 N from 8 headings (0..315 deg),
  10 random starts each; the paper's polar plot.
* ``sweep``   - the square under 0..10 N from 0/90/180/270 deg, 5 starts each; the degradation curve.
* ``langley`` - the NASA Langley path (``mission/examples/langley.yaml``) without wind, with 5 N from 0 deg,
  and with 5 N from 0 deg switched on halfway through the flight's kinematic minimum time.

Runs of a square/Langley flight start airborne at the first path point plus a random offset (uniform in
+-box/4 per axis, never below 2 m) with a random velocity (+-1.5 m/s per axis); every controller flies
the same starts. Metrics per run (supervisor.metrics, as for the daemon's flights): the path deviation
(distance to the planned path, the polyline of the legs, from the first waypoint reached; mean / p95 / max),
the paper's total reward (sum over legs), waypoints reached, the paper's mean and max cross-track error
(distance to the current leg's start->target line, every physics step), and flight time against the kinematic
minimum (rest to rest on every leg at WPNAV_SPEED and WPNAV_ACCEL).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_bridge.params import default_params, validate
from supervisor.learning.batch import TRAINING_TARGET_NED_M, EpisodeConfig
from supervisor.learning.fly import Controller, LegSpec, RunResult, RunSpec, WindChange, fly, pid_only
from supervisor.learning.reward import RewardConfig
from supervisor.policy import Contract, NumpyPolicy

SCENARIOS = ("single", "square", "sweep", "langley", "rotated")
EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "mission" / "examples"
SQUARE_HEADINGS_DEG = tuple(range(0, 360, 45))
# the "rotated" scenario: the square turned about its first corner, so that no leg runs along a N/E axis or a
# diagonal (the paper's square does, which hides anything that depends on the bearing, e.g. per-axis clipping)
ROTATED_SQUARE_DEG = 30.0
SWEEP_HEADINGS_DEG = (0, 90, 180, 270)
SWEEP_FORCES_N = (0.0, 2.0, 4.0, 5.0, 6.0, 8.0, 10.0)
REFERENCE_PREFIX = "ref-"
SLOW_PID_PREFIX = "pid@"  # PID-only flown at a lower WPNAV_SPEED: what slowing down alone buys
CAPTURE_TRANSIENT_M = 1.0  # fly()'s capture transient: the first metre of every leg after a waypoint


def is_baseline(name: str) -> bool:
    """PID-only, a slowed PID-only or a hand-written reference: compared with, not judged by the goal."""
    return name == "pid" or name.startswith((SLOW_PID_PREFIX, REFERENCE_PREFIX))


@dataclass
class NamedController:
    name: str
    act: Controller
    contract: Contract
    params: dict[str, float] = field(default_factory=dict)


def controller_from_policy(path: str | Path) -> NamedController:
    policy = NumpyPolicy.load(path)
    return NamedController(Path(path).stem, policy.act, policy.contract, dict(policy.metadata.gains))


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


@dataclass
class Evaluation:
    controllers: list[str]
    conditions: list[Condition]
    results: dict[tuple[int, str], list[RunResult]]  # (condition index, controller) -> runs
    wall_s: float
    seed: int
    scaling_factors: dict[str, float]  # controller -> its contract's scaling factor


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during evaluate(): ``partial`` holds the scenarios flown by every controller (None if
    none was), so that the caller can keep them."""

    def __init__(self, partial: Evaluation | None) -> None:
        super().__init__()
        self.partial = partial


def evaluate(controllers: Sequence[NamedController], conditions: Sequence[Condition], seed: int = 0,
             progress: Callable[[str], None] | None = None) -> Evaluation:
    """Fly every condition with every controller; all runs of one (scenario, controller) in one batch.

    :raises EvaluationInterrupted: on Ctrl-C / SIGTERM, with the scenarios completed so far
    """
    if not controllers:
        raise ValueError("nothing to evaluate: give at least one controller")
    # controllers may differ in scaling factor or steps_u (each flies its own contract) but not in the box:
    # the box sizes the scenarios' starts and the reward
    box_m = controllers[0].contract.bounding_box_m
    for c in controllers[1:]:
        if not math.isclose(c.contract.bounding_box_m, box_m):
            raise ValueError(f"controller {c.name} has a {c.contract.bounding_box_m} m bounding box, "
                             f"{controllers[0].name} {box_m} m: evaluate them separately")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise ValueError(f"controller names must differ (got {', '.join(names)})")
    reward = RewardConfig(bounding_box_m=box_m)
    # one yardstick for every controller's time: the kinematic minimum at the first controller's speed and
    # acceleration limits (a slowed baseline is slower against it, not "as fast" against its own)
    limits = {**default_params(), **controllers[0].params}
    v_max, a_max = limits["WPNAV_SPEED"] / 100.0, limits["WPNAV_ACCEL"] / 100.0
    t0 = time.perf_counter()
    results: dict[tuple[int, str], list[RunResult]] = {}
    by_scenario: dict[str, list[int]] = {}
    for i, cond in enumerate(conditions):
        by_scenario.setdefault(cond.scenario, []).append(i)
    done: list[str] = []  # scenarios flown by every controller
    try:
        for scenario, idxs in by_scenario.items():
            runs = [r for i in idxs for r in conditions[i].runs]
            for ctl in controllers:
                cfg = EpisodeConfig(contract=ctl.contract, reward=reward, params=dict(ctl.params))
                t1 = time.perf_counter()
                flown = fly(runs, ctl.act, cfg, seed=seed, v_max_mps=v_max, a_max_mpss=a_max,
                            capture_transient_m=CAPTURE_TRANSIENT_M)
                k = 0
                for i in idxs:
                    results[(i, ctl.name)] = flown[k:k + len(conditions[i].runs)]
                    k += len(conditions[i].runs)
                if ctl is controllers[-1]:
                    done.append(scenario)  # before its progress line: once that is out, the scenario is kept
                if progress:
                    progress(f"{scenario:8s} {ctl.name:14s} {len(runs):4d} runs in {time.perf_counter() - t1:6.1f} s")
    except KeyboardInterrupt:
        kept = [i for i, c in enumerate(conditions) if c.scenario in done]
        partial = Evaluation([c.name for c in controllers], [conditions[i] for i in kept],
                             {(j, c.name): results[(i, c.name)] for j, i in enumerate(kept) for c in controllers},
                             time.perf_counter() - t0, seed, {c.name: c.contract.scaling_factor for c in controllers})
        raise EvaluationInterrupted(partial if kept else None) from None
    return Evaluation([c.name for c in controllers], list(conditions), results, time.perf_counter() - t0, seed,
                      {c.name: c.contract.scaling_factor for c in controllers})


# --- summaries ----------------------------------------------------------------------------------------


@dataclass
class Summary:
    n: int
    reward_mean: float
    reward_std: float
    completed: float  # fraction of runs reaching every leg
    waypoints: str  # "reached/total" summed over runs
    xte_mean_m: float
    xte_max_m: float
    time_ratio: float
    failures: int
    capture_xte_m: float  # the part of xte_mean_m accumulated in capture transients
    capture_time_fraction: float
    path_dev_mean_m: float  # mean over runs of each run's mean distance to the planned path
    path_dev_p95_m: float  # mean over runs of each run's 95th percentile
    path_dev_max_m: float  # the largest over the runs


def summarise(runs: Sequence[RunResult]) -> Summary:
    rewards = np.array([r.total_reward for r in runs])
    dev = [r.metrics.path_deviation for r in runs if r.metrics.path_deviation.samples]
    return Summary(
        path_dev_mean_m=float(np.mean([d.mean_m for d in dev])) if dev else float("nan"),
        path_dev_p95_m=float(np.mean([d.p95_m for d in dev])) if dev else float("nan"),
        path_dev_max_m=float(np.max([d.max_m for d in dev])) if dev else float("nan"),
        n=len(runs), reward_mean=float(rewards.mean()), reward_std=float(rewards.std()),
        completed=float(np.mean([r.completed for r in runs])),
        waypoints=f"{sum(r.waypoints_reached for r in runs)}/{sum(r.n_waypoints for r in runs)}",
        xte_mean_m=float(np.mean([r.mean_xte_m for r in runs])), xte_max_m=float(np.max([r.max_xte_m for r in runs])),
        time_ratio=float(np.mean([r.time_ratio for r in runs if r.completed])) if any(r.completed for r in runs)
        else float("nan"),
        failures=sum(bool(r.failure) for r in runs),
        capture_xte_m=float(np.mean([r.capture_xte_m for r in runs])),
        capture_time_fraction=float(np.mean([r.capture_time_fraction for r in runs])))


def pooled(ev: Evaluation, scenario: str, controller: str, pred: Callable[[Condition], bool] = lambda c: True
           ) -> list[RunResult]:
    return [r for i, c in enumerate(ev.conditions) if c.scenario == scenario and pred(c)
            for r in ev.results[(i, controller)]]


def _row(name: str, label: str, s: Summary) -> str:
    return (f"| {label} | {name} | {s.path_dev_mean_m:.3f} / {s.path_dev_p95_m:.3f} / {s.path_dev_max_m:.2f} "
            f"| {s.reward_mean:.1f} ± {s.reward_std:.1f} | {s.waypoints} "
            f"| {100 * s.completed:.0f} % | {s.xte_mean_m:.3f} | {s.xte_max_m:.2f} | {s.time_ratio:.2f} "
            f"| {s.failures} |")


TABLE_HEAD = ("| condition | controller | path deviation mean / p95 / max (m) | total reward (mean ± sd) "
              "| waypoints reached | runs complete "
              "| mean XTE (m) | max XTE (m) | time / kinematic min | tipped/out |\n"
              "|---|---|---|---|---|---|---|---|---|---|")


def markdown_report(ev: Evaluation, command: str, figures: dict[str, str]) -> str:
    """The results page: headline verdicts first, then one table per scenario, then the figures."""
    lines = ["# Results: learned supervisor vs PID-only", "",
             f"Generated by `{command}` (seed {ev.seed}; {ev.wall_s:.0f} s wall for every run below). "
             "PID-only is the same autopilot with action 0 (setpoint = leg target); every controller flies the "
             "same starts and winds. Path deviation = distance to the planned path (the polyline of the legs) from "
             "the first waypoint reached, per run its mean and 95th percentile (averaged over runs) and the largest "
             "over runs. XTE = the paper's cross-track error to the current leg's start-target line. Both sampled "
             "every 10 ms physics step (supervisor/metrics.py, as the daemon's flights). Time is compared to the "
             "kinematic minimum: every leg from rest to rest at v_max and a_max (L / v_max + v_max / a_max, or "
             "2 sqrt(L / a_max) on a leg too short to reach v_max).",
             ""]
    listed = ", ".join(f"`{n}` (scaling factor {ev.scaling_factors[n]:g})" for n in ev.controllers)
    lines += [f"Controllers: {listed}."
              + (" `ref-*` are hand-written reference supervisors (supervisor/learning/reference.py), not learned "
                 "policies: `ref-carrot` sees only the policy's observation, `ref-line` also knows the leg's line."
                 if any(n.startswith(REFERENCE_PREFIX) for n in ev.controllers) else "")
              + (f" `{SLOW_PID_PREFIX}V` is PID-only flown with WPNAV_SPEED lowered to V m/s (its time is against "
                 "the same kinematic minimum as everyone's): what flying slower buys without a supervisor."
                 if any(n.startswith(SLOW_PID_PREFIX) for n in ev.controllers) else ""), ""]
    lines += headline(ev)
    titles = {"single": "Single legs (the training task)", "square": "Square path, 5 N from 8 headings",
              "sweep": "Square path, wind magnitude sweep", "langley": "NASA Langley path",
              "rotated": f"Square path turned by {ROTATED_SQUARE_DEG:g} deg (no leg along an axis), "
                         "5 N from 8 headings"}
    for scenario in SCENARIOS:
        idxs = [i for i, c in enumerate(ev.conditions) if c.scenario == scenario]
        if not idxs:
            continue
        lines += [f"## {titles[scenario]}", "", TABLE_HEAD]
        for i in idxs:
            for name in ev.controllers:
                lines.append(_row(name, ev.conditions[i].label, summarise(ev.results[(i, name)])))
        if scenario in ("square", "rotated"):
            for name in ev.controllers:
                lines.append(_row(name, "**all 8 headings**",
                                  summarise(pooled(ev, scenario, name, lambda c: c.force_n > 0))))
        lines.append("")
        if scenario in ("square", "rotated"):
            lines += capture_table(ev, scenario)
    if figures:
        lines += ["## Figures", ""]
        for caption, rel in figures.items():
            lines += [f"**{caption}**", "", f"![{caption}]({rel})", ""]
    return "\n".join(lines) + "\n"


def capture_table(ev: Evaluation, scenario: str) -> list[str]:
    """Where the mean XTE of a path in wind comes from: the capture transients (the first metre of every leg
    after a waypoint, where the vehicle starts up to the capture radius off the new line) and the rest."""
    wind = pooled(ev, scenario, "pid", lambda c: c.force_n > 0) if "pid" in ev.controllers else []
    half = 0.5 * summarise(wind).xte_mean_m if wind else float("nan")
    lines = [f"Where the error is (all 8 headings): the mean XTE split into the capture transients (the first "
             f"{CAPTURE_TRANSIENT_M:g} m of every leg after a waypoint) and the rest of the flight. The goal line, "
             f"half of PID-only's mean, is {half:.3f} m.", "",
             "| controller | mean XTE (m) | of it in capture transients (m) | elsewhere (m) "
             "| flight time in capture transients | time / kinematic min |", "|---|---|---|---|---|---|"]
    for name in ev.controllers:
        s = summarise(pooled(ev, scenario, name, lambda c: c.force_n > 0))
        lines.append(f"| {name} | {s.xte_mean_m:.3f} | {s.capture_xte_m:.3f} | {s.xte_mean_m - s.capture_xte_m:.3f} "
                     f"| {100 * s.capture_time_fraction:.0f} % | {s.time_ratio:.2f} |")
    return lines + [""]


def headline(ev: Evaluation) -> list[str]:
    """The issue's goals, checked against the numbers: under wind RL reaches every waypoint with <= 50 % of
    PID-only's mean XTE; without wind RL is within 2 % of PID-only."""
    out = ["## Verdict", ""]
    rl = [c for c in ev.controllers if c != "pid"]
    if "pid" not in ev.controllers or not rl:
        return out + ["(no PID-only baseline or no policy in this evaluation)", ""]
    for scenario, wind_pred, calm_pred in (
            ("square", lambda c: c.force_n > 0, lambda c: c.force_n == 0),
            ("rotated", lambda c: c.force_n > 0, lambda c: c.force_n == 0),
            ("single", lambda c: c.force_n > 0, lambda c: c.force_n == 0)):
        pid_w = pooled(ev, scenario, "pid", wind_pred)
        if not pid_w:
            continue
        pid_c = pooled(ev, scenario, "pid", calm_pred)
        sw, sc = summarise(pid_w), summarise(pid_c) if pid_c else None
        for name in rl:
            rw = summarise(pooled(ev, scenario, name, wind_pred))
            ratio = rw.xte_mean_m / sw.xte_mean_m if sw.xte_mean_m > 0 else float("nan")
            all_wp = rw.completed == 1.0
            ok = all_wp and ratio <= 0.5
            out.append(f"- **{scenario}, in wind, `{name}`**: mean XTE {rw.xte_mean_m:.3f} m vs PID-only "
                       f"{sw.xte_mean_m:.3f} m (ratio {ratio:.2f}, goal <= 0.50); every waypoint reached in "
                       f"{100 * rw.completed:.0f} % of runs (PID-only {100 * sw.completed:.0f} %); reward "
                       f"{rw.reward_mean:.1f} vs {sw.reward_mean:.1f}, time {rw.time_ratio:.2f} vs "
                       f"{sw.time_ratio:.2f} of the kinematic minimum. "
                       + (f"{_baseline_kind(name)} ({'below' if ok else 'above'} the goal line)."
                          if is_baseline(name) else f"Goal {'MET' if ok else 'NOT met'}."))
            if sc is not None:
                rc = summarise(pooled(ev, scenario, name, calm_pred))
                rel = (rc.reward_mean - sc.reward_mean) / abs(sc.reward_mean) if sc.reward_mean else float("nan")
                xte_rel = rc.xte_mean_m / sc.xte_mean_m - 1 if sc.xte_mean_m > 0 else float("nan")
                ok_c = rel >= -0.02
                ok_x = xte_rel <= 0.02
                out.append(f"- **{scenario}, no wind, `{name}`**: reward {rc.reward_mean:.1f} vs PID-only "
                           f"{sc.reward_mean:.1f} ({100 * rel:+.1f} %): within 2 % {'YES' if ok_c else 'NO'}; "
                           f"mean XTE {rc.xte_mean_m:.3f} vs {sc.xte_mean_m:.3f} m ({100 * xte_rel:+.0f} %): "
                           f"within 2 % {'YES' if ok_x else 'NO'}.")
    out.append("")
    return out


def tradeoff(ev: Evaluation, scenario: str) -> dict[str, tuple[float, float]]:
    """{controller: (flight time / kinematic minimum, mean XTE / PID-only's mean XTE)} over a path's wind
    conditions: where each controller sits on the error-for-time trade-off (PID-only at (t, 1))."""
    def in_wind(c: Condition) -> bool:
        return c.force_n > 0

    pid_runs = pooled(ev, scenario, "pid", in_wind) if "pid" in ev.controllers else []
    base_xte_m = summarise(pid_runs).xte_mean_m if pid_runs else 0.0
    if not base_xte_m > 0:
        return {}
    out = {}
    for name in ev.controllers:
        s = summarise(pooled(ev, scenario, name, in_wind))
        out[name] = (s.time_ratio, s.xte_mean_m / base_xte_m)
    return out


# --- figures --------------------------------------------------------------------------------------------


def write_figures(ev: Evaluation, out_dir: str | Path, rel_prefix: str = "figures") -> dict[str, str]:
    """Track overlays, polar plot of reward by heading, degradation curve, reward density. Returns
    {caption: relative path}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, str] = {}
    colours = {name: f"C{k}" for k, name in enumerate(ev.controllers)}

    def save(fig: object, name: str, caption: str) -> None:
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        figs[caption] = f"{rel_prefix}/{name}"

    for scenario, title in (("square", "square"), ("rotated", f"square turned {ROTATED_SQUARE_DEG:g} deg")):
        sq = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == scenario and c.heading_deg in (0, 90)
              and c.force_n > 0]
        if not sq:
            continue
        fig, axes = plt.subplots(1, len(sq), figsize=(5 * len(sq), 5))
        for ax, (i, c) in zip(np.atleast_1d(axes), sq, strict=True):
            for name in ev.controllers:
                r = ev.results[(i, name)][0]
                if len(r.track_ned_m):
                    ax.plot(r.track_ned_m[:, 1], r.track_ned_m[:, 0], color=colours[name], label=name, lw=1.2)
            run = c.runs[0]
            pts = np.array([leg.target_ned_m for leg in run.legs])
            ax.plot(pts[:, 1], pts[:, 0], "kx", ms=8)
            ax.set_title(f"{title}, {c.label}")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal")
            ax.legend()
        save(fig, f"tracks_{scenario}.png",
             f"{title[0].upper() + title[1:]} tracks (first start) under 5 N from 0 and 90 deg; x = leg targets")
    panels = [(sc, tradeoff(ev, sc)) for sc in ("square", "rotated")]
    panels = [(sc, pts) for sc, pts in panels if pts]
    if panels:
        fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.5), squeeze=False)
        for ax, (scenario, pts) in zip(axes[0], panels, strict=True):
            # PID-only at its own and at lowered speeds: what slowing down alone buys
            pid_line = sorted(v for n, v in pts.items() if n == "pid" or n.startswith(SLOW_PID_PREFIX))
            ax.plot(*zip(*pid_line, strict=True), "k--", lw=1, zorder=1, label="PID-only, slowed")
            for name, (t, x) in pts.items():
                ax.plot(t, x, "o", color=colours[name], ms=7, zorder=2)
                ax.annotate(name, (t, x), textcoords="offset points", xytext=(5, 4), fontsize=8)
            ax.axhline(0.5, color="C3", lw=1, ls=":", label="goal: 0.5 x PID-only")
            ax.set_xlabel("flight time / kinematic minimum")
            ax.set_ylabel("mean XTE / PID-only's")
            ax.set_title(f"{scenario}, 5 N from 8 headings", fontsize=10)
            ax.legend(fontsize=8, loc="upper right")
        save(fig, "tradeoff.png", "Error for time: mean cross-track error (relative to PID-only) against flight "
                                  "time, square paths in wind; the dashed line is PID-only flown slower")
    lg = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "langley"]
    if lg:
        fig, axes = plt.subplots(1, len(lg), figsize=(5.5 * len(lg), 5.5))
        for ax, (i, c) in zip(np.atleast_1d(axes), lg, strict=True):
            for name in ev.controllers:
                r = ev.results[(i, name)][0]
                if len(r.track_ned_m):
                    ax.plot(r.track_ned_m[:, 1], r.track_ned_m[:, 0], color=colours[name], lw=1.0,
                            label=f"{name} ({r.waypoints_reached}/{r.n_waypoints} wp)")
            pts = np.array([leg.target_ned_m for leg in c.runs[0].legs if leg.is_item_end])
            ax.plot(pts[:, 1], pts[:, 0], "kx", ms=7)
            ax.set_title(f"Langley, {c.label}", fontsize=9)
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal")
            ax.legend(fontsize=8)
        save(fig, "tracks_langley.png", "Langley path tracks")
    polar = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "square" and c.force_n > 0]
    if polar:
        fig = plt.figure(figsize=(5.5, 5.5))
        ax = fig.add_subplot(projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        th = np.radians([c.heading_deg for _, c in polar] + [polar[0][1].heading_deg])
        for name in ev.controllers:
            vals = [np.mean([r.total_reward for r in ev.results[(i, name)]]) for i, _ in polar]
            ax.plot(th, vals + vals[:1], "o-", color=colours[name], label=name)
        ax.set_title("square: mean total reward by wind heading (5 N)")
        ax.legend(loc="lower right", fontsize=8)
        save(fig, "polar_square.png", "Mean square reward by the heading the 5 N wind comes from")
    sweep = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "sweep"]
    if sweep:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        forces = sorted({c.force_n for _, c in sweep})
        # one line per controller, the mean over the wind headings, shaded between the best and worst heading
        for ax, metric in ((axes[0], lambda r: r.total_reward), (axes[1], lambda r: r.mean_xte_m)):
            for name in ev.controllers:
                per = np.array([[np.mean([metric(r) for r in ev.results[(i, name)]])
                                 for f in forces for i, c in sweep if c.heading_deg == h and c.force_n == f]
                                for h in SWEEP_HEADINGS_DEG])  # (headings, forces)
                ax.plot(forces, per.mean(axis=0), "o-", ms=3, color=colours[name], label=name)
                ax.fill_between(forces, per.min(axis=0), per.max(axis=0), color=colours[name], alpha=0.12)
        axes[0].set_xlabel("wind force (N)")
        axes[0].set_ylabel("mean total reward (square)")
        axes[1].set_xlabel("wind force (N)")
        axes[1].set_ylabel("mean cross-track error (m)")
        axes[1].legend(fontsize=7)
        save(fig, "degradation.png", "Degradation with wind magnitude (square; mean over the winds from "
                                      "0/90/180/270 deg, shaded from the best to the worst heading)")
    single = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "single"]
    if single:
        fig, axes = plt.subplots(1, len(single), figsize=(5.5 * len(single), 4))
        for ax, (i, c) in zip(np.atleast_1d(axes), single, strict=True):
            allr = np.concatenate([[r.total_reward for r in ev.results[(i, n)]] for n in ev.controllers])
            bins = np.linspace(allr.min() - 1, allr.max() + 1, 30)
            for name in ev.controllers:
                ax.hist([r.total_reward for r in ev.results[(i, name)]], bins=bins, alpha=0.5, density=True,
                        color=colours[name], label=name)
            ax.set_title(f"single legs, {c.label}")
            ax.set_xlabel("episode reward")
            ax.legend()
        save(fig, "reward_density.png", "Reward density over single training-distribution legs")
    return figs


def _baseline_kind(name: str) -> str:
    return "Hand-written reference" if name.startswith(REFERENCE_PREFIX) else "Slowed PID-only baseline"


def pid_controller(contract: Contract, params: dict[str, float], speed_mps: float | None = None) -> NamedController:
    """PID-only (action 0) on the given gains; with ``speed_mps``, flown with WPNAV_SPEED lowered to it and named
    ``pid@SPEED``."""
    if speed_mps is None:
        return NamedController("pid", pid_only, contract, dict(params))
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"slowed baseline speed {speed_mps!r} m/s (expected > 0)")
    slowed = {**params, "WPNAV_SPEED": 100.0 * speed_mps}
    validate({"WPNAV_SPEED": slowed["WPNAV_SPEED"]})  # raises with ArduPilot's range on a speed out of it
    return NamedController(f"{SLOW_PID_PREFIX}{speed_mps:g}", pid_only, contract, slowed)


def reference_named(name: str, box_m: float, params: dict[str, float],
                    scaling_factor: float | None = None) -> NamedController:
    """A hand-written reference supervisor (supervisor.learning.reference) with the paper's contract
    (scaling factor 0.12 unless given) for the box, on the given autopilot gains; named ``ref-NAME``."""
    from supervisor.learning.reference import reference_controller

    kw = {} if scaling_factor is None else {"scaling_factor": scaling_factor}
    contract = Contract.with_box(box_m, **kw)
    return NamedController(f"{REFERENCE_PREFIX}{name}", reference_controller(name, contract), contract, dict(params))
