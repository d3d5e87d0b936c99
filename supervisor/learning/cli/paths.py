"""`supervisor evolve`, `supervisor td3` and `supervisor clone`: the deterministic actor trained on random
multi-leg paths, by evolution strategies, by TD3 or by cloning a teacher; all write the PPO-format .zip that
`export` reads."""

from __future__ import annotations

import argparse
from pathlib import Path

from supervisor.learning.cli.common import (
    add_autopilot_args,
    add_contract_args,
    add_contract_version_arg,
    add_model_output_args,
    autopilot_params,
    check_directory_writable,
    check_model_outputs,
    command_line,
    export_if_asked,
    guarded,
)


def _cmd_evolve(args: argparse.Namespace) -> int:
    from supervisor.learning.evolve import EvolveSettings, evolve

    params = autopilot_params(args)
    settings = EvolveSettings(iterations=args.iterations, population=args.population, sigma=args.sigma,
                              learning_rate=args.learning_rate, paths_per_candidate=args.paths, seed=args.seed,
                              wind=args.wind, bounding_box_m=args.box, scaling_factor=args.scaling_factor,
                              steps_u=args.steps_u, params=params, airframe=args.airframe,
                              max_turn_deg=args.max_turn, contract_version=args.contract_version,
                              xte_weight=args.xte_weight, time_weight=args.time_weight, init=args.init)
    check_model_outputs(args)

    def progress(it: int, fitness: float, xte: float) -> None:
        if not args.no_progress and (it == 1 or it % 10 == 0 or it == settings.iterations):
            print(f"iteration {it}/{settings.iterations}: fitness {fitness:.2f}, mean XTE {xte:.3f} m", flush=True)

    result = evolve(settings, args.output, command=command_line(args), progress=progress)
    print(f"evolved {result.iterations} iterations in {result.wall_s:.1f} s; fitness {result.fitness[0]:.2f} -> "
          f"{result.fitness[-1]:.2f} (on each iteration's own paths); saved {result.model_path}")
    export_if_asked(result.model_path, args.export)
    return 0


def _cmd_td3(args: argparse.Namespace) -> int:
    from supervisor.learning.td3 import TD3Settings, td3

    try:
        widths = tuple(int(w) for w in args.critic_width.split(",")) if args.critic_width else ()
    except ValueError:
        raise ValueError(f"--critic-width {args.critic_width!r}: expected comma-separated integers, e.g. 256,256") \
            from None
    from supervisor.learning.td3 import FLIGHT_MAX_TURN_DEG, FLIGHT_WIND

    flight = args.task == "flight"
    wind = args.wind if args.wind is not None else (FLIGHT_WIND if flight else "0-7@0-360")
    max_turn = args.max_turn if args.max_turn is not None else (FLIGHT_MAX_TURN_DEG if flight else 150.0)
    settings = TD3Settings(timesteps=args.timesteps, seed=args.seed, init=args.init, n_envs=args.n_envs,
                           wind=wind, task=args.task, randomise_every=args.randomise_every,
                           vehicle_groups=args.vehicle_groups,
                           bounding_box_m=args.box, scaling_factor=args.scaling_factor,
                           steps_u=args.steps_u, params=autopilot_params(args), airframe=args.airframe,
                           chain_legs=args.chain_legs, contract_version=args.contract_version,
                           max_turn_deg=max_turn, gamma=args.gamma, actor_learning_rate=args.actor_learning_rate,
                           critic_learning_rate=args.critic_learning_rate, actor_warmup=args.actor_warmup,
                           policy_delay=args.policy_delay, gradient_steps=args.gradient_steps,
                           batch_size=args.batch_size, buffer_size=args.buffer_size, tau=args.tau,
                           action_noise=args.action_noise, critic_width=widths, xte_weight=args.xte_weight,
                           time_cost=args.time_cost, fail_penalty=args.fail_penalty,
                           validate_every=args.validate_every, validation_paths=args.validation_paths,
                           select=args.select, anchor_weight=args.anchor_weight, max_grade=args.max_grade,
                           xte_to=args.xte_to, wind_curriculum=args.wind_curriculum)
    check_model_outputs(args)
    if args.checkpoint_dir:
        check_directory_writable(Path(args.checkpoint_dir), f"--checkpoint-dir {args.checkpoint_dir}")

    def progress(row: dict[str, float]) -> None:
        if not args.no_progress:
            print(f"{row['t']}/{settings.timesteps} steps ({row['wall_s']:.0f} s): validation fitness "
                  f"{row['fitness']:.3f}, mean XTE {row['xte_m']:.4f} m, path deviation {row['path_m']:.4f} m, "
                  f"time {row['time_ratio']:.3f} x minimum, legs reached {100 * row['completed']:.0f} %", flush=True)

    result = td3(settings, args.output, command=command_line(args), checkpoint_dir=args.checkpoint_dir,
                 progress=progress)
    print(f"trained {result.timesteps} steps in {result.wall_s:.1f} s; wrote the actor of step "
          f"{result.selected_timesteps} ({settings.select}) to {result.model_path}")
    export_if_asked(result.model_path, args.export)
    return 0


