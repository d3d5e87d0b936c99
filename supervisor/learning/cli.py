"""`supervisor train | evolve | td3 | tune | export | evaluate`: registered into the `supervisor` command.

Only argparse is imported at module level, so `supervisor run` never pays for (or depends on) torch, SB3,
gymnasium or the simulator; each handler imports what it needs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from supervisor.learning.reference import REFERENCES  # numpy only: cheap at CLI start-up


def _command_line(args: argparse.Namespace | None = None) -> str:
    """The command as typed (stored in every trained model and policy file)."""
    import shlex
    import sys

    argv = getattr(args, "argv", None)
    if argv is None:
        argv = sys.argv[1:]
    return "supervisor " + " ".join(shlex.quote(a) for a in argv)


def _gains(text_items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in text_items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise SystemExit(f"supervisor: --param {item!r}: expected NAME=VALUE, e.g. PSC_VELXY_P=2.0") from None
    return out


def _add_ppo_args(p: argparse.ArgumentParser) -> None:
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
    _add_contract_args(p)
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
    _add_autopilot_args(p)


def _add_contract_args(p: argparse.ArgumentParser) -> None:
    """--box / --scaling-factor / --steps-u: the policy contract a command trains (defaults: the paper's)."""
    d = "(default %(default)s)"
    p.add_argument("--box", type=float, default=20.0, help="bounding box edge (the longest leg), m " + d)
    p.add_argument("--scaling-factor", type=float, default=0.12, help="setpoint offset = box * this * action " + d)
    p.add_argument("--steps-u", type=int, default=31, help="physics steps (10 ms) per action " + d)


def _add_autopilot_args(p: argparse.ArgumentParser) -> None:
    """--param / --params-file (read back by _autopilot_params)."""
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="autopilot parameter override (ArduPilot name and units), repeatable")
    p.add_argument("--params-file", help="autopilot parameters from an ArduPilot .parm file")


def _autopilot_params(args: argparse.Namespace) -> dict[str, float]:
    """--params-file, then the --param overrides on top."""
    params: dict[str, float] = {}
    if args.params_file:
        from sim_bridge.params import read_parm

        try:
            params.update(read_parm(args.params_file))
        except OSError as exc:
            raise ValueError(f"--params-file {args.params_file}: {exc.strerror or exc}") from None
    params.update(_gains(args.param))
    return params


def _settings(args: argparse.Namespace, timesteps: int) -> object:
    from supervisor.learning.train import TrainSettings

    params = _autopilot_params(args)
    return TrainSettings(wind=args.wind, gusts_rms_n=args.gusts, timesteps=timesteps, seed=args.seed,
                         n_envs=args.n_envs, rollout_steps=args.n_steps, batch_size=args.batch_size,
                         learning_rate=args.learning_rate, n_epochs=args.epochs, gamma=args.gamma,
                         ent_coef=args.ent_coef, log_std_init=args.log_std_init, bounding_box_m=args.box,
                         scaling_factor=args.scaling_factor, steps_u=args.steps_u, params=params,
                         start_speed_mps=args.start_speed, keep_autopilot_state=args.keep_autopilot_state,
                         start=args.start, cross_weight=args.cross_weight, xte_weight=args.xte_weight,
                         contract_version=getattr(args, "contract_version", 1))


def _check_writable(path: str | None, what: str, suffix: str | None = None) -> None:
    """Refuse an output that cannot be written before hours of work go into it (a missing or read-only
    directory, a wrong suffix), with the flag's name.

    :raises ValueError: naming ``what`` and the reason
    """
    if not path:
        return
    out = Path(path)
    if suffix is not None and out.suffix != suffix:
        raise ValueError(f"{what} {path}: expected a {suffix} file")
    if out.is_dir():  # else found only when the result is renamed into place, after all the work
        raise ValueError(f"{what} {path}: is a directory, expected a file name")
    _check_directory_writable(out.parent, f"{what} {path}")


def _check_directory_writable(directory: Path, what: str) -> None:
    """Make ``directory`` (as the command would) and write a file in it: os.access says yes to root even on
    /proc, a real probe does not. :raises ValueError: naming ``what``"""
    import os
    import tempfile

    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-check-", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = ("a part of the path is a file, not a directory" if isinstance(exc, (FileExistsError,
                  NotADirectoryError)) else exc.strerror or exc)
        raise ValueError(f"{what}: cannot write there ({reason})") from None


