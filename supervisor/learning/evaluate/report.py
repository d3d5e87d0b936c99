"""The numbers of an evaluation in words: per-run summaries, the tables by scenario, the verdict against
the issue's goals, the capture split and the error-for-time trade-off, and the markdown results page."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from supervisor.learning.evaluate import equal_time
from supervisor.learning.evaluate.controllers import REFERENCE_PREFIX, SLOW_PID_PREFIX, baseline_kind, is_baseline
from supervisor.learning.evaluate.runner import CAPTURE_TRANSIENT_M, Evaluation
from supervisor.learning.evaluate.scenarios import ROTATED_SQUARE_DEG, SCENARIOS, Condition
from supervisor.learning.fly import RunResult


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


SCENARIO_TITLES = {
    "single": "Single legs (the training task)", "square": "Square path, 5 N from 8 headings",
    "sweep": "Square path, wind magnitude sweep", "langley": "NASA Langley path",
    "rotated": f"Square path turned by {ROTATED_SQUARE_DEG:g} deg (no leg along an axis), 5 N from 8 headings",
    "random": "Random multi-leg paths in random gusty winds (held-out seeds)",
    "tilt": "Square path near the tilt limit (a steady wind needing 90 % of ANGLE_MAX)",
    "mismatch": "Model mismatch: square, 5 N from 8 headings, vehicle 20 % heavier with motors twice as slow",
    "mission": "Your mission",
}


SWEEP_ROWS_HIDDEN = 4
POOLED_LABEL = {"square": "all 8 headings", "rotated": "all 8 headings", "tilt": "all 8 headings",
                "mismatch": "all 8 headings", "single": "in wind", "sweep": "all conditions"}


def markdown_report(ev: Evaluation, command: str, figures: dict[str, str], provenance: str = "",
                    appendix: str = "", vehicle: str = "") -> str:
    """The results page: the command, the headline at equal time, the goals, a plain verdict, one table per
    scenario (with its equal-time reading), the figures, then ``appendix``. ``vehicle``: a paragraph on the
    flown airframe when it is not the T-18."""
    lines = ["# Results: learned supervisor vs PID-only", "",
             f"Every table and figure below was made by one command (seed {ev.seed}; {ev.wall_s:.0f} s wall for "
             f"every run){', ' + provenance if provenance else ''}:", "", "```", command, "```", "",
             *([vehicle, ""] if vehicle else []),
             "PID-only is the same autopilot with action 0 (setpoint = leg target); every controller flies the "
             "same starts and winds. **Path deviation** (the primary metric) = distance to the planned path (the "
             "polyline of the legs) from the first waypoint reached, per run its mean and 95th percentile "
             "(averaged over runs) and the largest over runs. XTE = the paper's cross-track error to the current "
             "leg's start-target line. Both sampled every 10 ms physics step (supervisor/metrics.py, as the "
             "daemon's flights). Time is compared to the kinematic minimum: every leg from rest to rest at v_max "
             "and a_max (L / v_max + v_max / a_max, or 2 sqrt(L / a_max) on a leg too short to reach v_max). "
             "**Equal time**: a controller that flies slower is compared with PID-only flown at the same time "
             "(PID-only's WPNAV_SPEED sweep, `pid@V`) and with the hand-written `ref-line` at the same time (its "
             "lookahead sweep, `ref-line@L`), the curves read linearly between their points.", ""]
    listed = ", ".join(f"`{n}` (scaling factor {ev.scaling_factors[n]:g})" for n in ev.controllers)
    lines += [f"Controllers: {listed}."
              + (" `ref-*` are hand-written reference supervisors (supervisor/learning/reference.py), not learned "
                 "policies: `ref-carrot` sees only the policy's observation, `ref-line` also knows the leg's line."
                 if any(n.startswith(REFERENCE_PREFIX) for n in ev.controllers) else "")
              + (f" `{SLOW_PID_PREFIX}V` is PID-only flown with WPNAV_SPEED lowered to V m/s (its time is against "
                 "the same kinematic minimum as everyone's): what flying slower buys without a supervisor."
                 if any(n.startswith(SLOW_PID_PREFIX) for n in ev.controllers) else ""), ""]
    lines += equal_time_headline(ev)
    tradeoff_fig = [(c, r) for c, r in figures.items() if r.endswith("tradeoff.png")]
    for caption, rel in tradeoff_fig:
        lines += [f"**{caption}**", "", f"![{caption}]({rel})", ""]
    lines += plain_verdict(ev)
    lines += goals(ev)
    for scenario in SCENARIOS:
        idxs = [i for i, c in enumerate(ev.conditions) if c.scenario == scenario]
        if not idxs:
            continue
        lines += [f"## {SCENARIO_TITLES[scenario]}", ""]
        pooled_row = len(idxs) > 1 and scenario != "langley"
        # with whole sweeps flown (SWEEP_ROWS_HIDDEN points or more) their points (pid@V, ref-line@L) are listed in
        # the pooled rows and the equal-time table, not condition by condition: a page of 13 controllers stays
        # readable
        sweep_points = [n for n in ev.controllers if n not in ("pid", equal_time.LINE_REFERENCE)
                        and (equal_time.in_pid_family(n) or equal_time.in_line_family(n))]
        hide = pooled_row and len(sweep_points) >= SWEEP_ROWS_HIDDEN
        shown = [n for n in ev.controllers if not (hide and n in sweep_points)]
        if len(shown) < len(ev.controllers):
            lines += [f"Condition by condition: {', '.join(f'`{n}`' for n in shown)}; every controller in the "
                      f"pooled rows (**{POOLED_LABEL.get(scenario, 'all conditions')}**).", ""]
        lines.append(TABLE_HEAD)
        for i in idxs:
            for name in shown:
                lines.append(_row(name, ev.conditions[i].label, summarise(ev.results[(i, name)])))
        if pooled_row:
            for name in ev.controllers:
                lines.append(_row(name, f"**{POOLED_LABEL.get(scenario, 'all conditions')}**",
                                  summarise(pooled(ev, scenario, name, equal_time.judged(scenario)))))
        lines.append("")
        lines += equal_time_table(ev, scenario)
        if scenario in ("square", "rotated"):
            lines += capture_table(ev, scenario)
    rest = {c: r for c, r in figures.items() if (c, r) not in tradeoff_fig}
    if rest:
        lines += ["## Figures", ""]
        for caption, rel in rest.items():
            lines += [f"**{caption}**", "", f"![{caption}]({rel})", ""]
    text = "\n".join(lines) + "\n"
    return text + ("\n" + appendix if appendix else "")


def plain_verdict(ev: Evaluation) -> list[str]:
    """Where each learned policy helps (path deviation below PID-only's at the same time) and where not."""
    policies = [n for n in ev.controllers if not is_baseline(n)]
    if "pid" not in ev.controllers or not policies:
        return []
    scen = [s for s in SCENARIOS if s in {c.scenario for c in ev.conditions} and s not in ("single", "sweep")]
    out = ["## Verdict in plain words", ""]
    for name in policies:
        helps, hurts = [], []
        for s in scen:
            r = next((x for x in equal_time_readings(ev, s) if x.name == name), None)
            if r is None or not np.isfinite(r.ratio):
                continue
            tag = f"{s} {r.ratio:.2f}x"
            (helps if r.ratio < 0.95 else hurts).append(tag)
        out.append(f"- `{name}` helps (path deviation < 0.95x PID-only's at the same time) on: "
                   f"{', '.join(helps) or 'none'}; does not on: {', '.join(hurts) or 'none'}.")
    best_line = [n for n in ev.controllers if equal_time.in_line_family(n)]
    if best_line:
        out.append("- `ref-line` (hand-written, knows the leg's line) is the bar a learned supervisor should clear; "
                   "see the ÷ ref-line column of each scenario's equal-time table.")
    return out + [""]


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
    out = ["## The earlier goal on leg-line XTE (issue 18's, kept for reproduction)", ""]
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
                       + (f"{baseline_kind(name)} ({'below' if ok else 'above'} the goal line)."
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


# -- equal time: each controller against PID-only's and ref-line's time-deviation curves ----------------------------

# the scenarios of issue 19's point 5 the equal-time goal is judged on (tilt has its own goal; sweep and single
# are the paper's, kept for reproduction)
EQUAL_TIME_SCENARIOS = ("square", "rotated", "langley", "random", "mismatch", "mission")
EQUAL_TIME_GOAL = 0.4  # the default policy's path deviation <= 0.4 x PID-only's at its own flight time
EQUAL_TIME_MAX_TIME = 1.03  # ... at no more than 1.03 x PID-only's flight time
MISMATCH_GOAL = 0.5
CALM_MAX_TIME = 1.02
TILT_MAX_DEV_M = 1.5


def time_deviation_points(ev: Evaluation, scenario: str, family: Callable[[str], bool]
                          ) -> dict[str, tuple[float, float]]:
    """{controller of the family: (flight time / kinematic minimum, mean path deviation (m))} on a scenario's
    judged conditions: the family's time-deviation curve, one point per controller."""
    pred = equal_time.judged(scenario)
    out = {}
    for name in ev.controllers:
        if family(name):
            runs = pooled(ev, scenario, name, pred)
            if runs:
                s = summarise(runs)
                out[name] = (s.time_ratio, s.path_dev_mean_m)
    return out


@dataclass(frozen=True)
class EqualTime:
    """A controller on a scenario against the curves at its own flight time."""

    name: str
    summary: Summary
    pid: equal_time.Reading  # PID-only's speed sweep at this controller's time
    line: equal_time.Reading  # ref-line's lookahead sweep at this controller's time
    pid_time_ratio: float  # PID-only's own (full-speed) time / kinematic minimum

    @property
    def ratio(self) -> float:
        """The headline: path deviation / PID-only's, read at this controller's flight time."""
        return self.summary.path_dev_mean_m / self.pid.value if self.pid.value > 0 else float("nan")

    @property
    def line_ratio(self) -> float:
        return self.summary.path_dev_mean_m / self.line.value if self.line.value > 0 else float("nan")

    @property
    def time_vs_pid(self) -> float:
        return self.summary.time_ratio / self.pid_time_ratio if self.pid_time_ratio > 0 else float("nan")


def equal_time_readings(ev: Evaluation, scenario: str) -> list[EqualTime]:
    """Every controller outside the two families (the policies, other references) on a scenario, read against
    PID-only's and ref-line's curves at its own flight time."""
    pid_pts = time_deviation_points(ev, scenario, equal_time.in_pid_family)
    line_pts = time_deviation_points(ev, scenario, equal_time.in_line_family)
    pid_t = pid_pts.get("pid", (float("nan"), float("nan")))[0]
    out = []
    for name in ev.controllers:
        if equal_time.in_pid_family(name) or equal_time.in_line_family(name):
            continue
        runs = pooled(ev, scenario, name, equal_time.judged(scenario))
        if not runs:
            continue
        s = summarise(runs)
        out.append(EqualTime(name, s, equal_time.read(list(pid_pts.values()), s.time_ratio),
                             equal_time.read(list(line_pts.values()), s.time_ratio), pid_t))
    return out


def _ratio(x: float) -> str:
    return f"{x:.2f}" if np.isfinite(x) else "n/a"


def _fmt_reading(r: equal_time.Reading) -> str:
    return "n/a (no curve)" if not np.isfinite(r.value) else f"{r.value:.3f}" + (f" ({r.note})" if r.note else "")


def equal_time_table(ev: Evaluation, scenario: str) -> list[str]:
    """The curves' points and every other controller read against them at its own flight time."""
    pid_pts = time_deviation_points(ev, scenario, equal_time.in_pid_family)
    line_pts = time_deviation_points(ev, scenario, equal_time.in_line_family)
    if not pid_pts:
        return []
    lines = ["Equal time: the curves (PID-only's speed sweep, ref-line's lookahead sweep) and every other controller "
             "read against them at its own flight time.", "",
             "| controller | time / kinematic min | path deviation mean (m) | PID-only's curve there (m) "
             "| ÷ PID-only at equal time | ref-line's curve there (m) | ÷ ref-line at equal time "
             "| time ÷ PID-only's |", "|---|---|---|---|---|---|---|---|"]
    for name, (t, d) in sorted({**pid_pts, **line_pts}.items(), key=lambda kv: (not equal_time.in_pid_family(kv[0]),
                                                                               kv[1][0])):
        lines.append(f"| {name} (curve point) | {t:.3f} | {d:.3f} | | | | | |")
    for r in equal_time_readings(ev, scenario):
        lines.append(f"| **{r.name}** | {r.summary.time_ratio:.3f} | {r.summary.path_dev_mean_m:.3f} "
                     f"| {_fmt_reading(r.pid)} | **{_ratio(r.ratio)}** | {_fmt_reading(r.line)} "
                     f"| {_ratio(r.line_ratio)} | {r.time_vs_pid:.3f} |")
    return lines + [""]


# an equal-time reading needs a curve: two or more points of a sweep
NO_PID_SWEEP = ("not judged at equal time: PID-only's speed sweep has fewer than two points (add --slow-baseline "
                "M/S, repeated, e.g. 2.5 2.0 1.5)")
NO_LINE_SWEEP = "not judged (add --reference line and --line-lookahead M, repeated)"


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def goals(ev: Evaluation) -> list[str]:
    """Issue 19's goals that an evaluation can judge, per learned policy, each with its figures and met / not met."""
    out = ["## Goals (issue 19)", ""]
    policies = [n for n in ev.controllers if not is_baseline(n)]
    if "pid" not in ev.controllers or not policies:
        return out + ["(no PID-only baseline or no learned policy in this evaluation)", ""]
    flown = {c.scenario for c in ev.conditions}
    for name in policies:
        out.append(f"### `{name}`")
        out.append("")
        for scenario in EQUAL_TIME_SCENARIOS:
            if scenario not in flown:
                continue
            r = next((x for x in equal_time_readings(ev, scenario) if x.name == name), None)
            if r is None:
                continue
            goal = MISMATCH_GOAL if scenario == "mismatch" else EQUAL_TIME_GOAL
            ok_ratio = r.ratio <= goal
            ok_time = scenario == "mismatch" or r.time_vs_pid <= EQUAL_TIME_MAX_TIME
            ok_line = not (r.line_ratio > 1.0) if np.isfinite(r.line_ratio) else False
            what = ("model mismatch (mass +20 %, motor lag x2)" if scenario == "mismatch"
                    else f"{scenario}, path deviation at equal time")
            time_goal = "" if scenario == "mismatch" else (
                f"; time {r.time_vs_pid:.3f}x PID-only's (goal <= {EQUAL_TIME_MAX_TIME}): {_met(ok_time)}")
            line_goal = "" if scenario == "mismatch" else (
                f"; below ref-line's curve: {NO_LINE_SWEEP}" if not np.isfinite(r.line.value) else
                f"; below ref-line's curve ({r.line_ratio:.2f}x it{', ' + r.line.note if r.line.note else ''}): "
                f"{_met(ok_line)}")
            if not np.isfinite(r.pid.value):
                out.append(f"- {what}: {r.summary.path_dev_mean_m:.3f} m at time {r.summary.time_ratio:.3f}, "
                           f"{NO_PID_SWEEP}{time_goal}{line_goal}.")
                continue
            out.append(f"- {what}: {r.summary.path_dev_mean_m:.3f} m = **{r.ratio:.2f}x** PID-only's "
                       f"{r.pid.value:.3f} m at time {r.summary.time_ratio:.3f}"
                       f"{' (' + r.pid.note + ')' if r.pid.note else ''} (goal <= {goal}): {_met(ok_ratio)}"
                       f"{time_goal}{line_goal}.")
        calm = [(sc, lambda c: c.force_n == 0) for sc in ("square", "rotated", "langley") if sc in flown]
        for scenario, pred in calm:
            # the Langley path's calm condition is its unswitched no-wind one
            if scenario == "langley":
                def pred(c: Condition) -> bool:
                    return c.label == "no wind"
            p, q = pooled(ev, scenario, "pid", pred), pooled(ev, scenario, name, pred)
            if not (p and q):
                continue
            sp, sq = summarise(p), summarise(q)
            t_rel = sq.time_ratio / sp.time_ratio
            out.append(f"- calm air, {scenario}: time {t_rel:.3f}x PID-only's (goal <= {CALM_MAX_TIME}): "
                       f"{_met(t_rel <= CALM_MAX_TIME)}; path deviation {sq.path_dev_mean_m:.3f} vs PID-only's "
                       f"{sp.path_dev_mean_m:.3f} m (goal: no worse): "
                       f"{_met(sq.path_dev_mean_m <= sp.path_dev_mean_m)}.")
        if "tilt" in flown:
            s = summarise(pooled(ev, "tilt", name))
            p = summarise(pooled(ev, "tilt", "pid"))
            out.append(f"- near the tilt limit (90 % of ANGLE_MAX): {100 * s.completed:.0f} % of runs complete "
                       f"(goal 100 %): {_met(s.completed == 1.0)}; max path deviation {s.path_dev_max_m:.2f} m "
                       f"(goal <= {TILT_MAX_DEV_M}): {_met(s.path_dev_max_m <= TILT_MAX_DEV_M)} (PID-only: "
                       f"{100 * p.completed:.0f} %, {p.path_dev_max_m:.2f} m).")
        out.append("")
    out += ["Not judged by this page: the 100 % of ANGLE_MAX safe stop (point 6, the daemon's), the daemon-vs-`fly()` "
            "agreement (a test: tests/integration) and the training time (the learning bench).", ""]
    return out


def equal_time_headline(ev: Evaluation) -> list[str]:
    """The page's first numbers: each policy's path deviation / PID-only's at its own flight time, by scenario."""
    scen = [s for s in SCENARIOS if s in {c.scenario for c in ev.conditions} and s not in ("single", "sweep")]
    rows = {s: {r.name: r for r in equal_time_readings(ev, s)} for s in scen}
    names = [n for n in ev.controllers if any(n in rows[s] for s in scen)]
    if not names or "pid" not in ev.controllers:
        return []
    lines = ["## Headline: path deviation ÷ PID-only's at the same flight time", "",
             "Each cell: the controller's mean path deviation divided by PID-only's speed sweep read at the "
             "controller's own flight time (* = outside the curve, extrapolated); in brackets its flight time "
             "against PID-only's at full speed. Lower is better; the goal for the default policy is <= 0.4.", "",
             "| controller | " + " | ".join(scen) + " |", "|---|" + "---|" * len(scen)]
    for n in names:
        cells = []
        for s in scen:
            r = rows[s].get(n)
            star = "*" if r is not None and not r.pid.inside and np.isfinite(r.ratio) else ""
            cells.append("" if r is None else f"{_ratio(r.ratio)}{star} (t {r.time_vs_pid:.2f}x)")
        lines.append(f"| `{n}` | " + " | ".join(cells) + " |")
    return lines + [""]