def _cmd_clone(args: argparse.Namespace) -> int:
    from supervisor.learning.clone import CloneSettings, clone

    settings = CloneSettings(teacher=args.teacher, slope_lookahead_m=args.slope_lookahead,
                             slope_max_grade=args.slope_max_grade, pass_through=args.pass_through,
                             corner_lead=args.corner_lead, corner_distance_m=args.corner_distance,
                             cross_track_gain=args.cross_track_gain, cross_track_limit_m=args.cross_track_limit,
                             cross_track_damping_s=args.cross_track_damping, corner_brake=args.corner_brake,
                             corner_brake_distance_m=args.corner_brake_distance,
                             corner_brake_lean=args.corner_brake_lean,
                             policy_vertical=args.policy_vertical, net_width=args.width,
                             rounds=args.rounds,
                             paths_per_round=args.paths, epochs=args.epochs, learning_rate=args.learning_rate,
                             batch_size=args.batch_size, max_grade=args.max_grade, seed=args.seed, wind=args.wind,
                             bounding_box_m=args.box, scaling_factor=args.scaling_factor, steps_u=args.steps_u,
                             params=autopilot_params(args), airframe=args.airframe)
    check_model_outputs(args)

    def progress(row: dict) -> None:
        if not args.no_progress:
            print(f"round {row['round'] + 1}/{settings.rounds} ({row['wall_s']:.0f} s): flew the {row['flown']}, "
                  f"path deviation {row['flown_path_deviation_m']:.3f} m, {row['flown_incomplete']:.0f} of "
                  f"{settings.paths_per_round} incomplete; {row['samples']:.0f} labelled "
                  f"observations, fitted to {row['fit_mse']:.2e} mean squared action error", flush=True)

    result = clone(settings, args.output, command=command_line(args), progress=progress)
    print(f"cloned in {len(result.rounds)} rounds, {result.wall_s:.1f} s; saved {result.model_path}")
    export_if_asked(result.model_path, args.export)
    return 0


