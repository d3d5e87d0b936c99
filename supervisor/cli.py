"""Command line of `supervisor`: the companion-computer daemon, its control CLI and the research tools.

    supervisor run [--config FILE] [--no-policy]      the daemon (systemd runs this)
    supervisor status|fly|abort|land [--json]          talk to a running daemon over its control socket
    supervisor plot LOG -o flight.png                  draw a flight log
    supervisor train|evolve|td3|clone|tune|export|evaluate ... research tools (supervisor.learning; need torch)

Each handler imports what it needs when it runs, and the research commands are stubs until one runs, so
`supervisor status` stays light and `supervisor run` never imports supervisor.learning, torch,
stable-baselines3, gymnasium, numba, matplotlib or sim_bridge.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from mission.cliargs import positive

DEFAULT_CONFIG = "/etc/rl-supervisor/config.yaml"


def _load_config(args: argparse.Namespace) -> Any:
    from supervisor.config import load

    cfg = load(args.config)
    if getattr(args, "connect", None):
        cfg.link["url"] = args.connect
    if getattr(args, "socket", None):
        cfg.control["socket"] = args.socket
    if getattr(args, "policy", None):
        cfg.policy["path"] = args.policy
    if getattr(args, "flight_dir", None):
        cfg.log["flight_dir"] = args.flight_dir
    if getattr(args, "takeoff", False):
        cfg.flight["takeoff"] = True
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from supervisor.config import ConfigError
    from supervisor.daemon import run
    from supervisor.link import LinkError, parse_url

    try:
        cfg = _load_config(args)
    except ConfigError as exc:
        print(f"supervisor: {exc}", file=sys.stderr)
        return 2
    try:
        parse_url(cfg.link["url"])
    except LinkError as exc:  # named like every other configuration error: where the URL came from, and the field
        where = "--connect" if getattr(args, "connect", None) else f"{cfg.source}: link.url"
        print(f"supervisor: {where}: {exc}", file=sys.stderr)
        return 2
    try:
        return run(cfg, no_policy=args.no_policy)
    except OSError as exc:
        print(f"supervisor: {exc}", file=sys.stderr)
        return 2


def _client_config(args: argparse.Namespace) -> Any:
    """The configuration a control command reads (the socket, fly's deadlines): ``--config``, or the schema's
    defaults when the default file is not there (a daemon started with ``--socket`` and no system config)."""
    from supervisor.config import ConfigError, load, validate

    try:
        return load(args.config)
    except ConfigError as exc:
        if args.config == DEFAULT_CONFIG and ("no such configuration file" in str(exc) or "cannot read" in str(exc)):
            return validate({}, "<defaults>")
        raise


def _format_status(st: dict[str, Any]) -> str:
    from supervisor.report_format import aligned

    link_age = "never" if st.get("link_age_s") is None else f"{st['link_age_s']:.1f} s"
    rows = [("state", st["state"]), ("leg", f"{st['leg']}/{st['legs']}"),
            ("mode", f"{st['mode']}{' (armed)' if st.get('armed') else ''}"), ("link age", link_age),
            ("policy", str(st.get("policy"))), ("last error", st.get("last_error") or "-"),
            ("last flight", st.get("last_outcome") or "-")]
    if st.get("orphan_guided"):  # a flight nobody commands: the operator must know before anything else
        rows.insert(0, ("WARNING", "the vehicle is armed in GUIDED and not commanded: `supervisor abort` stops it"))
    if st.get("flight_log"):
        rows.append(("flight log", st["flight_log"]))
    link = st.get("link") or {}
    if link:
        rows.append(("link", f"{link.get('url')}: {link.get('rx_messages')} msgs in, {link.get('rx_bad')} bad, "
                             f"{link.get('rx_rejected_unsigned')} unsigned refused, "
                             f"{link.get('reconnects')} reconnects"))
        if link.get("peer") or link.get("rx_foreign"):
            rows.append(("link peer", f"{link.get('peer') or 'not pinned yet'}: "
                                      f"{link.get('rx_foreign') or 0} datagrams from other addresses dropped"))
    for refusal in (link.get("streams_refused") or {}).values():  # a rate the autopilot refused, asked again
        rows.append(("rate refused", refusal))
    return aligned(rows)


#: executor states a flight is in once preflight and take-off are over (status "state")
FLYING_STATES = ("flying", "ending")
FLY_POLL_S = 0.2
#: on top of flight.preflight_timeout_s + flight.takeoff_timeout_s: arming, mode changes, the first leg's plan
FLY_MARGIN_S = 10.0


def _wait_for_takeoff(path: str, flights_before: int, timeout_s: float) -> tuple[bool, str]:
    """Poll ``status`` until the flight ``fly`` started is past preflight and take-off (True, what it does now)
    or over (False, why; True if it already completed), or ``timeout_s`` passes (False)."""
    import time

    from supervisor.control import request

    deadline = time.monotonic() + timeout_s
    st: dict[str, Any] = {}
    while True:
        reply = request(path, "status")
        st = reply.get("status") or {}
        # "flights" counts the flights begun: until it moves, the state shown is still the last flight's
        if st.get("flights", 0) > flights_before:
            if st.get("state") in FLYING_STATES:
                return True, f"flying: leg {st.get('leg')}/{st.get('legs')}, policy {st.get('policy')}"
            if st.get("state") == "idle":
                outcome, error = st.get("last_outcome") or "failed", st.get("last_error") or ""
                if outcome == "completed":
                    return True, "flight completed"
                said = "refused" if outcome == "preflight_failed" else f"ended ({outcome})"
                return False, f"flight {said}" + (f": {error}" if error else "")
        if time.monotonic() >= deadline:
            return False, (f"not flying after {timeout_s:g} s (state {st.get('state')}); the flight goes on: "
                           "`supervisor status` shows it, `supervisor abort` stops it")
        time.sleep(FLY_POLL_S)


def cmd_control(args: argparse.Namespace) -> int:
    from supervisor.config import ConfigError
    from supervisor.control import ControlError, request

    wait = args.command == "fly" and not args.no_wait
    try:
        cfg = None if args.socket and not wait else _client_config(args)
        path = args.socket or str(cfg.control["socket"])
        fields: dict[str, Any] = {}
        if args.command == "fly" and args.no_policy:
            fields["no_policy"] = True
        flights_before = request(path, "status").get("status", {}).get("flights", 0) if wait else 0
        reply = request(path, args.command, **fields)
        if wait and reply.get("ok"):
            if not args.json:
                print(reply.get("message", "ok"), flush=True)
            timeout_s = args.timeout if args.timeout is not None else (
                cfg.flight["preflight_timeout_s"] + cfg.flight["takeoff_timeout_s"] + FLY_MARGIN_S)
            try:
                flying, what = _wait_for_takeoff(path, flights_before, timeout_s)
            except KeyboardInterrupt:  # only the waiting stops: the flight is the daemon's
                print("supervisor fly: stopped waiting; the flight goes on (`supervisor status` shows it, "
                      "`supervisor abort` stops it)", file=sys.stderr)
                return 130
            if args.json:
                print(json.dumps({**reply, "ok": flying, "flying" if flying else "error": what}, indent=2,
                                 sort_keys=True))
            elif flying:
                print(what)
            if not flying:
                print(f"supervisor fly: {what}", file=sys.stderr)
                return 1
            return 0
    except (ControlError, ConfigError) as exc:
        print(f"supervisor {args.command}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(reply, indent=2, sort_keys=True))
    elif not reply.get("ok"):
        pass
    elif args.command == "status":
        print(_format_status(reply["status"]))
    else:
        print(reply.get("message", "ok"))
    if not reply.get("ok"):
        print(f"supervisor {args.command}: {reply.get('error', 'failed')}", file=sys.stderr)
        return 1
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from supervisor.plot import describe_lines, plot_flight

    try:
        summary = plot_flight(args.log, args.output, mission=args.mission, wind=args.wind)
    except (OSError, ValueError) as exc:
        print(f"supervisor plot: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}\n{describe_lines(summary)}")
    return 0


# the research tools, registered lazily: `supervisor run` (and status, fly, plot …) never imports supervisor.learning
RESEARCH_COMMANDS = {
    "train": "train a supervisory policy with PPO on the batched simulator",
    "evolve": "train a policy by evolution strategies on random multi-leg paths (deterministic)",
    "td3": "train the deterministic actor with TD3 (off-policy) on chained random legs",
    "clone": "teach a contract v2 actor a v1 policy plus what the leg's line tells (behaviour cloning)",
    "tune": "Optuna search over PPO settings, scaling factor, steps_u and gains",
    "export": "export a trained .zip to the numpy .npz policy the daemon flies",
    "evaluate": "the paper's experiments: RL beside PID-only on identical seeds",
}


def _run_research(argv: list[str]) -> int:
    """`supervisor train|evolve|td3|clone|tune|export|evaluate ...`: parsed by supervisor.learning.cli, imported now."""
    try:
        from supervisor.learning.cli import register
    except ImportError as exc:
        print(f"supervisor {argv[0]}: the research tools are unavailable ({exc}); install them with "
              "pip install 'rl-supervisor[train]'", file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog="supervisor", description="the research tools")
    register(parser.add_subparsers(dest="command", metavar="COMMAND"))
    args = parser.parse_args(argv)
    args.argv = list(argv)  # the command as typed, stored in every model and policy file
    try:
        return int(args.func(args) or 0)
    except ModuleNotFoundError as exc:  # torch, SB3, gymnasium, optuna …: the [train] extra, not installed here
        if (exc.name or "").split(".")[0] in ("supervisor", "mission", "sim_bridge"):
            raise  # a module of ours missing is a bug, not an install choice
        print(f"supervisor {argv[0]}: needs {exc.name}, which this install leaves out: "
              "pip install 'rl-supervisor[train]'", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="supervisor", description="the companion-computer daemon and its tools")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="run the daemon (flies the autopilot's mission on `supervisor fly`)")
    run.add_argument("--config", default=DEFAULT_CONFIG, metavar="FILE",
                     help=f"YAML configuration (default {DEFAULT_CONFIG})")
    run.add_argument("--no-policy", action="store_true", help="fly the plain legs (PID-only baseline)")
    run.add_argument("--connect", metavar="URL",
                     help="override link.url, e.g. udpout:127.0.0.1:14550 or /dev/ttyAMA0:921600")
    run.add_argument("--policy", metavar="FILE", help="override policy.path")
    run.add_argument("--socket", metavar="PATH", help="override control.socket")
    run.add_argument("--flight-dir", metavar="DIR", help="override log.flight_dir")
    run.add_argument("--takeoff", action="store_true", help="set flight.takeoff: arm and take off when landed")
    run.set_defaults(func=cmd_run)

    helps = {"status": "state, leg i/n, link age, mode, last error",
             "fly": "fly the autopilot's mission: waits until preflight and take-off are over, exits 1 with the reason",
             "abort": "stop commanding now and ask for BRAKE (flight.abort_mode)",
             "land": "stop commanding and switch to LAND"}
    for name, text in helps.items():
        p = sub.add_parser(name, help=text)
        p.add_argument("--config", default=DEFAULT_CONFIG, metavar="FILE",
                       help=f"configuration that names the control socket (default {DEFAULT_CONFIG})")
        p.add_argument("--socket", metavar="PATH", help="control socket path (overrides the configuration)")
        p.add_argument("--json", action="store_true", help="print the daemon's reply as JSON")
        if name == "fly":
            p.add_argument("--no-policy", action="store_true", help="this flight without the policy")
            p.add_argument("--no-wait", action="store_true",
                           help="return once the daemon took the request, without waiting for preflight and take-off")
            p.add_argument("--timeout", type=positive, metavar="S",
                           help="give up waiting after S seconds (default: flight.preflight_timeout_s + "
                                f"flight.takeoff_timeout_s + {FLY_MARGIN_S:g} s)")
        p.set_defaults(func=cmd_control)

    plot = sub.add_parser("plot", help="plot a flight log: track vs legs, path deviation, setpoint offsets")
    plot.add_argument("log", help="a flight log (.jsonl) written by the daemon")
    plot.add_argument("-o", "--output", default="flight.png", metavar="PNG",
                      help="image file to write (default flight.png)")
    plot.add_argument("--mission", metavar="NAME", help="the mission's name for the title (the log has none)")
    plot.add_argument("--wind", metavar="TEXT",
                      help="the wind for the title, e.g. '5 N from 90°' (the daemon does not know it)")
    plot.set_defaults(func=cmd_plot)

    for name, text in RESEARCH_COMMANDS.items():
        # a stub: the research code (and its --help) is imported only when one of these runs (see main)
        stub = sub.add_parser(name, help=text, add_help=False)
        stub.set_defaults(func=lambda args: _run_research([args.command]))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] in RESEARCH_COMMANDS:
            return _run_research(argv)
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        # keep the interpreter's final flush of stdout from raising again at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
