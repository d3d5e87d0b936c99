"""How a flight is judged (DESIGN.md section 2): the one implementation behind ``fly()``/``evaluate``, the
daemon's end-of-flight summary, the demo and ``supervisor plot``. numpy only: the daemon imports it.

A flight's position samples fall in three phases, reported apart:

* **take-off**: before the legs begin (the daemon's climb; ``fly()``'s runs start airborne and have none);
* **approach**: on the legs, before the first waypoint (the target of the first leg that ends a mission item)
  is reached: the flight from wherever the vehicle was to the mission;
* **path**: from the sample that reached the first waypoint to the end of the legs.

Figures:

* **path deviation** (the primary one): distance from the vehicle to the planned path, the polyline of the
  legs (where they began, then every leg target), over the path samples; mean, p95, max. Unlike the paper's
  figure it does not count a vehicle on the path as off it at a corner. The approach leg is part of the
  polyline: the sample that reaches the first waypoint, up to the capture radius short of it on that leg, is on
  the plan, not the capture radius off it;
* approach deviation: the same distance over the approach samples;
* **leg-line XTE** (the paper's, kept to reproduce it): distance to the *current* leg's infinite start-target
  line, over the approach and path samples;
* waypoints and legs reached, completion, the outcome (tipped / out of the corridor / ...), and the time
  against the kinematic minimum (:func:`kinematic_minimum_time_s`);
* the paper's total reward where the flier computes it (``fly()``: per RL step, supervisor.learning.reward).

Means are over samples: the flier samples at a steady rate (``fly()`` every physics step, the daemon every
LOCAL_POSITION_NED it logs), so they are time averages.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mission.legs import line_distance_m, polyline_distance_m

TAKEOFF, APPROACH, PATH = 0, 1, 2  # sample phases
#: how fliers name the end of a run, as one word here (fly()'s "out_of_bounds" is the same corridor)
_OUTCOME_ALIASES = {"out_of_bounds": "out_of_corridor", "corridor_breach": "out_of_corridor"}


def kinematic_minimum_time_s(length_m: np.ndarray | float, v_max_mps: float, a_max_mpss: float) -> np.ndarray:
    """The least time (s) to fly each leg from rest to rest at speed <= v_max and acceleration <= a_max: a
    trapezoid L / v_max + v_max / a_max when the leg is long enough to reach v_max (L >= v_max^2 / a_max),
    else a triangle 2 sqrt(L / a_max)."""
    if not (v_max_mps > 0 and a_max_mpss > 0 and math.isfinite(v_max_mps) and math.isfinite(a_max_mpss)):
        raise ValueError(f"kinematic minimum: v_max {v_max_mps!r} m/s and a_max {a_max_mpss!r} m/s^2 must be > 0")
    length = np.asarray(length_m, float)
    if np.any(length < 0) or not np.all(np.isfinite(length)):
        raise ValueError("kinematic minimum: leg lengths must be finite and >= 0")
    long = length >= v_max_mps ** 2 / a_max_mpss
    return np.where(long, length / v_max_mps + v_max_mps / a_max_mpss, 2.0 * np.sqrt(length / a_max_mpss))


@dataclass(frozen=True)
class DeviationStats:
    """Mean, 95th percentile (linear interpolation) and max of distances (m) over ``samples`` samples; NaN
    when there are none."""

    mean_m: float
    p95_m: float
    max_m: float
    samples: int

    @classmethod
    def of(cls, distances_m: np.ndarray | Sequence[float]) -> DeviationStats:
        d = np.asarray(distances_m, float).ravel()
        if d.size == 0:
            return cls(math.nan, math.nan, math.nan, 0)
        return cls(float(d.mean()), float(np.percentile(d, 95)), float(d.max()), int(d.size))


def _field(leg: Any, name: str) -> Any:
    return leg[name] if isinstance(leg, Mapping) else getattr(leg, name)


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """A flight's legs as the metrics see them.

    :param starts_ned_m: (L, 3) leg starts
    :param targets_ned_m: (L, 3) leg targets (each the next leg's start)
    :param is_item_end: (L,) True where the leg's target is a mission item's position (a waypoint)
    """

    starts_ned_m: np.ndarray
    targets_ned_m: np.ndarray
    is_item_end: np.ndarray

    @classmethod
    def from_legs(cls, legs: Sequence[Any]) -> PlannedPath:
        """From mission.legs.Leg, fly()'s LegSpec or a flight log's leg records (anything with start_ned_m,
        target_ned_m and is_item_end, as attributes or keys)."""
        if not legs:
            raise ValueError("a planned path needs at least one leg")
        starts = np.array([_field(leg, "start_ned_m") for leg in legs], float).reshape(-1, 3)
        targets = np.array([_field(leg, "target_ned_m") for leg in legs], float).reshape(-1, 3)
        ends = np.array([bool(_field(leg, "is_item_end")) for leg in legs])
        if not (np.all(np.isfinite(starts)) and np.all(np.isfinite(targets))):
            raise ValueError("a planned path's legs must have finite coordinates")
        return cls(starts, targets, ends)

    @property
    def n_legs(self) -> int:
        return len(self.targets_ned_m)

    @property
    def lengths_m(self) -> np.ndarray:
        return np.linalg.norm(self.targets_ned_m - self.starts_ned_m, axis=-1)

    @property
    def first_waypoint_leg(self) -> int:
        """The leg whose target is the first waypoint (the last leg if none ends an item)."""
        ends = np.flatnonzero(self.is_item_end)
        return int(ends[0]) if len(ends) else self.n_legs - 1

    @property
    def vertices_ned_m(self) -> np.ndarray:
        """(L + 1, 3) the planned path as a polyline: where the legs begin, then every leg target."""
        return np.vstack([self.starts_ned_m[:1], self.targets_ned_m])


@dataclass(frozen=True)
class FlightMetrics:
    """One flight, judged. Times in seconds; NaN where a figure does not apply (no path sample, ...)."""

    outcome: str  # "completed", or what ended it: "tipped", "out_of_corridor", "leg_timeout", ...
    path_deviation: DeviationStats  # the primary figure: distance to the planned path, from the first waypoint
    approach_deviation: DeviationStats  # the same distance before the first waypoint
    leg_line_xte: DeviationStats  # the paper's: distance to the current leg's line, approach and path
    legs_reached: int
    n_legs: int
    waypoints_reached: int
    n_waypoints: int
    time_s: float  # legs began -> legs ended (approach and path)
    path_time_s: float  # first waypoint reached -> legs ended
    approach_time_s: float  # legs began -> first waypoint reached
    takeoff_time_s: float  # the take-off's samples (0 without one)
    kinematic_min_s: float  # every leg, rest to rest
    path_kinematic_min_s: float  # the legs after the first waypoint
    total_reward: float | None = None  # the paper's, where the flier computes it (fly())

    @property
    def completed(self) -> bool:
        return self.n_legs > 0 and self.legs_reached == self.n_legs

    @property
    def tipped(self) -> bool:
        return self.outcome == "tipped"

    @property
    def out_of_corridor(self) -> bool:
        return self.outcome == "out_of_corridor"

    @property
    def time_ratio(self) -> float:
        """Flight time on the legs / their kinematic minimum."""
        return self.time_s / self.kinematic_min_s if self.kinematic_min_s > 0 else math.nan

    @property
    def path_time_ratio(self) -> float:
        """Time from the first waypoint / the kinematic minimum of the legs after it."""
        return self.path_time_s / self.path_kinematic_min_s if self.path_kinematic_min_s > 0 else math.nan

    def as_dict(self) -> dict[str, Any]:
        """Flat, JSON-friendly (NaN as None): the names the daemon's summary, the demo and plot print."""
        out: dict[str, Any] = {"outcome": self.outcome, "completed": self.completed}
        for name in ("path_deviation", "approach_deviation", "leg_line_xte"):
            s: DeviationStats = getattr(self, name)
            out.update({f"{name}_mean_m": s.mean_m, f"{name}_p95_m": s.p95_m, f"{name}_max_m": s.max_m,
                        f"{name}_samples": s.samples})
        for name in ("legs_reached", "n_legs", "waypoints_reached", "n_waypoints", "time_s", "path_time_s",
                     "approach_time_s", "takeoff_time_s", "kinematic_min_s", "path_kinematic_min_s", "total_reward"):
            out[name] = getattr(self, name)
        out["time_ratio"] = self.time_ratio
        out["path_time_ratio"] = self.path_time_ratio
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def _padded(polylines: Sequence[np.ndarray]) -> np.ndarray:
    """(n, V_max, 3): each polyline padded with its last vertex (a zero-length segment adds no distance)."""
    v_max = max(len(p) for p in polylines)
    return np.stack([np.vstack([p, np.repeat(p[-1:], v_max - len(p), axis=0)]) for p in polylines])


class FlightJudge:
    """Judges n flights at once from their samples, added as they are flown (``fly()``: every physics step,
    vectorised over the batch) or all at once (a flight log: every sample of one vehicle).

    :param paths: each flight's planned path
    :param v_max_mps: speed for the kinematic minimum (WPNAV_SPEED)
    :param a_max_mpss: acceleration for the kinematic minimum (WPNAV_ACCEL)
    :param start_s: when each flight's legs began (scalar or (n,)); None: at its first leg sample
    """

    def __init__(self, paths: Sequence[PlannedPath], v_max_mps: float, a_max_mpss: float,
                 start_s: float | np.ndarray | None = None) -> None:
        self.paths = list(paths)
        n = self.n = len(self.paths)
        self._vertices = _padded([p.vertices_ned_m for p in self.paths])
        n_legs = max(p.n_legs for p in self.paths)
        self._starts = np.zeros((n, n_legs, 3))
        self._targets = np.zeros((n, n_legs, 3))
        for i, p in enumerate(self.paths):
            self._starts[i, :p.n_legs] = p.starts_ned_m
            self._targets[i, :p.n_legs] = p.targets_ned_m
        self._kin = [kinematic_minimum_time_s(p.lengths_m, v_max_mps, a_max_mpss) for p in self.paths]
        self.start_s = np.full(n, np.nan) if start_s is None \
            else np.broadcast_to(np.asarray(start_s, float), (n,)).copy()
        self.first_leg_s = np.full(n, np.nan)  # first sample on the legs
        self.first_path_s = np.full(n, np.nan)  # first sample on the path (the one that reached the first waypoint)
        self.last_leg_s = np.full(n, np.nan)
        self.first_takeoff_s = np.full(n, np.nan)
        self.reached = [np.zeros(p.n_legs, dtype=bool) for p in self.paths]
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # run, phase, deviation, xte

    def mark_reached(self, run: int, leg: int) -> None:
        self.reached[run][leg] = True

    def add(self, runs: np.ndarray | Sequence[int], time_s: np.ndarray | float, position_ned_m: np.ndarray,
            leg: np.ndarray | Sequence[int], on_path: np.ndarray | Sequence[bool]) -> None:
        """One sample of some flights (each at most once, in time order across calls): flight index, simulated
        or autopilot time, position, the leg flown (< 0: the take-off, before the legs) and whether the flight
        had reached its first waypoint by this sample (each (k,) or (k, 3))."""
        runs = np.asarray(runs, dtype=np.int64).ravel()
        if len(runs) == 0:
            return
        everyone = len(runs) == self.n and runs[0] == 0 and runs[-1] == self.n - 1  # fly()'s common case
        t, takeoff, on_path = self._record(runs, time_s, position_ned_m, leg, on_path,
                                           self._vertices if everyone else self._vertices[runs],
                                           self._starts if everyone else self._starts[runs],
                                           self._targets if everyone else self._targets[runs])
        for mask, first in ((takeoff, self.first_takeoff_s), (~takeoff, self.first_leg_s),
                            (on_path, self.first_path_s)):
            idx = runs[mask]
            if len(idx):
                first[idx] = np.where(np.isnan(first[idx]), t[mask], first[idx])  # NaN: not yet
        self.last_leg_s[runs[~takeoff]] = t[~takeoff]

    def add_track(self, run: int, time_s: np.ndarray, position_ned_m: np.ndarray, leg: np.ndarray,
                  on_path: np.ndarray) -> None:
        """Every sample of one flight at once (in time order), as :meth:`add` takes them (each (T,) or (T, 3))."""
        time_s = np.asarray(time_s, float).ravel()
        if len(time_s) == 0:
            return
        runs = np.full(len(time_s), run, dtype=np.int64)
        t, takeoff, on_path = self._record(runs, time_s, position_ned_m, leg, on_path, self._vertices[run],
                                           self._starts[run:run + 1], self._targets[run:run + 1])
        for mask, first in ((takeoff, self.first_takeoff_s), (~takeoff, self.first_leg_s),
                            (on_path, self.first_path_s)):
            if mask.any() and np.isnan(first[run]):
                first[run] = t[mask][0]
        if (~takeoff).any():
            self.last_leg_s[run] = t[~takeoff][-1]

    def _record(self, runs: np.ndarray, time_s: np.ndarray | float, position_ned_m: np.ndarray,
                leg: np.ndarray | Sequence[int], on_path: np.ndarray | Sequence[bool], vertices: np.ndarray,
                starts: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances of k samples to the path and to their leg's line, kept; returns time, take-off and path
        masks. ``vertices`` (k, V, 3) or (V, 3); ``starts``/``targets`` (k or 1, L, 3)."""
        k = len(runs)
        t = np.broadcast_to(np.asarray(time_s, float), (k,))
        pos = np.asarray(position_ned_m, float).reshape(k, 3)
        leg = np.asarray(leg, dtype=np.int64).ravel()
        on_path = np.asarray(on_path, dtype=bool).ravel() & (leg >= 0)
        takeoff = leg < 0
        phase = np.where(takeoff, TAKEOFF, np.where(on_path, PATH, APPROACH)).astype(np.int8)
        deviation = polyline_distance_m(pos, vertices)
        row = np.arange(k) if len(starts) == k else np.zeros(k, dtype=np.int64)
        leg_c = np.maximum(leg, 0)  # the take-off's own is meaningless and never counted
        xte = line_distance_m(pos, starts[row, leg_c], targets[row, leg_c])
        self._chunks.append((runs, phase, deviation.astype(np.float32), xte.astype(np.float32)))
        return t, takeoff, on_path

    def samples(self, run: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flight ``run``'s samples in the order added: phase (TAKEOFF/APPROACH/PATH), distance to the planned
        path (m) and to the current leg's line (m)."""
        if not self._chunks:
            return np.zeros(0, np.int8), np.zeros(0), np.zeros(0)
        sel = np.concatenate([c[0] for c in self._chunks]) == run
        return (np.concatenate([c[1] for c in self._chunks])[sel],
                np.concatenate([c[2] for c in self._chunks])[sel].astype(float),
                np.concatenate([c[3] for c in self._chunks])[sel].astype(float))

    def result(self, run: int, outcome: str, total_reward: float | None = None) -> FlightMetrics:
        """The metrics of flight ``run``; ``outcome`` as the flier names it (aliases of leaving the corridor are
        reported as "out_of_corridor")."""
        return self._metrics(run, self.paths[run], *self.samples(run), outcome, total_reward)

    def results(self, outcomes: Sequence[str], total_rewards: Sequence[float] | None = None) -> list[FlightMetrics]:
        """Every flight's metrics at once (one pass over the samples)."""
        if self._chunks:
            runs = np.concatenate([c[0] for c in self._chunks])
            order = np.argsort(runs, kind="stable")  # each flight's samples together, in time order
            bounds = np.searchsorted(runs[order], np.arange(self.n + 1))
            phase = np.concatenate([c[1] for c in self._chunks])[order]
            deviation = np.concatenate([c[2] for c in self._chunks])[order].astype(float)
            xte = np.concatenate([c[3] for c in self._chunks])[order].astype(float)
        else:
            bounds = np.zeros(self.n + 1, dtype=np.int64)
            phase, deviation, xte = np.zeros(0, np.int8), np.zeros(0), np.zeros(0)
        out = []
        for i, path in enumerate(self.paths):
            a, b = bounds[i], bounds[i + 1]
            out.append(self._metrics(i, path, phase[a:b], deviation[a:b], xte[a:b], outcomes[i],
                                     None if total_rewards is None else float(total_rewards[i])))
        return out

    def _metrics(self, i: int, path: PlannedPath, phase: np.ndarray, deviation: np.ndarray, xte: np.ndarray,
                 outcome: str, total_reward: float | None) -> FlightMetrics:
        start = self.start_s[i] if math.isfinite(self.start_s[i]) else self.first_leg_s[i]
        end = self.last_leg_s[i]
        first_path = self.first_path_s[i]
        first_wp = path.first_waypoint_leg
        kin = self._kin[i]
        takeoff_end = self.first_leg_s[i] if math.isfinite(self.first_leg_s[i]) else math.nan
        reached = self.reached[i]
        return FlightMetrics(
            outcome=_OUTCOME_ALIASES.get(outcome, outcome),
            path_deviation=DeviationStats.of(deviation[phase == PATH]),
            approach_deviation=DeviationStats.of(deviation[phase == APPROACH]),
            leg_line_xte=DeviationStats.of(xte[phase != TAKEOFF]),
            legs_reached=int(reached.sum()), n_legs=path.n_legs,
            waypoints_reached=int((reached & path.is_item_end).sum()), n_waypoints=int(path.is_item_end.sum()),
            time_s=float(end - start) if math.isfinite(end - start) else 0.0,
            path_time_s=float(end - first_path),
            approach_time_s=float(first_path - start) if math.isfinite(first_path) else float(end - start),
            takeoff_time_s=float(takeoff_end - self.first_takeoff_s[i])
            if math.isfinite(takeoff_end - self.first_takeoff_s[i]) else 0.0,
            kinematic_min_s=float(kin.sum()), path_kinematic_min_s=float(kin[first_wp + 1:].sum()),
            total_reward=total_reward)


@dataclass(frozen=True)
class JudgedTrack:
    """One flight's metrics with the per-sample figures behind them (for plots)."""

    metrics: FlightMetrics
    time_s: np.ndarray  # (T,) the samples' times
    phase: np.ndarray  # (T,) TAKEOFF / APPROACH / PATH
    path_deviation_m: np.ndarray  # (T,) distance to the planned path (every phase)
    leg_line_xte_m: np.ndarray  # (T,) distance to the current leg's line (the take-off's: the first leg's)


def judge_track(legs: Sequence[Any], time_s: np.ndarray, position_ned_m: np.ndarray, leg: np.ndarray,
                on_path: np.ndarray, reached_legs: Iterable[int], outcome: str, v_max_mps: float,
                a_max_mpss: float, start_s: float | None = None, total_reward: float | None = None) -> JudgedTrack:
    """One vehicle's flight from its samples (see :meth:`FlightJudge.add`), vectorised over time."""
    judge = FlightJudge([PlannedPath.from_legs(legs)], v_max_mps, a_max_mpss, start_s)
    time_s = np.asarray(time_s, float).ravel()
    judge.add_track(0, time_s, position_ned_m, leg, on_path)
    for k in reached_legs:
        judge.mark_reached(0, int(k))
    phase, deviation, xte = judge.samples(0)
    return JudgedTrack(judge.result(0, outcome, total_reward), time_s, phase, deviation, xte)


#: the kinematic minimum's limits when a flight log does not record them: ArduPilot-named simulator defaults
#: (the paper's 3 m/s, 2.5 m/s^2)
DEFAULT_V_MAX_MPS = 3.0
DEFAULT_A_MAX_MPSS = 2.5
_FLYING_STATES = ("flying",)


def judge_flight_log(records: Sequence[Mapping[str, Any]], outcome: str | None = None,
                     v_max_mps: float = DEFAULT_V_MAX_MPS, a_max_mpss: float = DEFAULT_A_MAX_MPSS
                     ) -> JudgedTrack | None:
    """A daemon flight log (supervisor.flightlog records, in file order) judged; None without planned legs.
    ``outcome`` defaults to the ``end`` record's ("unfinished" without one): the daemon judges its log before
    writing that record.

    The legs begin at the ``start`` record (the executor writes it as it starts the legs: telemetry before it
    is the take-off) and end at the first state change away from flying (or the ``end`` record): a telemetry
    sample counts on the legs if it is logged after the start and was measured (its autopilot time) no later
    than that. A sample logged after the ``leg_reached`` of the first waypoint is on the path: the executor logs
    the reaching sample right after that event."""
    start_i = next((k for k, r in enumerate(records) if r.get("kind") == "start"), None)
    if start_i is None or not records[start_i].get("legs"):
        return None
    legs = records[start_i]["legs"]
    path = PlannedPath.from_legs(legs)
    first_wp = path.first_waypoint_leg
    takeoff_from = next((k for k, r in enumerate(records[:start_i]) if r.get("kind") == "event"
                         and r.get("event") == "state" and r.get("state") == "takeoff"), start_i)
    end_s = math.inf  # autopilot time the legs ended (inf: not yet)
    legs_over = False
    end_outcome = next((r.get("outcome") for r in records if r.get("kind") == "end"), None)
    times, positions, leg_of, on_path, reached = [], [], [], [], set()
    seen_first = False
    for k, r in enumerate(records):
        kind = r.get("kind")
        if k > start_i and not legs_over and (
                kind == "end" or (kind == "event" and r.get("event") == "state"
                                  and r.get("state") not in _FLYING_STATES)):
            legs_over = True
            # no autopilot time to bound it by: nothing logged after it counts
            end_s = float(r["boot_s"]) if r.get("boot_s") is not None else -math.inf
        if kind == "event" and r.get("event") == "leg_reached" and k > start_i and not legs_over:
            leg_k = int(r.get("leg", -1))
            if 0 <= leg_k < path.n_legs:
                reached.add(leg_k)
                seen_first |= leg_k >= first_wp
        if kind != "telemetry" or not r.get("position_ned_m") or r.get("boot_s") is None:
            continue
        t = float(r["boot_s"])
        if k < takeoff_from:
            continue
        leg_k = int(r.get("leg", -1)) if k > start_i else -1
        if k > start_i and (t > end_s or not 0 <= leg_k < path.n_legs):
            continue
        times.append(t)
        positions.append(r["position_ned_m"])
        leg_of.append(leg_k)
        on_path.append(seen_first and leg_k >= 0)
    outcome = outcome or end_outcome or "unfinished"
    start_s = records[start_i].get("boot_s")
    return judge_track(legs, np.array(times, float), np.array(positions, float).reshape(-1, 3),
                       np.array(leg_of, dtype=np.int64), np.array(on_path, dtype=bool), sorted(reached), outcome,
                       v_max_mps, a_max_mpss, start_s=start_s)
