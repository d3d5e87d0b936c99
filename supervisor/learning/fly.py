"""Batched multi-leg flights: many runs (each a chain of legs) flown at once under one controller.

This is the paper's operating phase (Algorithm 3) on the batched simulator: each run starts airborne at a
given state, flies its legs in order with the policy supervising, and moves on to the next leg without
touching the autopilot (integrators kept). A leg that times out counts as a missed target and the run moves
on; a tipped or out-of-bounds leg ends the run. Out of bounds here means leaving the corridor of
half-width 1.5 * box / 2 around the leg (a leg may be a whole box long, beyond the per-axis training bound).
Per-run metrics (supervisor.metrics, the same module that judges the daemon's flights) are sampled every
physics step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.core import BatchSim
from supervisor.learning import interrupt
from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.reward import Outcome, cross_track_error_m
from supervisor.metrics import FlightJudge, FlightMetrics, PlannedPath

Controller = Callable[[np.ndarray], np.ndarray]  # scaled observations (k, n) -> actions (k, 3) in [-1, 1]


def pid_only(observation: np.ndarray) -> np.ndarray:
    """The baseline: action 0, i.e. the setpoint is the leg target itself (plain waypoint following)."""
    return np.zeros((observation.shape[0], 3))


@dataclass(frozen=True)
class LegSpec:
    start_ned_m: np.ndarray
    target_ned_m: np.ndarray
    is_item_end: bool = True

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.target_ned_m - self.start_ned_m))


@dataclass(frozen=True)
class WindChange:
    """Set the wind of a run at a simulated time (s since the run began)."""

    time_s: float
    force_n: float
    from_heading_rad: float


@dataclass
class RunSpec:
    """One flight: initial state, legs, wind (and optional later changes)."""

    legs: Sequence[LegSpec]
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    force_n: float = 0.0
    from_heading_rad: float = 0.0
    wind_changes: Sequence[WindChange] = ()
    label: str = ""
    gusts_rms_n: float = 0.0  # the simulator's seeded Dryden-type gusts on top of the mean wind (rms force, N)


@dataclass
class RunResult:
    label: str
    total_reward: float
    legs_reached: int
    n_legs: int
    waypoints_reached: int
    n_waypoints: int
    completed: bool  # every leg reached
    failure: str  # "" or the outcome that ended the run early ("tipped", "out_of_bounds")
    mean_xte_m: float  # the paper's leg-line XTE (metrics.leg_line_xte), kept under its old name
    max_xte_m: float
    capture_xte_m: float  # the part of mean_xte_m accumulated in capture transients (fly()'s capture_transient_m)
    capture_time_fraction: float  # the share of the flight time spent in them
    time_s: float
    kinematic_min_s: float
    track_ned_m: np.ndarray  # (k, 3) positions, decimated
    leg_rewards: list[float]
    metrics: FlightMetrics  # everything above and the path deviation, as supervisor.metrics judges any flight

    @property
    def time_ratio(self) -> float:
        return self.time_s / self.kinematic_min_s if self.kinematic_min_s > 0 else float("nan")

    @property
    def path_deviation_mean_m(self) -> float:
        return self.metrics.path_deviation.mean_m

    @property
    def path_deviation_p95_m(self) -> float:
        return self.metrics.path_deviation.p95_m

    @property
    def path_deviation_max_m(self) -> float:
        return self.metrics.path_deviation.max_m


def _next_end(legs: Sequence[LegSpec], k: int) -> np.ndarray:
    """The end of the leg after leg k (contract v2's preview), NaN after the last one."""
    return np.asarray(legs[k + 1].target_ned_m, float) if k + 1 < len(legs) else np.full(3, np.nan)


def fly(runs: Sequence[RunSpec], controller: Controller, config: EpisodeConfig, *, seed: int = 0,
        v_max_mps: float | None = None, a_max_mpss: float | None = None, track_every: int = 10,
        max_time_s: float | None = None, settle_s: float = 8.0,
        capture_transient_m: float = 1.0, prepare_sim: Callable[[BatchSim], None] | None = None
        ) -> list[RunResult]:
    """Fly every run at once on one BatchSim; returns one result per run (same order).

    :param runs: the flights
    :param controller: observation batch -> action batch (a NumpyPolicy's ``act`` or ``pid_only``); one with
        ``needs_leg = True`` is also given the legs' start and target and the vehicles' NED position and
        velocity (the line-aware reference of supervisor.learning.reference), one with ``needs_index = True``
        the indices of the runs the observations belong to (a population of candidates, supervisor.learning.evolve)
    :param config: contract, reward and autopilot parameters (its wind is unused: each run has its own)
    :param seed: simulator seed
    :param v_max_mps: speed for the kinematic minimum (default WPNAV_SPEED of the simulator)
    :param a_max_mpss: acceleration for the kinematic minimum (default WPNAV_ACCEL)
    :param track_every: keep every k-th physics step of each track
    :param max_time_s: hard stop (default: every leg timing out, plus one second)
    :param settle_s: before the run, every vehicle hovers this long at its start in its initial wind, then is
        put back to its start state with the autopilot state kept: the integrators have trimmed out the wind,
        as for a real vehicle that took off and hovered before its mission (0: start from a zeroed autopilot)
    :param capture_transient_m: a leg that begins at a waypoint the vehicle has just flown to (every leg but a
        run's first) is in its capture transient until the vehicle has first come this far along it; the
        cross-track error sampled there is also reported apart (``capture_xte_m``). The vehicle switches legs
        on entering the capture radius, i.e. up to that radius off the new leg's line on a 90 deg turn, and no
        supervisor that sees only the current leg can start the turn earlier.
    :param prepare_sim: called with the simulator before the runs begin (e.g. a model mismatch: the evaluation
        flies a heavier vehicle than the policy was trained on)
    """
    n = len(runs)
    batch = LegBatch(n, config, seed=seed)
    batch.corridor_bounds = True  # legs of a path may be a full box long: bound the corridor, not the box
    sim = batch.sim
    params = sim.params
    v_max = v_max_mps if v_max_mps is not None else params.get("WPNAV_SPEED", 300.0) / 100.0
    a_max = a_max_mpss if a_max_mpss is not None else params.get("WPNAV_ACCEL", 250.0) / 100.0
    start_pos = np.array([r.position_ned_m for r in runs], float)
    sim.set_wind(None, force_n=np.array([r.force_n for r in runs], float),
                 from_heading_rad=np.array([r.from_heading_rad for r in runs], float))
    sim.set_turbulence(None, intensity=np.array([r.gusts_rms_n for r in runs], float))
    if prepare_sim is not None:
        prepare_sim(sim)
    if settle_s > 0:
        sim.reset(None, position_ned_m=start_pos, velocity_ned_mps=np.zeros((n, 3)), yaw_rad=0.0, airborne=True,
                  reset_controller=True)
        sim.set_target(None, position_ned_m=start_pos)
        sim.step(int(round(settle_s / sim.dt_s)))
    sim.reset(None, position_ned_m=start_pos, velocity_ned_mps=np.array([r.velocity_ned_mps for r in runs], float),
              yaw_rad=0.0, airborne=True, reset_controller=settle_s <= 0)
    leg_k = np.zeros(n, dtype=np.int64)
    n_legs = np.array([len(r.legs) for r in runs])
    if np.any(n_legs == 0):
        raise ValueError("every run needs at least one leg")
    batch.begin(None, np.array([r.legs[0].start_ned_m for r in runs]), np.array([r.legs[0].target_ned_m for r in runs]),
                np.array([_next_end(r.legs, 0) for r in runs]))
    active = np.ones(n, dtype=bool)
    total = np.zeros(n)
    legs_reached = np.zeros(n, dtype=np.int64)
    xte_count = np.zeros(n)
    capture_sum = np.zeros(n)
    capture_count = np.zeros(n)
    in_capture = np.zeros(n, dtype=bool)  # the current leg began at a waypoint and its transient is not over
    failure = [""] * n
    leg_rewards: list[list[float]] = [[] for _ in range(n)]
    tracks: list[list[np.ndarray]] = [[] for _ in range(n)]
    pending = [sorted(r.wind_changes, key=lambda c: c.time_s) for r in runs]
    any_pending = any(pending)
    t0 = sim.time_s
    judge = FlightJudge([PlannedPath.from_legs(r.legs) for r in runs], v_max, a_max, start_s=t0)
    first_wp_leg = np.array([p.first_waypoint_leg for p in judge.paths])
    on_path = np.zeros(n, dtype=bool)  # the run has reached its first waypoint
    limit = max_time_s if max_time_s is not None else float(n_legs.max()) * (config.reward.timeout_s + 0.5) + 1.0
    step = 0
    leg_aware = bool(getattr(controller, "needs_leg", False))  # a reference oracle (supervisor.learning.reference)
    index_aware = bool(getattr(controller, "needs_index", False))  # many candidates at once (learning.evolve)
    while active.any():
        interrupt.check()  # evaluate/validation flights stop even if the signal's own exception was swallowed
        need = active & batch.running & (batch.hold_left <= 0)
        if need.any():
            open_step = need & batch.step_open()
            if open_step.any():
                total[open_step] += batch.close_steps(open_step).reward
            observation = batch.observe(need)
            if leg_aware:
                action = controller(observation, batch.start_ned_m[need], batch.target_ned_m[need],
                                    sim.position_ned_m[need], sim.velocity_ned_mps[need])
            elif index_aware:
                action = controller(observation, np.flatnonzero(need))
            else:
                action = controller(observation)
            batch.apply(need, action)
        if any_pending:
            now = sim.time_s - t0
            for i in range(n):
                while pending[i] and pending[i][0].time_s <= now + 1e-9:
                    change = pending[i].pop(0)
                    sim.set_wind(i, force_n=change.force_n, from_heading_rad=change.from_heading_rad)
            any_pending = any(pending)
        was_running = active & batch.running
        flown_leg = leg_k.copy()
        ended = batch.advance(1)
        step += 1
        pos = sim.position_ned_m
        xte = cross_track_error_m(pos[was_running], batch.start_ned_m[was_running], batch.target_ned_m[was_running])
        xte_count[was_running] += 1
        along = np.sum((pos[was_running] - batch.start_ned_m[was_running]) * batch.u_hat[was_running], axis=-1)
        in_capture[was_running] &= along < capture_transient_m  # over once the vehicle got that far along
        capture_sum[was_running] += np.where(in_capture[was_running], xte, 0.0)
        capture_count[was_running] += in_capture[was_running]
        if step % track_every == 0:
            for i in np.flatnonzero(active):
                tracks[i].append(pos[i].copy())
        if ended.any():
            closed = batch.close_steps(ended)
            total[ended] += closed.reward
            for j, i in enumerate(np.flatnonzero(ended)):
                leg_rewards[i].append(float(batch.episode_return[i]))
                outcome = Outcome(int(closed.outcome[j]))
                if outcome == Outcome.REACHED:
                    legs_reached[i] += 1
                    judge.mark_reached(i, int(leg_k[i]))
                    on_path[i] |= leg_k[i] >= first_wp_leg[i]  # this step's sample is the path's first
                if outcome in (Outcome.TIPPED, Outcome.OUT_OF_BOUNDS):
                    failure[i] = outcome.name.lower()
                    active[i] = False
                elif leg_k[i] + 1 < n_legs[i]:
                    leg_k[i] += 1
                    nxt = runs[i].legs[leg_k[i]]
                    batch.begin(i, nxt.start_ned_m, nxt.target_ned_m, _next_end(runs[i].legs, leg_k[i]))
                    in_capture[i] = True
                else:
                    active[i] = False
        run_idx = np.flatnonzero(was_running)
        judge.add(run_idx, sim.time_s, pos[run_idx], flown_leg[run_idx], on_path[run_idx])
        if sim.time_s - t0 > limit:
            break
    results = []
    outcomes = ["completed" if legs_reached[i] == n_legs[i] else (failure[i] or "incomplete") for i in range(n)]
    for i, (r, m) in enumerate(zip(runs, judge.results(outcomes, total), strict=True)):
        results.append(RunResult(
            label=r.label, total_reward=float(total[i]), legs_reached=m.legs_reached, n_legs=m.n_legs,
            waypoints_reached=m.waypoints_reached, n_waypoints=m.n_waypoints, completed=m.completed,
            failure=failure[i], mean_xte_m=m.leg_line_xte.mean_m if m.leg_line_xte.samples else 0.0,
            max_xte_m=m.leg_line_xte.max_m if m.leg_line_xte.samples else 0.0,
            capture_xte_m=float(capture_sum[i] / max(xte_count[i], 1)),
            capture_time_fraction=float(capture_count[i] / max(xte_count[i], 1)),
            time_s=m.time_s, kinematic_min_s=m.kinematic_min_s,
            track_ned_m=np.array(tracks[i]) if tracks[i] else np.zeros((0, 3)), leg_rewards=leg_rewards[i],
            metrics=m))
    return results
