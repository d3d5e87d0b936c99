"""Square-path flights of the bundled simulator: tracking figures and the ``sim-bridge plot-step`` picture.

``fly_path`` flies GUIDED-style position targets through a list of waypoints (the next one is sent once the
vehicle is inside the capture radius of the current one, as a companion computer does) for a batch of
vehicles at once, each in its own wind; ``path_metrics`` turns the tracks into the figures DESIGN.md quotes
for real ArduPilot (cross-track error, time against the kinematic minimum, peak speed).
``python -m sim_bridge.plots`` prints those figures for the shipped gains.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sim_bridge.core import BatchSim

SQUARE_M = ((10.0, 0.0, 0.0), (10.0, 10.0, 0.0), (0.0, 10.0, 0.0), (0.0, 0.0, 0.0))
CAPTURE_RADIUS_M = 0.635  # one arm length, the paper's "reached"


@dataclass
class PathRun:
    """Tracks of a batch flying the same waypoints.

    :param t_s: (T,) time since the first target was sent
    :param position_ned_m: (T, n, 3)
    :param velocity_ned_mps: (T, n, 3)
    :param leg: (T, n) index of the waypoint being flown to (len(waypoints) once done)
    :param done_s: (n,) time the last waypoint was captured (NaN if never)
    :param waypoints_ned_m: (k, 3)
    :param start_ned_m: (3,)
    """

    t_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    leg: np.ndarray
    done_s: np.ndarray
    waypoints_ned_m: np.ndarray
    start_ned_m: np.ndarray


def fly_path(waypoints_ned_m: Sequence[Sequence[float]] = SQUARE_M, *, altitude_m: float = 10.0,
             wind_force_n: Sequence[float] = (0.0,), wind_from_rad: Sequence[float] = (0.0,),
             params: Mapping[str, float] | None = None, capture_radius_m: float = CAPTURE_RADIUS_M,
             settle_s: float = 15.0, timeout_s: float = 60.0, seed: int = 0) -> PathRun:
    """Fly the waypoints (horizontal NED, flown at ``altitude_m``) with one vehicle per wind.

    Each vehicle starts hovering at the origin, settles ``settle_s`` in its wind (integrators converge), then
    gets the first waypoint as a position target; inside ``capture_radius_m`` (horizontal) it gets the next.

    :param wind_force_n: force per vehicle, N (with wind_from_rad, same length)
    :param wind_from_rad: heading each wind comes from, rad clockwise from north
    :param params: ArduPilot parameters over the shipped defaults
    """
    forces = np.asarray(wind_force_n, dtype=float)
    heads = np.asarray(wind_from_rad, dtype=float)
    if forces.shape != heads.shape or forces.ndim != 1:
        raise ValueError(f"wind_force_n {forces.shape} and wind_from_rad {heads.shape} must be equal-length lists")
    n = forces.size
    wps = np.array(waypoints_ned_m, dtype=float).reshape(-1, 3).copy()
    wps[:, 2] = -altitude_m
    start = np.array([0.0, 0.0, -altitude_m])
    sim = BatchSim(n, params, seed=seed)
    sim.reset(position_ned_m=start, airborne=True)
    sim.set_wind(force_n=forces, from_heading_rad=heads)
    sim.step(int(round(settle_s / sim.dt_s)))
    leg = np.zeros(n, dtype=int)
    sim.set_target(position_ned_m=wps[0])
    done = np.full(n, np.nan)
    ts, ps, vs, ls = [], [], [], []
    steps = int(round(timeout_s / sim.dt_s))
    for k in range(1, steps + 1):
        sim.step(1)
        pos = sim.position_ned_m
        t = k * sim.dt_s
        ts.append(t)
        ps.append(pos)
        vs.append(sim.velocity_ned_mps)
        ls.append(leg.copy())
        active = leg < len(wps)
        if not active.any():
            break
        d = np.linalg.norm(pos[:, :2] - wps[np.minimum(leg, len(wps) - 1), :2], axis=1)
        hit = active & (d <= capture_radius_m)
        for i in np.flatnonzero(hit):
            leg[i] += 1
            if leg[i] < len(wps):
                sim.set_target(i, position_ned_m=wps[leg[i]])
            else:
                done[i] = t
    return PathRun(np.array(ts), np.array(ps), np.array(vs), np.array(ls), done, wps, start)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    u = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[:, None] * ab), axis=1)


@dataclass
class PathMetrics:
    """Per-vehicle tracking figures (horizontal)."""

    completed: np.ndarray  # (n,) bool
    time_s: np.ndarray  # (n,) time to capture the last waypoint (NaN if not)
    time_ratio: np.ndarray  # time / kinematic minimum
    mean_xtrack_m: np.ndarray  # mean distance to the leg being flown
    max_xtrack_m: np.ndarray
    peak_speed_mps: np.ndarray
    kinematic_min_s: float


def kinematic_minimum_s(waypoints_ned_m: np.ndarray, start_ned_m: np.ndarray, speed_mps: float,
                        accel_mpss: float) -> float:
    """Sum over legs of L / v_max + v_max / a_max (accelerate, cruise, stop on each leg)."""
    pts = np.vstack([start_ned_m[None, :2], waypoints_ned_m[:, :2]])
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return float(np.sum(lengths / speed_mps + speed_mps / accel_mpss))


def path_metrics(run: PathRun, speed_mps: float = 3.0, accel_mpss: float = 2.5) -> PathMetrics:
    """Cross-track error (distance to the segment from the previous waypoint to the one being flown to,
    sampled every step until the last capture), time and peak speed, per vehicle."""
    n = run.position_ned_m.shape[1]
    pts = np.vstack([run.start_ned_m[None, :], run.waypoints_ned_m])
    kmin = kinematic_minimum_s(run.waypoints_ned_m, run.start_ned_m, speed_mps, accel_mpss)
    mean_x = np.full(n, np.nan)
    max_x = np.full(n, np.nan)
    peak = np.full(n, np.nan)
    for i in range(n):
        flying = run.leg[:, i] < len(run.waypoints_ned_m)
        if not flying.any():
            continue
        pos = run.position_ned_m[flying, i, :2]
        leg = run.leg[flying, i]
        xt = np.empty(len(pos))
        for j in range(len(run.waypoints_ned_m)):
            m = leg == j
            if m.any():
                xt[m] = _segment_distance(pos[m], pts[j, :2], pts[j + 1, :2])
        mean_x[i] = float(xt.mean())
        max_x[i] = float(xt.max())
        peak[i] = float(np.linalg.norm(run.velocity_ned_mps[flying, i, :2], axis=1).max())
    completed = np.isfinite(run.done_s)
    return PathMetrics(completed, run.done_s.copy(), run.done_s / kmin, mean_x, max_x, peak, kmin)


def square_report(params: Mapping[str, float] | None = None, force_n: float = 5.0) -> str:
    """The square path in still air and in ``force_n`` from 8 headings, as printed lines."""
    heads = [0.0] + [math.radians(45.0 * k) for k in range(8)]
    forces = [0.0] + [force_n] * 8
    run = fly_path(wind_force_n=forces, wind_from_rad=heads, params=params)
    m = path_metrics(run)
    lines = [f"square 10 m, capture {CAPTURE_RADIUS_M} m, kinematic minimum {m.kinematic_min_s:.2f} s",
             f"{'wind':>14} {'done':>5} {'time s':>7} {'x kmin':>7} {'mean xt m':>10} {'max xt m':>9} "
             f"{'peak m/s':>9}"]
    for i in range(len(forces)):
        label = "still air" if forces[i] == 0 else f"{forces[i]:g} N from {math.degrees(heads[i]):3.0f}"
        lines.append(f"{label:>14} {str(bool(m.completed[i])):>5} {m.time_s[i]:7.2f} {m.time_ratio[i]:7.3f} "
                     f"{m.mean_xtrack_m[i]:10.3f} {m.max_xtrack_m[i]:9.3f} {m.peak_speed_mps[i]:9.2f}")
    w = slice(1, None)
    lines.append(f"{'wind, all 8':>14} {int(m.completed[w].sum()):>3}/8 {np.nanmean(m.time_s[w]):7.2f} "
                 f"{np.nanmean(m.time_ratio[w]):7.3f} {np.nanmean(m.mean_xtrack_m[w]):10.3f} "
                 f"{np.nanmax(m.max_xtrack_m[w]):9.3f} {np.nanmax(m.peak_speed_mps[w]):9.2f}")
    return "\n".join(lines)


def plot_step_main(argv: list[str] | None = None) -> int:
    """``sim-bridge plot-step``: fly the square with and without wind and write a PNG of the tracks."""
    ap = argparse.ArgumentParser(
        prog="sim-bridge plot-step",
        description="fly the square path [[10,0],[10,10],[0,10],[0,0]] m (NED) at a fixed altitude in still "
                    "air and in a steady wind, with the shipped autopilot gains, and write a PNG of the tracks")
    ap.add_argument("-o", "--output", default="square.png", help="PNG file to write (default: square.png)")
    ap.add_argument("--wind", type=float, default=5.0, metavar="N", help="wind force, N (default 5)")
    ap.add_argument("--wind-from-deg", type=float, default=90.0, metavar="DEG",
                    help="heading the wind comes from, degrees clockwise from north (default 90)")
    ap.add_argument("--altitude", type=float, default=10.0, metavar="M", help="flight altitude, m (default 10)")
    ap.add_argument("--params", metavar="FILE.parm", help="ArduPilot .parm file over the shipped gains")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.wind) and args.wind >= 0.0):
        print(f"sim-bridge plot-step: --wind must be >= 0 N, got {args.wind}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.altitude) and args.altitude > 0.0):
        print(f"sim-bridge plot-step: --altitude must be > 0 m, got {args.altitude}", file=sys.stderr)
        return 2
    params = None
    if args.params:
        from sim_bridge.params import read_parm
        try:
            params = read_parm(args.params)
        except (OSError, ValueError) as exc:
            print(f"sim-bridge plot-step: {exc}", file=sys.stderr)
            return 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heading = math.radians(args.wind_from_deg)
    run = fly_path(wind_force_n=[0.0, args.wind], wind_from_rad=[0.0, heading], altitude_m=args.altitude,
                   params=params)
    m = path_metrics(run)
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    pts = np.vstack([run.start_ned_m[None, :], run.waypoints_ned_m])
    ax.plot(pts[:, 1], pts[:, 0], "k--", lw=1, label="path")
    for i, (label, colour) in enumerate([("still air", "tab:blue"),
                                         (f"{args.wind:g} N from {args.wind_from_deg:g}°", "tab:red")]):
        flying = run.leg[:, i] < len(run.waypoints_ned_m)
        p = run.position_ned_m[flying, i]
        ax.plot(p[:, 1], p[:, 0], color=colour, lw=1.5,
                label=f"{label}: mean xt {m.mean_xtrack_m[i]:.2f} m, max {m.max_xtrack_m[i]:.2f} m, "
                      f"{m.time_s[i]:.1f} s")
    for w in run.waypoints_ned_m:
        ax.add_patch(plt.Circle((w[1], w[0]), CAPTURE_RADIUS_M, fill=False, color="grey", lw=0.8))
    if args.wind > 0:
        d = -np.array([math.cos(heading), math.sin(heading)])  # direction the wind blows to (N, E)
        ax.annotate("", xy=(5 + 2 * d[1], 5 + 2 * d[0]), xytext=(5, 5),
                    arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.text(5, 5, "wind", color="tab:red", ha="right", va="bottom")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.set_title(f"Tarot T-18, square at {args.altitude:g} m (GUIDED position targets)")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, -0.32), fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(args.output, dpi=120)
    except OSError as exc:
        print(f"sim-bridge plot-step: cannot write {args.output}: {exc}", file=sys.stderr)
        return 1
    finally:
        plt.close(fig)
    print(f"wrote {args.output}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m sim_bridge.plots [FILE.parm]``: print the square-path tracking figures."""
    ap = argparse.ArgumentParser(prog="python -m sim_bridge.plots",
                                 description="print square-path tracking figures for the shipped gains")
    ap.add_argument("params", nargs="?", help="optional .parm file over the shipped gains")
    args = ap.parse_args(argv)
    params = None
    if args.params:
        from sim_bridge.params import read_parm
        params = read_parm(args.params)
    print(square_report(params))
    return 0


if __name__ == "__main__":
    sys.exit(main())
