"""`supervisor export` and `supervisor evaluate`: a trained .zip into the numpy policy the daemon flies, and
policies beside PID-only and the references on the paper's scenarios, written as the results page."""

from __future__ import annotations

import argparse
import math
import sys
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

# supervisor.learning.evaluate.SCENARIOS, spelt out here so that --help does not import the simulator
SCENARIO_NAMES = ("single", "square", "sweep", "langley", "rotated", "random", "tilt", "mismatch", "mission")


def _cmd_export(args: argparse.Namespace) -> int:
    from supervisor.learning.export import export

    check_writable(args.output, "-o", ".npz")
    policy, err = export(args.model, args.output)
    print(f"exported {args.output}: {len(policy.weights)} layers, contract box {policy.contract.bounding_box_m} m, "
          f"scaling {policy.contract.scaling_factor}, steps_u {policy.contract.steps_u}; "
          f"numpy vs SB3 (float64) max difference {err:.2e}")
    return 0


class FlagError(ValueError):
    """A flag's value or combination is wrong: one line, exit 2 (as argparse's own refusals)."""


def parse_wind(text: str, flag: str = "--wind") -> tuple[float, float]:
    """'F@DEG' -> (force_n, from_heading_deg): a steady force of F newtons coming from DEG deg (clockwise from
    north, where the wind comes FROM, as SIM_WIND_DIR)."""
    from mission.cliargs import parse_force_from_heading

    try:
        return parse_force_from_heading(text)
    except ValueError as exc:
        raise FlagError(f"{flag} {text!r}: {exc}") from None


def parse_wind_change(text: str) -> tuple[float, float, float]:
    """'T:F@DEG' -> (time_s, force_n, from_heading_deg): the wind becomes F@DEG T s after the run began."""
    when, sep, wind = text.partition(":")
    try:
        t = float(when)
    except ValueError:
        t = float("nan")
    if not sep or not (math.isfinite(t) and t >= 0):
        raise FlagError(f"--wind-change {text!r}: expected T:F@DEG, a time >= 0 s then a wind (e.g. 20:5@90)")
    return (t, *parse_wind(wind, f"--wind-change {text!r}: the wind"))


def parse_gusts(text: str) -> float:
    try:
        g = float(text)
    except ValueError:
        g = float("nan")
    if not (math.isfinite(g) and g >= 0):
        raise FlagError(f"--gusts {text!r}: expected an rms gust force >= 0 N")
    return g


def _cmd_evaluate(args: argparse.Namespace) -> int:
    try:
        return _evaluate(args)
    except FlagError as exc:
        print(f"supervisor evaluate: {exc}", file=sys.stderr)
        return 2


def _mission_spec(args: argparse.Namespace) -> object:
    """The user's mission and winds from --mission/--wind/--gusts/--wind-change, or None; refuses flags that
    would do nothing."""
    from supervisor.learning.evaluate.scenarios import UserMission

    winds = [parse_wind(w) for w in args.wind or []]
    gusts = parse_gusts(args.gusts) if args.gusts is not None else 0.0
    changes = tuple(sorted(parse_wind_change(c) for c in args.wind_change or []))
    if args.mission_starts < 1:
        raise FlagError(f"--mission-starts {args.mission_starts}: expected >= 1")
    if args.mission is None:
        if args.gusts is not None or changes:
            raise FlagError("--gusts and --wind-change apply to --mission FILE: give the mission")
        if len(winds) > 1:
            raise FlagError("several --wind need --mission FILE (without it --wind is the single legs' one wind)")
        return None
    path = Path(args.mission)
    if not path.is_file():
        raise FlagError(f"--mission {args.mission}: no such file")
    from mission.formats import load_mission

    try:
        load_mission(path)
    except Exception as exc:  # the loader's own one-line reason (a MissionError, YAML error, ...)
        raise FlagError(f"--mission {args.mission}: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
    return UserMission(path, tuple(winds) or ((0.0, 0.0), (5.0, 90.0)), gusts, changes, args.mission_starts)


def _evaluate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from sim_bridge.airframe import load_airframe
    from supervisor.learning import evaluate as ev
    from supervisor.policy import Contract

    if args.airframe:
        load_airframe(args.airframe)  # a bad file is refused before anything is flown
    # the vehicle's own autopilot parameters, when given, replace those each policy was trained with
    gains = autopilot_params(args) if (args.params_file or args.param) else None

    mission = _mission_spec(args)
    if args.scenario:
        scenarios = [s for s in args.scenario if s != "mission"]
        if "mission" in args.scenario and mission is None:
            raise FlagError("--scenario mission needs --mission FILE")
    else:
        scenarios = [] if mission is not None else list(ev.DEFAULT_SCENARIOS)  # a mission alone: just it
    for flag in ("random_paths", "tilt_starts", "mismatch_starts"):
        if getattr(args, flag) < 1:
            raise FlagError(f"--{flag.replace('_', '-')} {getattr(args, flag)}: expected >= 1")
    for m in args.line_lookahead or []:
        if not (math.isfinite(m) and m > 0):
            raise FlagError(f"--line-lookahead {m!r}: expected a lookahead > 0 m")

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
    box = controllers[0].contract.bounding_box_m if controllers else Contract().bounding_box_m
    params = controllers[0].params if controllers else gains or {}
    for name in args.reference or []:
        controllers.append(ev.reference_named(name, box, params, args.reference_scaling))
    for lookahead in args.line_lookahead or []:  # ref-line's time-deviation curve
        controllers.append(ev.reference_named("line", box, params, args.reference_scaling, lookahead))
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
    single_wind = parse_wind(args.wind[0]) if args.wind else None  # None: 5 N from 90 deg, weight-scaled
    from sim_bridge.params import default_params

    conds = ev.build_conditions(scenarios, controllers[0].contract.bounding_box_m, args.seed,
                                wind=single_wind, single_n=args.single_legs,
                                square_starts=args.square_starts, sweep_starts=args.sweep_starts,
                                rotated_starts=args.rotated_starts, random_paths=args.random_paths,
                                tilt_starts=args.tilt_starts, mismatch_starts=args.mismatch_starts,
                                angle_max_cdeg={**default_params(), **params}["ANGLE_MAX"], mission=mission,
                                airframe=args.airframe)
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
    text = ev.markdown_report(result, command_line(args), figures, _provenance(), notes, _vehicle(args.airframe))
    from mission.atomicfile import write_text_atomic

    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, text)  # an interrupted or failed write keeps the previous report whole
    print("\n".join(ev.equal_time_headline(result) + ev.goals(result)))
    print(f"wrote {out} ({result.wall_s:.1f} s)")
    return 0


