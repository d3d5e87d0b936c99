"""`supervisor export` and `supervisor evaluate`: a trained .zip into the numpy policy the daemon flies, and
policies beside PID-only and the references on the paper's scenarios, written as the results page."""

from __future__ import annotations

import argparse
from pathlib import Path

from supervisor.learning.cli.common import (
    add_autopilot_args,
    autopilot_params,
    check_directory_writable,
    check_writable,
    command_line,
    guarded,
)
from supervisor.learning.reference import REFERENCES  # numpy only: cheap at CLI start-up


def _cmd_export(args: argparse.Namespace) -> int:
    from supervisor.learning.export import export

    check_writable(args.output, "-o", ".npz")
    policy, err = export(args.model, args.output)
    print(f"exported {args.output}: {len(policy.weights)} layers, contract box {policy.contract.bounding_box_m} m, "
          f"scaling {policy.contract.scaling_factor}, steps_u {policy.contract.steps_u}; "
          f"numpy vs SB3 (float64) max difference {err:.2e}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from sim_bridge.airframe import load_airframe
    from supervisor.learning import evaluate as ev
    from supervisor.learning.wind import WindSpec
    from supervisor.policy import Contract

    if args.airframe:
        load_airframe(args.airframe)  # a bad file is refused before anything is flown
    # the vehicle's own autopilot parameters, when given, replace those each policy was trained with
    gains = autopilot_params(args) if (args.params_file or args.param) else None
    controllers = [ev.controller_from_policy(p) for p in args.policy or []]
    if gains is not None:
        controllers = [replace(c, params={**c.params, **gains}) for c in controllers]
    if args.baseline == "pid":
        if controllers:
            base = ev.pid_controller(controllers[0].contract, controllers[0].params)
        else:
            base = ev.pid_controller(Contract(), gains or {})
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
        params = controllers[0].params if controllers else gains or {}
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
    check_writable(args.output, "-o")
    for policy in args.policy or []:  # `--policy p.npz -o p.npz` replaced the policy by the report
        if Path(policy).exists() and Path(args.output).exists() and Path(policy).samefile(args.output):
            raise ValueError(f"-o {args.output}: is the policy file --policy {policy}; the report would replace it")
    if args.figures:
        check_directory_writable(Path(args.figures), f"--figures {args.figures}")
    elif not args.no_figures:
        check_directory_writable(Path(args.output).parent / "figures", f"-o {args.output} (its figures/ beside it)")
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
        result = ev.evaluate(controllers, conds, seed=args.seed, progress=lambda s: print(s, flush=True),
                             airframe=args.airframe)
    except ev.EvaluationInterrupted as exc:
        # keep the scenarios flown, beside (never over) the requested report, without figures (they would
        # replace the full report's)
        if exc.partial is None:
            raise KeyboardInterrupt("before any scenario was flown by every controller; nothing written") from None
        from mission.atomicfile import write_text_atomic

        partial = out.with_name(out.stem + "_interrupted" + out.suffix)
        flown = sorted({c.scenario for c in exc.partial.conditions}, key=ev.SCENARIOS.index)
        write_text_atomic(partial, ev.markdown_report(exc.partial, command_line(args), {}).replace(
            "\n", f"\n\n**Interrupted**: only the scenarios {', '.join(flown)} were flown.\n", 1))
        raise KeyboardInterrupt(f"after the scenarios {', '.join(flown)}; their report is {partial}") from None
    figures = {}
    if not args.no_figures:
        fig_dir = Path(args.figures) if args.figures else out.parent / "figures"
        import os

        figures = ev.write_figures(result, fig_dir, os.path.relpath(fig_dir, out.parent))
    text = ev.markdown_report(result, command_line(args), figures)
    if notes:
        text += "\n" + notes
    from mission.atomicfile import write_text_atomic

    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, text)  # an interrupted or failed write keeps the previous report whole
    print("\n".join(ev.headline(result)))
    print(f"wrote {out} ({result.wall_s:.1f} s)")
    return 0


def add_export(subparsers: argparse._SubParsersAction) -> None:
    """Add `export`."""
    p = subparsers.add_parser("export", help="export a trained .zip to the numpy .npz policy the daemon flies")
    p.add_argument("model", help="SB3 model .zip written by `supervisor train`")
    p.add_argument("-o", "--output", required=True, help="policy file (.npz)")
    p.set_defaults(func=guarded(_cmd_export))


def add_evaluate(subparsers: argparse._SubParsersAction) -> None:
    """Add `evaluate`."""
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
    add_autopilot_args(p)
    p.set_defaults(func=guarded(_cmd_evaluate))
