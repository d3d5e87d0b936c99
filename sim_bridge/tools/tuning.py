"""How the shipped gain set (``default.parm``) was tuned: a reproducible grid search, printed as a table.

``python -m sim_bridge.tools.tuning`` evaluates every candidate of the position/velocity grid below on

* the paper's square path (10 m, capture radius 0.635 m, WPNAV_SPEED 3 m/s, WPNAV_ACCEL 2.5 m/s^2) in still
  air and in 5 N from 8 headings, and scores its distance to what real ArduPilot Copter SITL does on the same
  task (DESIGN.md: mean cross-track 0.20 m, max 0.55 m, time 0.98 x the kinematic minimum, peak 3.0 m/s);
* hard constraints: a 10 m position step overshoots < 5 % and settles inside 0.2 m; a velocity demand of
  10 m/s (held at WPNAV_SPEED) overshoots < 3 % and cruises without oscillation (rms speed error < 0.005 m/s
  after 5 s); in a 5 N wind from any of 8 headings the hover point is held within 0.1 m after settling;
  every square flight completes;

and prints the best candidates; ``--write`` stores the winner, together with the fixed inner-loop choices
(``INNER_LOOP``, from the yaw and rate step responses documented there), as ``default.parm``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim_bridge.core import BatchSim
from sim_bridge.params import DEFAULT_PARM_PATH, ardupilot_defaults, write_parm
from sim_bridge.plots import fly_path, path_metrics

ARDUPILOT_SQUARE = {"mean_xtrack_m": 0.20, "max_xtrack_m": 0.55, "time_ratio": 0.98, "peak_speed_mps": 3.0}

# Inner loops. Roll/pitch: Copter's rate defaults (P = I 0.135, D 0.0036) already give < 0.35 deg rms attitude
# tracking error on this airframe because the mixer normalises outputs to half the rotor range, as
# ArduPilot's does; they stay. Yaw: Copter's ATC_RAT_YAW_P 0.3 / I 0.02 / FLTE 2.5 Hz is too soft for an
# octorotor whose yaw authority comes from k_D only (full yaw output = 3.6 N m on I_zz 0.42 kg m^2): a 90 deg
# heading step overshoots 12.9 deg and needs 4.7 s to stay within 2 deg (older Copters' 0.18: 32.7 deg,
# 9.5 s). A grid of 90 deg heading steps over P {0.5, 1, 1.5, 2} (I = P / 10, as ArduPilot advises) x
# ATC_RAT_YAW_FLTE {0, 2.5, 10} Hz: the 2.5 Hz error filter (a noise filter for real gyros) costs
# 64 ms of lag and keeps a 0.35-1.4 deg rms wobble going; P 1.5 with a 10 Hz filter overshoots 3.7 deg and is
# inside 0.5 deg after 2.0 s (rms 0.013 deg afterwards).
INNER_LOOP = {"ATC_RAT_YAW_P": 1.5, "ATC_RAT_YAW_I": 0.15, "ATC_RAT_YAW_FLTE": 10.0}

GRID = {
    "PSC_POSXY_P": (0.6, 1.0, 1.5, 2.0),
    "PSC_VELXY_P": (1.0, 1.5, 2.0, 3.0),
    "PSC_VELXY_I": (0.5, 1.0, 2.0, 3.0),
    "PSC_VELXY_D": (0.0, 0.25, 0.5, 0.75),
}


@dataclass
class Evaluation:
    params: dict[str, float]
    square: dict[str, float]
    step_overshoot_pct: float
    step_settle_s: float
    vel_overshoot_pct: float
    vel_rms_mps: float
    wind_hold_max_m: float
    completed: int
    score: float


def step_response(params: Mapping[str, float] | None = None, step_m: float = 10.0) -> tuple[float, float]:
    """Hover at 10 m, position target step_m north: (overshoot %, time to stay inside 0.2 m, s)."""
    sim = BatchSim(1, params)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(position_ned_m=[step_m, 0.0, -10.0])
    xs = []
    for _ in range(3000):
        sim.step(1)
        xs.append(sim.position_ned_m[0, 0])
    x = np.array(xs)
    outside = np.flatnonzero(np.abs(x - step_m) > 0.2)
    settle = (outside[-1] + 1) * sim.dt_s if outside.size else 0.0
    return 100.0 * max(0.0, x.max() - step_m) / step_m, float(settle)


def velocity_step(params: Mapping[str, float] | None = None) -> tuple[float, float]:
    """Hover, then a 10 m/s velocity demand north (held at WPNAV_SPEED): (speed overshoot %, rms speed error
    between 5 s and 15 s, m/s)."""
    sim = BatchSim(1, params)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(velocity_ned_mps=[10.0, 0.0, 0.0])
    vmax = sim.params["WPNAV_SPEED"] * 0.01
    v = []
    for _ in range(1500):
        sim.step(1)
        v.append(float(np.linalg.norm(sim.velocity_ned_mps[0, :2])))
    speed = np.array(v)
    return 100.0 * max(0.0, speed.max() - vmax) / vmax, float(np.sqrt(np.mean((speed[500:] - vmax) ** 2)))


def wind_hold(params: Mapping[str, float] | None = None, force_n: float = 5.0, settle_s: float = 20.0,
              window_s: float = 5.0) -> float:
    """Largest horizontal distance from the hover target over ``window_s`` after ``settle_s`` in a steady
    wind of ``force_n`` from each of 8 headings (switched on at t = 0 while hovering)."""
    heads = np.radians(45.0 * np.arange(8))
    sim = BatchSim(8, params)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_wind(force_n=force_n, from_heading_rad=heads)
    sim.step(int(round(settle_s / sim.dt_s)))
    worst = 0.0
    for _ in range(int(round(window_s / sim.dt_s))):
        sim.step(1)
        worst = max(worst, float(np.linalg.norm(sim.position_ned_m[:, :2], axis=1).max()))
    return worst


def evaluate(params: Mapping[str, float]) -> Evaluation:
    """Square-path figures, step response and wind hold of one candidate, and its score (lower is better;
    inf when a hard constraint fails)."""
    heads = [0.0] + [math.radians(45.0 * k) for k in range(8)]
    forces = [0.0] + [5.0] * 8
    m = path_metrics(fly_path(wind_force_n=forces, wind_from_rad=heads, params=params))
    square = {"mean_xtrack_m": float(np.nanmean(m.mean_xtrack_m)), "max_xtrack_m": float(np.nanmax(m.max_xtrack_m)),
              "time_ratio": float(np.nanmean(m.time_ratio)), "peak_speed_mps": float(np.nanmax(m.peak_speed_mps))}
    overshoot, settle = step_response(params)
    v_over, v_rms = velocity_step(params)
    hold = wind_hold(params)
    completed = int(m.completed.sum())
    score = sum(abs(square[k] - v) / v for k, v in ARDUPILOT_SQUARE.items())
    if (overshoot >= 5.0 or settle > 15.0 or v_over >= 3.0 or v_rms >= 0.005 or hold > 0.1
            or completed < len(forces)):
        score = math.inf
    return Evaluation(dict(params), square, overshoot, settle, v_over, v_rms, hold, completed, score)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_bridge.tools.tuning", description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"write the best set to {DEFAULT_PARM_PATH.name}")
    ap.add_argument("--top", type=int, default=10, help="how many candidates to print (default 10)")
    args = ap.parse_args(argv)
    names = list(GRID)
    results: list[Evaluation] = []
    base = dict(ardupilot_defaults())
    base.update(INNER_LOOP)
    combos = list(itertools.product(*(GRID[k] for k in names)))
    for j, values in enumerate(combos, start=1):
        prm = dict(base)
        prm.update(dict(zip(names, values, strict=True)))
        results.append(evaluate(prm))
        print(f"\r{j}/{len(combos)} candidates", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    results.sort(key=lambda e: e.score)
    print("ArduPilot SITL reference:", ", ".join(f"{k} {v}" for k, v in ARDUPILOT_SQUARE.items()))
    hdr = " ".join(f"{n[4:]:>9}" for n in names)
    print(f"{hdr} {'mean xt':>8} {'max xt':>7} {'t/kmin':>7} {'peak':>5} {'step%':>6} {'settle':>6} "
          f"{'vel%':>5} {'vel rms':>7} {'hold m':>7} {'done':>4} {'score':>6}")
    for e in results[: args.top]:
        vals = " ".join(f"{e.params[n]:9g}" for n in names)
        sq = e.square
        print(f"{vals} {sq['mean_xtrack_m']:8.3f} {sq['max_xtrack_m']:7.3f} {sq['time_ratio']:7.3f} "
              f"{sq['peak_speed_mps']:5.2f} {e.step_overshoot_pct:6.2f} {e.step_settle_s:6.2f} "
              f"{e.vel_overshoot_pct:5.2f} {e.vel_rms_mps:7.4f} {e.wind_hold_max_m:7.3f} {e.completed:4d} "
              f"{e.score:6.3f}")
    best = results[0]
    if not math.isfinite(best.score):
        print("no candidate met the hard constraints", file=sys.stderr)
        return 1
    if args.write:
        chosen = {k: best.params[k] for k in (*names, *INNER_LOOP)}
        write_parm(DEFAULT_PARM_PATH, chosen, header=[
            "Shipped gain set of the rl-supervisor simulator (Tarot T-18), ArduPilot units.",
            "Written by `python -m sim_bridge.tools.tuning --write`: grid search against ArduPilot SITL's square-path",
            "figures under hard step-response and wind-hold constraints (see sim_bridge/tools/tuning.py).",
            "Parameters not listed keep ArduPilot Copter's defaults with the paper's limits (sim_bridge/params.py)."])
        print(f"wrote {DEFAULT_PARM_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