def add_clone(subparsers: argparse._SubParsersAction) -> None:
    """Add `clone` (behaviour cloning with DAgger)."""
    p = subparsers.add_parser(
        "clone", help="teach a contract v2 actor a v1 policy plus what the leg's line tells (behaviour cloning)",
        description="DAgger: a contract v2 actor (started as --teacher widened) is fitted to the teacher's actions "
        "on the observations it and then the student fly, on the flight task's paths with sloped legs. The "
        "teacher is a v1 policy's horizontal action plus what only the leg's line and the next leg tell: a "
        "vertical feed-forward that holds the setpoint at the line's height --slope-lookahead beyond the vehicle, "
        "a lead along the leg where the next one goes straight on, a lead into the next leg before a turn, and a "
        "shift back across the line. Writes an SB3 .zip like `train` (export it the same way). Defaults are the "
        "shipped td3_v2's.")
    d = "(default %(default)s)"
    p.add_argument("--teacher", default="supervisor/policies/td3.npz", metavar="NPZ",
                   help="the v1 policy taught (and the student's start, widened) " + d)
    p.add_argument("--slope-lookahead", type=float, default=1.0, metavar="M", help="the feed-forward's lookahead "
                   "along the leg, m " + d)
    p.add_argument("--slope-max-grade", type=float, default=0.2, metavar="G",
                   help="no feed-forward on legs steeper than this rise over run (climbs to a waypoint's height, "
                   "such as the approach) " + d)
    p.add_argument("--pass-through", type=float, default=0.7, metavar="K",
                   help="the teacher leads the setpoint K action units along the leg where the next leg goes "
                   "straight on (a long line split into legs), nothing at a turn " + d)
    p.add_argument("--corner-lead", type=float, default=0.5, metavar="K",
                   help="before a turn the teacher leads the setpoint up to K action units along the next leg, "
                   "ramped in over the last --corner-distance " + d)
    p.add_argument("--corner-distance", type=float, default=1.25, metavar="M",
                   help="where the corner lead begins, m before the leg's end " + d)
    p.add_argument("--cross-track-gain", type=float, default=4.5, metavar="K",
                   help="the teacher also shifts the setpoint back across the leg's line by K times the "
                   "vehicle's horizontal offset from it near the line (m per m) " + d)
    p.add_argument("--cross-track-limit", type=float, default=0.5, metavar="M",
                   help="the largest such shift, m: K e / (1 + K |e| / M) for an offset e (inf: linear) " + d)
    p.add_argument("--cross-track-damping", type=float, default=0.5, metavar="S",
                   help="the offset fed back is e = c + S dc/dt, the offset c from the line plus S times the "
                   "vehicle's velocity across it (s) " + d)
    p.add_argument("--corner-brake", type=float, default=0.0, metavar="K",
                   help="in strong wind the teacher pulls the setpoint back along the leg by up to K action units "
                   "before a turn, in a hump over the last --corner-brake-distance (zero at the waypoint); off by "
                   "default: its student did not learn it (the results notes) " + d)
    p.add_argument("--corner-brake-distance", type=float, default=4.0, metavar="M",
                   help="where the brake begins, m before the leg's end " + d)
    p.add_argument("--corner-brake-lean", type=float, default=0.8, metavar="F",
                   help="the brake comes in above a lean of F of ANGLE_MAX (tangents; the steady lean is the "
                   "wind's), fully at ANGLE_MAX " + d)
    p.add_argument("--policy-vertical", action="store_true",
                   help="keep the teacher policy's own vertical action under the feed-forward (by default the "
                   "teacher's vertical is the feed-forward alone)")
    p.add_argument("--width", type=int, default=128, metavar="N",
                   help="the student's hidden units per layer; a teacher policy narrower than this is broadened "
                   "(its own units kept, the new ones feeding nothing at the start) " + d)
    p.add_argument("--rounds", type=int, default=8, help="DAgger rounds (the first flies the teacher) " + d)
    p.add_argument("--paths", type=int, default=256, help="random flights per round " + d)
    p.add_argument("--epochs", type=int, default=40, help="passes over the labelled observations per round " + d)
    p.add_argument("--learning-rate", type=float, default=1e-3, help="Adam step " + d)
    p.add_argument("--batch-size", type=int, default=1024, help=d)
    p.add_argument("--max-grade", type=float, default=0.1, help="the legs climb or descend by a grade (rise over "
                   "run) uniform in +-this " + d)
    p.add_argument("--seed", type=int, default=0, help=d)
    p.add_argument("--wind", default="0-20@0-360", help="wind spec per path " + d)
    add_contract_args(p)
    add_autopilot_args(p)
    add_model_output_args(p)
    p.set_defaults(func=guarded(_cmd_clone))


