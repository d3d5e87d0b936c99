"""`supervisor train` and `supervisor tune`: PPO on the batched simulator and the Optuna search over its
settings; their shared flags (add_ppo_args) and the TrainSettings they make (train_settings)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from supervisor.learning.cli.common import (
    add_autopilot_args,
    add_contract_args,
    add_contract_version_arg,
    autopilot_params,
    check_directory_writable,
    check_model_outputs,
    command_line,
    export_if_asked,
    guarded,
)

if TYPE_CHECKING:
    from supervisor.learning.train import TrainSettings


def add_ppo_args(p: argparse.ArgumentParser) -> None:
    from_defaults = "(default %(default)s)"
    p.add_argument("--wind", default="0", help="wind spec F@HEADING_DEG, ranges LO-HI, alternatives a,b "
                   "(e.g. 5@90, 0-5@0-360, none) " + from_defaults)
    p.add_argument("--gusts", type=float, default=0.0, help="rms gust force, N " + from_defaults)
    p.add_argument("--seed", type=int, default=0, help=from_defaults)
    p.add_argument("--n-envs", type=int, default=16, help="legs flown in parallel on one batched simulator "
                   + from_defaults)
    p.add_argument("--n-steps", type=int, default=826, help="RL steps per PPO update, over all envs " + from_defaults)
    p.add_argument("--batch-size", type=int, default=128, help=from_defaults)
    p.add_argument("--learning-rate", type=float, default=0.003, help=from_defaults)
    p.add_argument("--epochs", type=int, default=3, help=from_defaults)
    p.add_argument("--gamma", type=float, default=0.99, help=from_defaults)
    p.add_argument("--ent-coef", type=float, default=0.0, help=from_defaults)
    p.add_argument("--log-std-init", type=float, default=0.0, help="initial log std of the action noise "
                   + from_defaults)
    add_contract_args(p)
    p.add_argument("--start-speed", type=float, default=1.5, help="episode start velocity uniform in +-this per "
                   "axis, m/s " + from_defaults)
    p.add_argument("--keep-autopilot-state", action="store_true", help="start each episode with the autopilot's "
                   "integrators as the previous episode left them (trimmed for the wind), not zeroed (the paper)")
    p.add_argument("--start", choices=["box", "corner", "mixed", "chain"], default="box",
                   help="episode start distribution: box = the paper's (anywhere in the box, random velocity); "
                   "corner = horizontal legs starting at a just-captured previous waypoint, flying along the "
                   "previous leg; mixed = either with probability 1/2; chain = 4 such legs per episode, the "
                   "next begun where the last was reached " + from_defaults)
    p.add_argument("--cross-weight", type=float, default=1.0, help="factor on the reward's cross-track term "
                   "(1 = the paper's) " + from_defaults)
    p.add_argument("--xte-weight", type=float, default=0.0, help="not in the paper: penalty per metre of "
                   "distance from the leg's line per second flown (0 = off) " + from_defaults)
    add_autopilot_args(p)


def train_settings(args: argparse.Namespace, timesteps: int) -> TrainSettings:
    """The TrainSettings of train's and tune's flags (tune: the study's fixed base)."""
    from supervisor.learning.train import TrainSettings

    params = autopilot_params(args)
    return TrainSettings(wind=args.wind, gusts_rms_n=args.gusts, timesteps=timesteps, seed=args.seed,
                         n_envs=args.n_envs, rollout_steps=args.n_steps, batch_size=args.batch_size,
                         learning_rate=args.learning_rate, n_epochs=args.epochs, gamma=args.gamma,
                         ent_coef=args.ent_coef, log_std_init=args.log_std_init, bounding_box_m=args.box,
                         scaling_factor=args.scaling_factor, steps_u=args.steps_u, params=params,
                         airframe=args.airframe,
                         start_speed_mps=args.start_speed, keep_autopilot_state=args.keep_autopilot_state,
                         start=args.start, cross_weight=args.cross_weight, xte_weight=args.xte_weight,
                         contract_version=getattr(args, "contract_version", 1))


def _cmd_train(args: argparse.Namespace) -> int:
    from supervisor.learning.train import train

    settings = train_settings(args, args.timesteps)
    check_model_outputs(args)
    if args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every {args.checkpoint_every}: expected >= 0 RL steps (0 = never)")
    if args.checkpoint_every > 0:  # the first checkpoint would fail there, and end the run unsaved
        out = Path(args.output)
        check_directory_writable(out.with_name(out.stem + "_checkpoints"), f"--checkpoint-every (into "
                                  f"{out.stem}_checkpoints/)")
    if args.tensorboard:
        import importlib.util

        if importlib.util.find_spec("tensorboard") is None:
            raise ValueError("--tensorboard needs the tensorboard package (pip install tensorboard)")
        check_directory_writable(Path(args.tensorboard), f"--tensorboard {args.tensorboard}")
    result = train(settings, args.output, command=command_line(args), progress_bar=not args.no_progress,
                   tensorboard_log=args.tensorboard, checkpoint_every=args.checkpoint_every)
    episodes = (f"last 100 episodes: mean return {result.mean_return_last:.1f}, reached "
                f"{100 * result.success_last:.0f} %" if result.episodes else "no episode ended yet")  # not "nan %"
    print(f"trained {result.timesteps} RL steps ({result.episodes} episodes) in {result.wall_s:.1f} s "
          f"({result.timesteps / result.wall_s:.0f} steps/s); {episodes}; saved {result.model_path}")
    export_if_asked(result.model_path, args.export)
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from supervisor.learning.tune import tune

    settings = train_settings(args, args.timesteps)
    check_directory_writable(Path(args.out_dir), f"--out-dir {args.out_dir}")  # before hours of trials
    return tune(args, settings, command=command_line(args))


def add_train(subparsers: argparse._SubParsersAction) -> None:
    """Add `train` (PPO)."""
    p = subparsers.add_parser("train", help="train a supervisory policy with PPO on the batched simulator",
                              description="Train PPO (2x128 tanh) on the paper's waypoint task; defaults are the "
                              "paper's best 5 N @ 90 deg settings.")
    add_ppo_args(p)
    add_contract_version_arg(p)  # v2's next-leg preview is seen with --start chain
    p.add_argument("--timesteps", type=int, default=200_000, help="RL steps in total (default %(default)s)")
    p.add_argument("-o", "--output", required=True, help="model file (.zip)")
    p.add_argument("--export", metavar="NPZ", help="also export the policy to this .npz")
    p.add_argument("--tensorboard", metavar="DIR", help="write TensorBoard logs here")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                   help="save a checkpoint every this many RL steps (0 = never)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=guarded(_cmd_train))


def add_tune(subparsers: argparse._SubParsersAction) -> None:
    """Add `tune` (the Optuna search over train's settings)."""
    p = subparsers.add_parser("tune", help="Optuna search over PPO settings, scaling factor, steps_u and gains",
                              description="Each trial trains a policy and scores it by mean total reward over "
                              "held-out evaluation legs; pruned trials stop early. The searched settings "
                              "(--learning-rate, --batch-size, --epochs, --n-steps, --scaling-factor, --steps-u, "
                              "and the gains with --tune-gains) are sampled per trial: their flags are ignored "
                              "here. Every other flag is the study's fixed base; a study continued with a "
                              "different base is refused.")
    add_ppo_args(p)
    p.add_argument("--trials", type=int, default=20, help="(default %(default)s)")
    p.add_argument("--timesteps", type=int, default=60_000, help="RL steps per trial (default %(default)s)")
    p.add_argument("--storage", default="sqlite:///tune.db", help="Optuna RDB storage URL, e.g. sqlite:///tune.db "
                   "or, for several machines on one study, postgresql://user:password@host/db (through psycopg) "
                   "(default %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="processes running trials on the study at once on this "
                   "machine, the --trials shared among them (default %(default)s)")
    p.add_argument("--study", default="rl-supervisor", help="study name (default %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=10, help="held-out legs per evaluation, >= 10 "
                   "(default %(default)s)")
    p.add_argument("--tune-gains", action="store_true", help="also search the autopilot's PSC_* gains")
    p.add_argument("--out-dir", default="tune-out", help="best settings YAML and .parm go here "
                   "(default %(default)s)")
    p.set_defaults(func=guarded(_cmd_tune))
