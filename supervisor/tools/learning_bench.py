"""Benchmark of the learning stack: `python -m supervisor.tools.learning_bench [--quick] [--train-wind]`.

Prints, measured in this process on this machine:
* environment throughput, RL steps/s and physics (vehicle) steps/s: the single gymnasium env, and the
  batched VecEnv at several N, with the ratio to the single env;
* PPO throughput (RL steps/s of model.learn on the batched VecEnv) and the share of time PPO's own update
  takes against stepping the environment alone; the same for `supervisor td3`'s TD3;
* the wall-clock of training the shipped wind policy: as recorded in supervisor/policies/wind_5n_90.npz
  when it was trained, and re-measured with --train-wind (same command, takes minutes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

POLICY_DIR = Path(__file__).resolve().parents[1] / "policies"


def _rate(fn, min_s: float) -> tuple[float, int]:
    """Calls fn() until min_s seconds have passed; returns (calls per second, calls)."""
    fn()  # warm-up (numba dispatch, caches)
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= min_s:
            return n / dt, n


def bench_single(min_s: float) -> float:
    from supervisor.learning.env import WaypointEnv

    env = WaypointEnv()
    env.reset(seed=0)
    zero = np.zeros(3, dtype=np.float32)

    def step() -> None:
        _, _, te, tr, _ = env.step(zero)
        if te or tr:
            env.reset()

    rate, _ = _rate(step, min_s)
    return rate


def bench_batched(n_envs: int, min_s: float) -> float:
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    venv = BatchedWaypointVecEnv(n_envs, seed=0)
    venv.reset()
    zero = np.zeros((n_envs, 3), dtype=np.float32)
    rate, _ = _rate(lambda: venv.step(zero), min_s)
    return rate * n_envs


def bench_ppo(timesteps: int, n_envs: int) -> float:
    import torch

    from supervisor.learning.train import TrainSettings, build_model
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    torch.set_num_threads(1)
    settings = TrainSettings(wind="5@90", timesteps=timesteps, n_envs=n_envs, seed=0)
    env = BatchedWaypointVecEnv(n_envs, settings.episode_config(), seed=0)
    model = build_model(settings, env)
    model.learn(2 * settings.rollout_steps)  # warm-up
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - t0)


def bench_td3(timesteps: int) -> tuple[float, float]:
    """Transitions/s of `supervisor td3`'s learn (its default settings: 32 envs, 16 gradient steps of batch 512
    per 32 transitions), and of its environment alone (with the critic's extra state) in the same process."""
    import torch

    from supervisor.learning.td3 import PathRewardVecEnv, TD3Settings, build_td3

    torch.set_num_threads(1)
    settings = TD3Settings(timesteps=timesteps, actor_warmup=0)
    env = PathRewardVecEnv(settings.n_envs, settings, settings.seed)
    model = build_td3(settings, env)
    model.learn(settings.batch_size)  # warm-up: fills a batch's worth of the buffer
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    learn = timesteps / (time.perf_counter() - t0)
    env.reset()
    zero = np.zeros((settings.n_envs, 3), dtype=np.float32)
    rate, _ = _rate(lambda: env.step(zero), 1.0)
    return learn, rate * settings.n_envs


MARKDOWN_INTRO = """\
Throughput of the learning stack in one process: the single gymnasium env (`WaypointEnv`, the
baseline of the ratios), the batched VecEnv, and PPO's and `supervisor td3`'s TD3's `learn` against their
environment stepped alone in the same process (the difference is the share of the learner's own updates).
`--train-wind` re-runs the shipped wind policy's training command and times it (goal ≤ 5 min)."""

MARKDOWN_NOTES = """\
- The single env pays a Python termination check (reached / tipped / out of bounds) after every 10 ms physics
  step, `steps_u` of them per RL step; a cheap pre-check skips the full classification when no leg can end.
  Batching amortises the rest over N vehicles, so training uses the VecEnv.
- Training is deterministic for a seed (see [research.md](research.md) on reproducing the shipped weights); the
  shipped policies' training and evolution wall times are recorded in their policy files
  (`supervisor/policies/*.npz`, metadata `train_wall_s`)."""


def markdown(fig: dict, run, quick: bool = False) -> str:
    """The bench as one markdown section; ``fig`` as :func:`measure` returns it."""
    from mission.tools.benchreport import ratio, section, table

    single, steps_u = fig["single"], fig["steps_u"]
    rows = [["**baseline**: single gymnasium env (`WaypointEnv`)", f"{single:,.0f}", f"{single * steps_u:,.0f}", "1×"]]
    for n, rate in fig["batched"].items():
        rows.append([f"batched VecEnv, N = {n}", f"{rate:,.0f}", f"{rate * steps_u:,.0f}", ratio(rate, single)])
    env16, ppo = fig["env16"], fig["ppo"]
    rows.append(["PPO `learn`, N = 16 (paper settings)", f"{ppo:,.0f}", "—",
                 f"{ratio(ppo, single)}; env alone {env16:,.0f}/s: PPO's updates take {100 * (1 - ppo / env16):.0f} %"])
    td3, td3_env = fig["td3"], fig["td3_env"]
    rows.append(["TD3 `learn`, N = 32 (`supervisor td3` defaults)", f"{td3:,.0f}", "—",
                 f"{ratio(td3, single)}; env alone (with the critic's extra state) {td3_env:,.0f}/s: the 16 gradient "
                 f"steps of batch 512 per 32 transitions take {100 * (1 - td3 / td3_env):.0f} %"])
    parts = [MARKDOWN_INTRO + f" `steps_u` = {steps_u} physics steps of 10 ms per RL step"
             + ("; `--quick` (shorter, noisier measurements)." if quick else "."),
             table(["measurement", "RL steps/s", "physics steps/s", "vs single env"], rows)]
    wind = fig.get("wind")
    if wind:
        line = (f"Shipped wind policy (`{wind['command']}`): trained {wind['timesteps']} RL steps in "
                f"{wind['wall_s']:.0f} s wall ({wind['wall_s'] / 60:.1f} min, recorded in its policy file; "
                "goal ≤ 5 min)")
        if fig.get("retrained_s") is not None:
            line += f"; re-trained in this run in **{fig['retrained_s']:.0f} s wall**"
        parts.append(line + ".")
    parts.append(MARKDOWN_NOTES)
    return section("Training (`python -m supervisor.tools.learning_bench`)", run, *parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m supervisor.tools.learning_bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="shorter measurements (noisier)")
    parser.add_argument("--train-wind", action="store_true",
                        help="re-run the shipped wind policy's training command and time it (minutes)")
    parser.add_argument("--markdown", action="store_true", help="print one markdown section (docs/benchmarks.md)")
    args = parser.parse_args(argv)
    from mission.tools.benchreport import RunInfo

    run = RunInfo.now()
    say = (lambda *a, **k: None) if args.markdown else print
    fig: dict = {"batched": {}}
    min_s = 1.0 if args.quick else 3.0
    from supervisor.policy import Contract

    steps_u = fig["steps_u"] = Contract().steps_u
    say(f"learning benchmark (steps_u = {steps_u} physics steps of 10 ms per RL step; 1 process)")
    single = fig["single"] = bench_single(min_s)
    say(f"  single gymnasium env      : {single:9.0f} RL steps/s  {single * steps_u:11.0f} physics steps/s   1.0x")
    for n in (16, 64, 256):
        rate = fig["batched"][n] = bench_batched(n, min_s)
        say(f"  batched VecEnv N = {n:<4d}   : {rate:9.0f} RL steps/s  {rate * steps_u:11.0f} physics steps/s "
            f"{rate / single:5.1f}x")
    env16 = fig["env16"] = bench_batched(16, min_s)
    ppo = fig["ppo"] = bench_ppo(8_000 if args.quick else 25_000, 16)
    say(f"  PPO learn, N = 16         : {ppo:9.0f} RL steps/s  (env alone {env16:.0f}/s: PPO updates take "
        f"{100 * (1 - ppo / env16):.0f} % of training time)")
    td3, td3_env = bench_td3(1_600 if args.quick else 4_800)
    fig.update(td3=td3, td3_env=td3_env)
    say(f"  TD3 learn, N = 32         : {td3:9.0f} steps/s     (env alone {td3_env:.0f}/s: TD3's 16 gradient "
        f"steps per 32 transitions take {100 * (1 - td3 / td3_env):.0f} % of training time)")
    wind = POLICY_DIR / "wind_5n_90.npz"
    if wind.is_file():
        from supervisor.policy import NumpyPolicy

        meta = NumpyPolicy.load(wind).metadata
        wall = meta.extra.get("train_wall_s")
        steps = meta.extra.get("train_timesteps")
        if wall:
            fig["wind"] = {"wall_s": float(wall), "timesteps": steps, "command": meta.command}
            say(f"  shipped wind policy       : trained {steps} RL steps in {wall:.0f} s wall "
                f"({wall / 60:.1f} min; goal <= 5 min) by `{meta.command}`")
        if args.train_wind:
            import shlex
            import tempfile

            from supervisor.learning import cli

            cmd = shlex.split(meta.command)[1:]
            with tempfile.TemporaryDirectory() as tmp:
                out = cmd.index("-o") + 1 if "-o" in cmd else cmd.index("--output") + 1
                cmd[out] = str(Path(tmp) / "wind.zip")
                if "--export" in cmd:
                    k = cmd.index("--export")
                    del cmd[k:k + 2]
                cmd.append("--no-progress")
                t0 = time.perf_counter()
                cli.main(cmd)
                fig["retrained_s"] = time.perf_counter() - t0
                say(f"  re-trained now            : {fig['retrained_s']:.0f} s wall")
    else:
        say(f"  shipped wind policy       : {wind} not found")
    if args.markdown:
        print(markdown(fig, run, args.quick), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