def add_evolve(subparsers: argparse._SubParsersAction) -> None:
    """Add `evolve` (OpenAI-ES)."""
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
    p.add_argument("--init", default="ppo", metavar="ppo|NPZ", help="initial actor: PPO's for this seed, or a "
                   "policy file (a v1 one starts a --contract-version 2 run widened) " + d)
    p.add_argument("--seed", type=int, default=0, help=d)
    p.add_argument("--wind", default="0-7@0-360", help="wind spec per path " + d)
    add_contract_args(p)
    add_contract_version_arg(p)
    p.add_argument("--max-turn", type=float, default=150.0, help="largest turn between legs, deg " + d)
    p.add_argument("--xte-weight", type=float, default=100.0, help="fitness per metre of mean XTE " + d)
    p.add_argument("--time-weight", type=float, default=20.0, help="fitness per unit of time / kinematic min " + d)
    add_autopilot_args(p)
    add_model_output_args(p)
    p.set_defaults(func=guarded(_cmd_evolve))


def add_td3(subparsers: argparse._SubParsersAction) -> None:
    """Add `td3`."""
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
                   help="initial actor: the shipped evolved policy, zero (PID-only) or a policy file; a v1 policy "
                   "starts a --contract-version 2 run widened (zero weights on the new inputs) " + d)
    p.add_argument("--n-envs", type=int, default=32, help="legs flown in parallel " + d)
    p.add_argument("--task", choices=["legs", "flight"], default="legs",
                   help="legs: 5-12 m legs, one wind per episode, the nominal vehicle; flight (issue 19): legs of 2 m "
                   "to a box, turns to 180 deg, winds 0-20 N with gusts and a change mid-episode, the vehicle's mass, "
                   "motor lag and PSC_POSXY_P/PSC_VELXY_P redrawn every --randomise-every steps " + d)
    p.add_argument("--wind", default=None, help="wind spec per episode (default 0-7@0-360; --task flight 0-20@0-360)")
    add_contract_args(p)
    add_contract_version_arg(p)
    p.add_argument("--chain-legs", type=int, default=10, help="legs per episode " + d)
    p.add_argument("--max-turn", type=float, default=None, help="largest turn between legs, deg (default 150; "
                   "--task flight 180)")
    p.add_argument("--randomise-every", type=int, default=4096, help="--task flight: transitions of a vehicle group "
                   "between two of its randomised vehicles " + d)
    p.add_argument("--vehicle-groups", type=int, default=4, help="--task flight: batches of envs, each flying its "
                   "own randomised vehicle " + d)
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
    p.add_argument("--anchor-weight", type=float, default=0.0, help="penalty on the actor's distance from its "
                   "initial actor, per mean |Q| (TD3+BC's form; 0 = off) " + d)
    p.add_argument("--max-grade", type=float, default=0.0, help="--task flight: legs climb or descend by a grade "
                   "(rise over run) uniform in +-this (0: flat) " + d)
    p.add_argument("--xte-to", choices=["line", "path"], default="line", help="the reward's and the validation's "
                   "error: distance to the leg's line (the paper's XTE) or to the planned path " + d)
    p.add_argument("--wind-curriculum", type=float, default=0.0, metavar="FRACTION",
                   help="scale every drawn mean wind from 0.3 of itself to all of it over this fraction of the run "
                   "(0 = off) " + d)
    p.add_argument("--select", choices=["final", "best"], default="final",
                   help="write the final actor or the best validated one " + d)
    p.add_argument("--checkpoint-dir", metavar="DIR", help="also save every validated actor here as .npz")
    add_autopilot_args(p)
    add_model_output_args(p)
    p.set_defaults(func=guarded(_cmd_td3))