def _vehicle(airframe: str | None) -> str:
    """The results page's paragraph on another airframe than the T-18: its weight and the scenarios' scaled winds."""
    if not airframe:
        return ""
    from sim_bridge.airframe import load_airframe
    from supervisor.learning.evaluate.scenarios import PATH_WIND_N, RANDOM_MAX_FORCE_N, weight_scale

    fields = load_airframe(airframe)
    scale = weight_scale(fields)
    return (f"**Vehicle**: `{airframe}` ({float(fields['mass_kg']):g} kg). The scenarios' wind forces are the "
            f"T-18's times its weight over the T-18's (x{scale:.3f}), so it is asked the same lean: "
            f"\"{PATH_WIND_N:g} N\" below is {PATH_WIND_N * scale:.3g} N, the random winds "
            f"0-{RANDOM_MAX_FORCE_N * scale:.3g} N.")


def _provenance() -> str:
    """Where and when: the machine (host, CPU, cores) and the UTC date, for the results page."""
    import datetime
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"on {cpu}, {os.cpu_count()} cores (Python {platform.python_version()}), {when}"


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
    p.add_argument("--line-lookahead", action="append", type=float, metavar="M",
                   help="also fly ref-line with this lookahead (repeatable, named ref-line@M): its time-deviation "
                   "curve, beside PID-only's speed sweep (--slow-baseline)")
    p.add_argument("--scenario", action="append", choices=list(SCENARIO_NAMES),
                   help="repeatable; default all but mission (with --mission FILE and no --scenario: only it)")
    p.add_argument("--mission", metavar="FILE", help="also judge on this mission file (YAML, QGC .plan or "
                   "waypoints), flown as the legs the daemon would plan, once per --wind (scenario 'mission')")
    p.add_argument("--wind", action="append", metavar="F@DEG",
                   help="a steady wind of F N from DEG deg (repeatable: one condition of --mission per wind; default "
                   "calm and 5@90); without --mission, the single legs' wind (default 5@90)")
    p.add_argument("--gusts", metavar="RMS_N", help="gusts on --mission's winds: rms force (N), the simulator's "
                   "Dryden-type turbulence")
    p.add_argument("--wind-change", action="append", metavar="T:F@DEG",
                   help="on --mission: the wind becomes F@DEG at T s into the flight (repeatable)")
    p.add_argument("--mission-starts", type=int, default=5, help="random starts per --mission wind "
                   "(default %(default)s)")
    p.add_argument("--random-paths", type=int, default=24,
                   help="random multi-leg paths in random gusty winds (held-out seeds); the results page flies 200 "
                   "(default %(default)s)")
    p.add_argument("--tilt-starts", type=int, default=3,
                   help="random starts per heading of the tilt-limit square (default %(default)s)")
    p.add_argument("--mismatch-starts", type=int, default=3,
                   help="random starts per heading of the model-mismatch square (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="(default %(default)s)")
    p.add_argument("--single-legs", type=int, default=30, help="(default %(default)s)")
    p.add_argument("--square-starts", type=int, default=10, help="random starts per heading (default %(default)s)")
    p.add_argument("--sweep-starts", type=int, default=5, help="random starts per sweep point (default %(default)s)")
    p.add_argument("--rotated-starts", type=int, default=5,
                   help="random starts per heading of the rotated square (default %(default)s)")
    p.add_argument("-o", "--output", default="docs/results.md", help="markdown report (default %(default)s)")
    p.add_argument("--figures", help="directory for PNGs (default: figures/ beside the report)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--notes", metavar="MD", help="markdown appended to the report as its appendix (the shipped "
                   "page: docs/results_appendix.md)")
    add_autopilot_args(p, "; the scenarios' winds (not --wind's) are flown times its weight over the "
                          "T-18's, the tilt limit's from its mass")
    p.set_defaults(func=guarded(_cmd_evaluate))
