"""``python -m sim_bridge.tools.bench``: speed of the batched simulator, against the paper's simulator in this run.

Prints, in one process:
* single vehicle, full cascade (position/velocity 10 Hz, attitude/rate 100 Hz, RK4 physics, motor lag, drag,
  ground contact, wind): one ``step(10000)`` call and 10000 ``step(1)`` calls (the difference is the cost of a
  Python call per physics step);
* batched vehicle-steps/s for N = 1, 64, 1024 (one ``step(k)`` call each);
* multirotor 0.5.0 (the paper's simulator) in the same process: its ``step_speeds`` loop (physics alone, fixed
  rotor speeds) and its cascade + allocation + physics loop (``Controller.make_for`` as the paper's env does);
* the ratios, and the paper's square-path tracking figures of the shipped gains.

Timings use the process CPU clock (``time.process_time``) and the best of several repetitions, because the
machine may be shared; compiled code is warmed up (compiled or loaded from numba's cache) before timing, and
the cold-start cost of that is printed first.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np

SINGLE_TARGET = 20_000.0  # steps/s, issue 2
BATCH_TARGET = 2_000_000.0  # vehicle-steps/s at N = 1024, issue 2


def _best(fn: Callable[[], int], reps: int) -> float:
    """Best rate (units per CPU second) of fn() (which returns how many units it did) over reps runs."""
    best = 0.0
    for _ in range(reps):
        t0 = time.process_time()
        units = fn()
        dt = time.process_time() - t0
        if dt > 0:
            best = max(best, units / dt)
    return best


def _flying_sim(n: int):
    from sim_bridge.core import BatchSim

    sim = BatchSim(n, seed=1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    heads = np.radians(45.0 * (np.arange(n) % 8))
    sim.set_wind(force_n=5.0, from_heading_rad=heads)
    # a long leg so that the whole run is spent flying (shaping, sqrt controller, tilt limits all active)
    sim.set_target(position_ned_m=[2000.0, 0.0, -10.0])
    return sim


def measure(reps: int = 5, quick: bool = False) -> dict[str, float]:
    """All figures of the benchmark (steps/s or vehicle-steps/s)."""
    t0 = time.perf_counter()
    from sim_bridge.core import BatchSim

    BatchSim(1).step(1)  # compile, or load the compiled kernels from numba's cache
    out = {"warmup_s": time.perf_counter() - t0}
    scale = 10 if quick else 1

    sim = _flying_sim(1)
    n_long = 10_000 // scale

    def one_call() -> int:
        sim.step(n_long)
        return n_long

    out["single_one_call"] = _best(one_call, reps)

    sim1 = _flying_sim(1)

    def many_calls() -> int:
        for _ in range(n_long):
            sim1.step(1)
        return n_long

    out["single_step1"] = _best(many_calls, reps)

    for n, steps in ((1, 10_000), (64, 500), (1024, 100)):
        simn = _flying_sim(n)
        k = max(1, steps // scale)

        def batched(simn=simn, k=k) -> int:
            simn.step(k)
            return simn.n * k

        out[f"batch_{n}"] = _best(batched, reps)

    out.update(_measure_multirotor(max(1, reps // 2), 300 // scale))
    return out


def _measure_multirotor(reps: int, steps: int) -> dict[str, float]:
    from multirotor.models.tarott18 import SP, VP
    from multirotor.simulation import Multirotor

    from sim_bridge.airframe import hover_rotor_speed_radps

    vehicle = Multirotor(VP, SP)
    speeds = np.full(8, hover_rotor_speed_radps(), dtype=np.float32)
    vehicle.step_speeds(speeds)  # its numba functions compile on first use

    def physics() -> int:
        for _ in range(steps):
            vehicle.step_speeds(speeds)
        return steps

    out = {"multirotor_physics": _best(physics, reps)}

    from multirotor.controller.pid import Controller

    v2 = Multirotor(VP, SP)
    ctrl = Controller.make_for(v2)
    ref = np.array([10.0, 0.0, 0.0, 0.0], dtype=np.float32)

    def cascade() -> int:
        for _ in range(steps):
            action = ctrl.step(ref)
            v2.step_speeds(v2.allocate_control(action[0], action[1:4]))
        return steps

    cascade()  # warm-up
    out["multirotor_cascade"] = _best(cascade, reps)
    return out


def report(fig: dict[str, float]) -> str:
    """The printed benchmark."""
    mr_c = fig["multirotor_cascade"]
    mr_p = fig["multirotor_physics"]

    def line(label: str, value: float, unit: str, extra: str = "") -> str:
        return f"  {label:<46} {value:>14,.0f} {unit:<18} {extra}"

    lines = [
        "sim_bridge.tools.bench — Tarot T-18, full ArduPilot-style cascade, RK4 dt 0.01 s, 5 N wind, one core",
        f"  warm-up (numba compile or cache load)          {fig['warmup_s']:>14.1f} s",
        "single vehicle:",
        line("one step(10000) call", fig["single_one_call"], "steps/s",
             f"{fig['single_one_call'] / mr_c:8.0f}x multirotor cascade; target {SINGLE_TARGET:,.0f}: "
             + ("met" if fig["single_one_call"] >= SINGLE_TARGET else "NOT met")),
        line("10000 step(1) calls (Python call per step)", fig["single_step1"], "steps/s",
             f"{fig['single_step1'] / mr_c:8.0f}x multirotor cascade"),
        "batched (one step(k) call):",
    ]
    for n in (1, 64, 1024):
        v = fig[f"batch_{n}"]
        extra = f"{v / mr_c:8.0f}x multirotor cascade"
        if n == 1024:
            extra += f"; target {BATCH_TARGET:,.0f}: " + ("met" if v >= BATCH_TARGET else "NOT met")
        lines.append(line(f"N = {n}", v, "vehicle-steps/s", extra))
    lines += [
        "multirotor 0.5.0 (the paper's simulator), same process:",
        line("cascade + allocation + physics loop", mr_c, "steps/s", "1x (baseline)"),
        line("step_speeds loop (physics alone)", mr_p, "steps/s", f"{mr_p / mr_c:8.1f}x"),
    ]
    return "\n".join(lines)


MARKDOWN_INTRO = """\
Speed of `BatchSim` with the full cascade (position/velocity 10 Hz, attitude/rate 100 Hz, RK4, motor lag, drag,
ground contact, 5 N wind, flying a long leg), against the paper's simulator (`multirotor` 0.5.0, its cascade +
allocation + physics loop as the paper's env drives it) measured in the same process as the baseline. CPU time of
one core (`time.process_time`), best of the repetitions, so other jobs on a shared machine cost less than in wall
time."""

MARKDOWN_NOTES = """\
The `step(1)` line shows the cost of one Python call per physics step (a few µs): drive the simulator with
`step(n)` where you can. A cold start (no numba cache) compiles the kernels first (several seconds of CPU); with the
cache the import and first step take about a second (the warm-up row). The square-path table is the paper's
tracking task flown with the shipped gains (see [simulator.md](simulator.md)); ArduPilot SITL on the same task:
mean cross-track 0.20 m, max 0.55 m, 0.98× the kinematic minimum, peak 3.0 m/s."""


def markdown(fig: dict[str, float], run, square: str | None = None, reps: int = 5, quick: bool = False) -> str:
    """The bench as one markdown section: the figures of :func:`report` in a table, with the baseline and ratio."""
    from mission.tools.benchreport import ratio, section, table

    mr_c = fig["multirotor_cascade"]

    def met(v: float, target: float) -> str:
        return f"{target:,.0f}: " + ("met" if v >= target else "NOT met")

    rows = [
        ["one `step(10000)` call, 1 vehicle", f"{fig['single_one_call']:,.0f} steps/s",
         ratio(fig["single_one_call"], mr_c, 0),
         met(fig["single_one_call"], SINGLE_TARGET)],
        ["10000 `step(1)` calls (a Python call per step)", f"{fig['single_step1']:,.0f} steps/s",
         ratio(fig["single_step1"], mr_c, 0), ""],
    ]
    for n in (1, 64, 1024):
        v = fig[f"batch_{n}"]
        rows.append([f"batched, N = {n}, one `step(k)` call", f"{v:,.0f} vehicle-steps/s", ratio(v, mr_c, 0),
                     met(v, BATCH_TARGET) if n == 1024 else ""])
    rows += [
        ["**baseline**: multirotor 0.5.0 cascade + allocation + physics loop", f"{mr_c:,.0f} steps/s", "1×", ""],
        ["multirotor 0.5.0 `step_speeds` loop (physics alone)", f"{fig['multirotor_physics']:,.0f} steps/s",
         ratio(fig["multirotor_physics"], mr_c), ""],
        ["warm-up (numba compile or cache load), wall", f"{fig['warmup_s']:.1f} s", "", ""],
    ]
    settings = f"Best of {reps} repetitions" + (" (`--quick`: ten times fewer steps)" if quick else "") + "."
    parts = [MARKDOWN_INTRO + " " + settings,
             table(["measurement", "figure", "vs multirotor cascade", "target"], rows)]
    if square:
        parts.append("Square-path tracking, shipped gains:\n\n```\n" + square + "\n```")
    parts.append(MARKDOWN_NOTES)
    return section("Simulator core (`python -m sim_bridge.tools.bench`)", run, *parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_bridge.tools.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="repetitions per figure, best kept (default 5)")
    ap.add_argument("--quick", action="store_true", help="ten times fewer steps (a smoke run)")
    ap.add_argument("--no-square", action="store_true", help="skip the square-path tracking figures")
    ap.add_argument("--markdown", action="store_true", help="print one markdown section (docs/benchmarks.md)")
    args = ap.parse_args(argv)
    if args.reps < 1:
        print("python -m sim_bridge.tools.bench: --reps must be >= 1", file=sys.stderr)
        return 2
    from mission.tools.benchreport import RunInfo

    run = RunInfo.now()
    fig = measure(args.reps, args.quick)
    if args.markdown:
        from sim_bridge.plots import square_report

        print(markdown(fig, run, None if args.no_square else square_report(), args.reps, args.quick), end="")
        return 0
    print(report(fig), flush=True)
    if not args.no_square:
        from sim_bridge.plots import square_report

        print("square-path tracking, shipped gains (ArduPilot SITL on the same task: mean xt 0.20 m, max 0.55 m, "
              "0.98x kinematic minimum, peak 3.0 m/s):")
        print("\n".join("  " + s for s in square_report().splitlines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