def _export_if_asked(model_path: object, npz: str | None) -> None:
    """--export NPZ of train and evolve: check and write the numpy policy beside the model."""
    if npz:
        from supervisor.learning.export import export

        _, err = export(model_path, npz)
        print(f"exported {npz} (numpy vs SB3 (float64) max difference {err:.2e})")


def _cmd_train(args: argparse.Namespace) -> int:
    from supervisor.learning.train import train

    settings = _settings(args, args.timesteps)
    _check_writable(args.output, "-o", ".zip")
    _check_writable(args.export, "--export", ".npz")
    if args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every {args.checkpoint_every}: expected >= 0 RL steps (0 = never)")
    if args.checkpoint_every > 0:  # the first checkpoint would fail there, and end the run unsaved
        out = Path(args.output)
        _check_directory_writable(out.with_name(out.stem + "_checkpoints"), f"--checkpoint-every (into "
                                  f"{out.stem}_checkpoints/)")
    if args.tensorboard:
        import importlib.util

        if importlib.util.find_spec("tensorboard") is None:
            raise ValueError("--tensorboard needs the tensorboard package (pip install tensorboard)")
        _check_directory_writable(Path(args.tensorboard), f"--tensorboard {args.tensorboard}")
    result = train(settings, args.output, command=_command_line(args), progress_bar=not args.no_progress,
                   tensorboard_log=args.tensorboard, checkpoint_every=args.checkpoint_every)
    episodes = (f"last 100 episodes: mean return {result.mean_return_last:.1f}, reached "
                f"{100 * result.success_last:.0f} %" if result.episodes else "no episode ended yet")  # not "nan %"
    print(f"trained {result.timesteps} RL steps ({result.episodes} episodes) in {result.wall_s:.1f} s "
          f"({result.timesteps / result.wall_s:.0f} steps/s); {episodes}; saved {result.model_path}")
    _export_if_asked(result.model_path, args.export)
    return 0


def _cmd_evolve(args: argparse.Namespace) -> int:
    from supervisor.learning.evolve import EvolveSettings, evolve

    params = _autopilot_params(args)
    settings = EvolveSettings(iterations=args.iterations, population=args.population, sigma=args.sigma,
                              learning_rate=args.learning_rate, paths_per_candidate=args.paths, seed=args.seed,
                              wind=args.wind, bounding_box_m=args.box, scaling_factor=args.scaling_factor,
                              steps_u=args.steps_u, params=params, max_turn_deg=args.max_turn,
                              xte_weight=args.xte_weight, time_weight=args.time_weight)
    _check_writable(args.output, "-o", ".zip")
    _check_writable(args.export, "--export", ".npz")

    def progress(it: int, fitness: float, xte: float) -> None:
        if not args.no_progress and (it == 1 or it % 10 == 0 or it == settings.iterations):
            print(f"iteration {it}/{settings.iterations}: fitness {fitness:.2f}, mean XTE {xte:.3f} m", flush=True)

    result = evolve(settings, args.output, command=_command_line(args), progress=progress)
    print(f"evolved {result.iterations} iterations in {result.wall_s:.1f} s; fitness {result.fitness[0]:.2f} -> "
          f"{result.fitness[-1]:.2f} (on each iteration's own paths); saved {result.model_path}")
    _export_if_asked(result.model_path, args.export)
    return 0


def _cmd_td3(args: argparse.Namespace) -> int:
    from supervisor.learning.td3 import TD3Settings, td3

    try:
        widths = tuple(int(w) for w in args.critic_width.split(",")) if args.critic_width else ()
    except ValueError:
        raise ValueError(f"--critic-width {args.critic_width!r}: expected comma-separated integers, e.g. 256,256") \
            from None
    settings = TD3Settings(timesteps=args.timesteps, seed=args.seed, init=args.init, n_envs=args.n_envs,
                           wind=args.wind, bounding_box_m=args.box, scaling_factor=args.scaling_factor,
                           steps_u=args.steps_u, params=_autopilot_params(args), chain_legs=args.chain_legs,
                           max_turn_deg=args.max_turn, gamma=args.gamma, actor_learning_rate=args.actor_learning_rate,
                           critic_learning_rate=args.critic_learning_rate, actor_warmup=args.actor_warmup,
                           policy_delay=args.policy_delay, gradient_steps=args.gradient_steps,
                           batch_size=args.batch_size, buffer_size=args.buffer_size, tau=args.tau,
                           action_noise=args.action_noise, critic_width=widths, xte_weight=args.xte_weight,
                           time_cost=args.time_cost, fail_penalty=args.fail_penalty,
                           validate_every=args.validate_every, validation_paths=args.validation_paths,
                           select=args.select)
    _check_writable(args.output, "-o", ".zip")
    _check_writable(args.export, "--export", ".npz")
    if args.checkpoint_dir:
        _check_directory_writable(Path(args.checkpoint_dir), f"--checkpoint-dir {args.checkpoint_dir}")

    def progress(row: dict[str, float]) -> None:
        if not args.no_progress:
            print(f"{row['t']}/{settings.timesteps} steps ({row['wall_s']:.0f} s): validation fitness "
                  f"{row['fitness']:.3f}, mean XTE {row['xte_m']:.4f} m, time {row['time_ratio']:.3f} x minimum, "
                  f"legs reached {100 * row['completed']:.0f} %", flush=True)

    result = td3(settings, args.output, command=_command_line(args), checkpoint_dir=args.checkpoint_dir,
                 progress=progress)
    print(f"trained {result.timesteps} steps in {result.wall_s:.1f} s; wrote the actor of step "
          f"{result.selected_timesteps} ({settings.select}) to {result.model_path}")
    _export_if_asked(result.model_path, args.export)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from supervisor.learning.export import export

    _check_writable(args.output, "-o", ".npz")
    policy, err = export(args.model, args.output)
    print(f"exported {args.output}: {len(policy.weights)} layers, contract box {policy.contract.bounding_box_m} m, "
          f"scaling {policy.contract.scaling_factor}, steps_u {policy.contract.steps_u}; "
          f"numpy vs SB3 (float64) max difference {err:.2e}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from supervisor.learning import evaluate as ev
    from supervisor.learning.wind import WindSpec
    from supervisor.policy import Contract

    controllers = [ev.controller_from_policy(p) for p in args.policy or []]
    if args.baseline == "pid":
        if controllers:
            base = ev.pid_controller(controllers[0].contract, controllers[0].params)
        else:
            base = ev.pid_controller(Contract(), {})
        controllers.insert(0, base)
        for k, speed in enumerate(args.slow_baseline or [], start=1):
            controllers.insert(k, ev.pid_controller(base.contract, base.params, speed))
    elif args.slow_baseline:
        raise SystemExit("supervisor evaluate: --slow-baseline needs --baseline pid")
    # flags that would do nothing: said so, rather than a report that silently lacks what was asked for
    if args.reference_scaling is not None and not args.reference:
        raise ValueError("--reference-scaling sets the references' contract: it needs --reference carrot|line")
    if args.figures and args.no_figures:
        raise ValueError("--figures DIR and --no-figures contradict each other")
    for name in args.reference or []:
        box = controllers[0].contract.bounding_box_m if controllers else Contract().bounding_box_m
        params = controllers[0].params if controllers else {}
        controllers.append(ev.reference_named(name, box, params, args.reference_scaling))
    if not controllers:
        raise SystemExit("supervisor evaluate: nothing to evaluate (give --policy, --reference and/or --baseline pid)")
    # everything the report needs is checked before the flights: a missing notes file or an unwritable output
    # must not surface after minutes of evaluation (or leave new figures beside an old report)
    for flag in ("single_legs", "square_starts", "sweep_starts", "rotated_starts"):
        if getattr(args, flag) < 1:
            raise ValueError(f"--{flag.replace('_', '-')} {getattr(args, flag)}: expected >= 1")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed}: expected >= 0")
    try:
        notes = Path(args.notes).read_text() if args.notes else ""
    except OSError as exc:
        raise ValueError(f"--notes {args.notes}: {exc.strerror or exc}") from None
    _check_writable(args.output, "-o")
    for policy in args.policy or []:  # `--policy p.npz -o p.npz` replaced the policy by the report
        if Path(policy).exists() and Path(args.output).exists() and Path(policy).samefile(args.output):
            raise ValueError(f"-o {args.output}: is the policy file --policy {policy}; the report would replace it")
    if args.figures:
        _check_directory_writable(Path(args.figures), f"--figures {args.figures}")
    elif not args.no_figures:
        _check_directory_writable(Path(args.output).parent / "figures", f"-o {args.output} (its figures/ beside it)")
    scenarios = args.scenario or list(ev.SCENARIOS)
    wind = WindSpec.parse(args.wind)
    if not wind.is_fixed:
        raise SystemExit(f"supervisor evaluate: --wind {args.wind!r} must be one fixed F@HEADING")
    alt = wind.alternatives[0]
    conds = ev.build_conditions(scenarios, controllers[0].contract.bounding_box_m, args.seed,
                                wind=(alt.force_n[0], alt.from_heading_deg[0]), single_n=args.single_legs,
                                square_starts=args.square_starts, sweep_starts=args.sweep_starts,
                                rotated_starts=args.rotated_starts)
    out = Path(args.output)
    try:
        result = ev.evaluate(controllers, conds, seed=args.seed, progress=lambda s: print(s, flush=True))
    except ev.EvaluationInterrupted as exc:
        # keep the scenarios flown, beside (never over) the requested report, without figures (they would
        # replace the full report's)
        if exc.partial is None:
            raise KeyboardInterrupt("before any scenario was flown by every controller; nothing written") from None
        from mission.atomicfile import write_text_atomic

        partial = out.with_name(out.stem + "_interrupted" + out.suffix)
        flown = sorted({c.scenario for c in exc.partial.conditions}, key=ev.SCENARIOS.index)
        write_text_atomic(partial, ev.markdown_report(exc.partial, _command_line(args), {}).replace(
            "\n", f"\n\n**Interrupted**: only the scenarios {', '.join(flown)} were flown.\n", 1))
        raise KeyboardInterrupt(f"after the scenarios {', '.join(flown)}; their report is {partial}") from None
    figures = {}
    if not args.no_figures:
        fig_dir = Path(args.figures) if args.figures else out.parent / "figures"
        import os

        figures = ev.write_figures(result, fig_dir, os.path.relpath(fig_dir, out.parent))
    text = ev.markdown_report(result, _command_line(args), figures)
    if notes:
        text += "\n" + notes
    from mission.atomicfile import write_text_atomic

    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, text)  # an interrupted or failed write keeps the previous report whole
    print("\n".join(ev.headline(result)))
    print(f"wrote {out} ({result.wall_s:.1f} s)")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from supervisor.learning.tune import tune

    settings = _settings(args, args.timesteps)
    _check_directory_writable(Path(args.out_dir), f"--out-dir {args.out_dir}")  # before hours of trials
    return tune(args, settings, command=_command_line(args))


def _guarded(handler):  # type: ignore[no-untyped-def]
    """Bad input (a missing or corrupt file, an invalid setting) ends with a one-line reason and exit 1.
    SIGTERM (a batch scheduler, `kill`, systemd) is handled as Ctrl-C is, so what was learnt is kept
    (NAME_interrupted.zip, tune's best so far); exit 143 instead of 130."""

    def run(args: argparse.Namespace) -> int:
        import signal
        import sys

        from supervisor.learning import interrupt

        name = handler.__name__.removeprefix("_cmd_")
        with interrupt.sigterm_as_interrupt():
            try:
                return int(handler(args) or 0)
            except (ValueError, OSError) as exc:  # ContractError is a ValueError
                print(f"supervisor {name}: {exc}", file=sys.stderr)
                return 1
            except KeyboardInterrupt as exc:
                how = "terminated (SIGTERM)" if interrupt.requested() else "interrupted"
                print(f"supervisor {name}: {how}" + (f" {exc}" if str(exc) else ""), file=sys.stderr)
                return 128 + signal.SIGTERM if interrupt.requested() else 130

    run.__name__ = handler.__name__
    return run


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add train, evolve, td3, tune, export and evaluate to the `supervisor` command's subparsers."""
    p = subparsers.add_parser("train", help="train a supervisory policy with PPO on the batched simulator",
                              description="Train PPO (2x128 tanh) on the paper's waypoint task; defaults are the "
                              "paper's best 5 N @ 90 deg settings.")
    _add_ppo_args(p)
    p.add_argument("--contract-version", type=int, choices=(1, 2), default=1,
                   help="observation contract (DESIGN.md section 2): 1 the paper's 12 values, 2 plus the leg frame, "
                   "the next leg's preview (seen with --start chain) and the previous action (default %(default)s)")
    p.add_argument("--timesteps", type=int, default=200_000, help="RL steps in total (default %(default)s)")
    p.add_argument("-o", "--output", required=True, help="model file (.zip)")
    p.add_argument("--export", metavar="NPZ", help="also export the policy to this .npz")
    p.add_argument("--tensorboard", metavar="DIR", help="write TensorBoard logs here")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                   help="save a checkpoint every this many RL steps (0 = never)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_guarded(_cmd_train))

    p = subparsers.add_parser(
        "evolve", help="train a policy by evolution strategies on random multi-leg paths (deterministic)",
        description="OpenAI-ES over the actor's weights (the PPO actor's 2x128 tanh MLP): every candidate flies "
        "the same random paths deterministically; fitness = -xte_weight * mean XTE - time_weight * (time / "
        "kinematic minimum - 1) - 50 per missed leg. Writes an SB3 .zip like `train` (export it the same way).")
    d = "(default %(default)s)"
    p.add_argument("--iterations", type=int, default=150, help=d)
    p.add_argument("--population", type=int, default=24, help="candidates per iteration, even " + d)
    p.add_argument("--sigma", type=float, default=0.01, help="weight perturbation std " + d)
    p.add_argument("--learning-rate", type=float, default=0.005, help="Adam step on the weights " + d)
    p.add_argument("--paths", type=int, default=32, help="paths every candidate flies per iteration " + d)
    p.add_argument("--seed", type=int, default=0, help=d)
    p.add_argument("--wind", default="0-7@0-360", help="wind spec per path " + d)
    _add_contract_args(p)
    p.add_argument("--max-turn", type=float, default=150.0, help="largest turn between legs, deg " + d)
    p.add_argument("--xte-weight", type=float, default=100.0, help="fitness per metre of mean XTE " + d)
    p.add_argument("--time-weight", type=float, default=20.0, help="fitness per unit of time / kinematic min " + d)
    _add_autopilot_args(p)
    p.add_argument("-o", "--output", required=True, help="model file (.zip)")
    p.add_argument("--export", metavar="NPZ", help="also export the policy to this .npz")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=_guarded(_cmd_evolve))

    p = subparsers.add_parser(
        "td3", help="train the deterministic actor with TD3 (off-policy) on chained random legs",
        description="SB3's TD3: the contract's actor (it sees the 12 observations) trained through twin critics that "
        "also see the leg's line, the wind and the autopilot's state; reward per second -xte_weight * (XTE + "
        "time_cost), -fail_penalty per failed leg; started from the shipped evolved policy by default. Validates "
        "on fixed random paths every --validate-every steps. Writes an SB3 .zip like `train` (export it the "
        "same way). Defaults are the settings of the best run in the results notes.")
    d = "(default %(default)s)"
    p.add_argument("--timesteps", type=int, default=150_000, help="environment transitions " + d)
    p.add_argument("--seed", type=int, default=0, help=d)
    p.add_argument("--init", default="evolved", metavar="evolved|zero|NPZ",
                   help="initial actor: the shipped evolved policy, zero (PID-only) or a policy file " + d)
    p.add_argument("--n-envs", type=int, default=32, help="legs flown in parallel " + d)
    p.add_argument("--wind", default="0-7@0-360", help="wind spec per episode " + d)
    _add_contract_args(p)
    p.add_argument("--chain-legs", type=int, default=10, help="legs per episode " + d)
    p.add_argument("--max-turn", type=float, default=150.0, help="largest turn between legs, deg " + d)
    p.add_argument("--gamma", type=float, default=0.9, help=d)
    p.add_argument("--actor-learning-rate", type=float, default=1e-5, help=d)
    p.add_argument("--critic-learning-rate", type=float, default=3e-4, help=d)
    p.add_argument("--actor-warmup", type=int, default=15_000, help="gradient steps with the actor frozen " + d)
    p.add_argument("--policy-delay", type=int, default=4, help="critic updates per actor update " + d)
    p.add_argument("--gradient-steps", type=int, default=16, help="per n-envs transitions " + d)
    p.add_argument("--batch-size", type=int, default=512, help=d)
    p.add_argument("--buffer-size", type=int, default=500_000, help=d)
    p.add_argument("--tau", type=float, default=0.005, help=d)
    p.add_argument("--action-noise", type=float, default=0.1, help="exploration noise std, action units " + d)
    p.add_argument("--critic-width", default="256,256", help="critic hidden widths " + d)
    p.add_argument("--xte-weight", type=float, default=10.0, help="reward per metre of XTE per second " + d)
    p.add_argument("--time-cost", type=float, default=0.2, help="metres of XTE a second of flight is worth " + d)
    p.add_argument("--fail-penalty", type=float, default=100.0, help="per tipped, out-of-box or timed-out leg " + d)
    p.add_argument("--validate-every", type=int, default=25_000, help="transitions between validations " + d)
    p.add_argument("--validation-paths", type=int, default=48, help=d)
    p.add_argument("--select", choices=["final", "best"], default="final",
                   help="write the final actor or the best validated one " + d)
    p.add_argument("--checkpoint-dir", metavar="DIR", help="also save every validated actor here as .npz")
    _add_autopilot_args(p)
    p.add_argument("-o", "--output", required=True, help="model file (.zip)")
    p.add_argument("--export", metavar="NPZ", help="also export the policy to this .npz")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=_guarded(_cmd_td3))

    p = subparsers.add_parser("tune", help="Optuna search over PPO settings, scaling factor, steps_u and gains",
                              description="Each trial trains a policy and scores it by mean total reward over "
                              "held-out evaluation legs; pruned trials stop early. The searched settings "
                              "(--learning-rate, --batch-size, --epochs, --n-steps, --scaling-factor, --steps-u, "
                              "and the gains with --tune-gains) are sampled per trial: their flags are ignored "
                              "here. Every other flag is the study's fixed base; a study continued with a "
                              "different base is refused.")
    _add_ppo_args(p)
    p.add_argument("--trials", type=int, default=20, help="(default %(default)s)")
    p.add_argument("--timesteps", type=int, default=60_000, help="RL steps per trial (default %(default)s)")
    p.add_argument("--storage", default="sqlite:///tune.db", help="Optuna RDB storage URL, e.g. sqlite:///tune.db "
                   "or postgresql://user@127.0.0.1/db (default %(default)s)")
    p.add_argument("--study", default="rl-supervisor", help="study name (default %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=10, help="held-out legs per evaluation, >= 10 "
                   "(default %(default)s)")
    p.add_argument("--tune-gains", action="store_true", help="also search the autopilot's PSC_* gains")
    p.add_argument("--out-dir", default="tune-out", help="best settings YAML and .parm go here "
                   "(default %(default)s)")
    p.set_defaults(func=_guarded(_cmd_tune))

    p = subparsers.add_parser("export", help="export a trained .zip to the numpy .npz policy the daemon flies")
    p.add_argument("model", help="SB3 model .zip written by `supervisor train`")
    p.add_argument("-o", "--output", required=True, help="policy file (.npz)")
    p.set_defaults(func=_guarded(_cmd_export))

    p = subparsers.add_parser("evaluate", help="the paper's experiments: RL beside PID-only on identical seeds")
    p.add_argument("--policy", action="append", metavar="NPZ", help="policy file, repeatable")
    p.add_argument("--baseline", choices=["pid", "none"], default="pid",
                   help="PID-only baseline (action 0, same gains) (default %(default)s)")
    p.add_argument("--slow-baseline", action="append", type=float, metavar="M/S",
                   help="also fly PID-only with WPNAV_SPEED lowered to this speed (repeatable): what flying slower "
                   "alone buys, beside a policy that trades time for cross-track error")
    p.add_argument("--reference", action="append", choices=REFERENCES,
                   help="also fly a hand-written reference supervisor (supervisor/learning/reference.py): carrot "
                   "(sees only the policy's observation) or line (also knows the leg's line); repeatable")
    p.add_argument("--reference-scaling", type=float, metavar="F",
                   help="the references' contract scaling factor (default the paper's 0.12)")
    p.add_argument("--scenario", action="append", choices=["single", "square", "sweep", "langley", "rotated"],
                   help="repeatable; default all")
    p.add_argument("--wind", default="5@90", help="wind of the single-leg scenario, F@HEADING_DEG "
                   "(default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="(default %(default)s)")
    p.add_argument("--single-legs", type=int, default=30, help="(default %(default)s)")
    p.add_argument("--square-starts", type=int, default=10, help="random starts per heading (default %(default)s)")
    p.add_argument("--sweep-starts", type=int, default=5, help="random starts per sweep point (default %(default)s)")
    p.add_argument("--rotated-starts", type=int, default=5,
                   help="random starts per heading of the rotated square (default %(default)s)")
    p.add_argument("-o", "--output", default="docs/results.md", help="markdown report (default %(default)s)")
    p.add_argument("--figures", help="directory for PNGs (default: figures/ beside the report)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--notes", metavar="MD", help="markdown appended to the report (e.g. the analysis of the "
                   "numbers; supervisor/learning/results_notes.md for the shipped results)")
    p.set_defaults(func=_guarded(_cmd_evaluate))


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (python -m supervisor.learning.cli ...), for use before the daemon CLI wires us in."""
    import sys

    parser = argparse.ArgumentParser(prog="supervisor")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
