"""Command line of `sim-bridge`: the bundled Tarot T-18 simulator speaking MAVLink like ArduPilot Copter.

    sim-bridge --listen tcp:127.0.0.1:5760 [--listen udpout:127.0.0.1:14550 ...] [--wind 5@90] [--gusts 0.5]
               [--speedup 10 | --lockstep] [--seed 1] [--params my.parm] [--airframe my.yaml] [--home LAT,LON,ALT]
               [--sysid 1] [--signing-key FILE]
    sim-bridge plot-step ...      (the simulator's step-response plot, see `sim-bridge plot-step --help`)

Prints ``sim-bridge ready <urls>`` on stderr once every socket is bound; exits 0 on SIGINT/SIGTERM, 2 on bad
arguments, 1 when a socket cannot be opened.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from mission.cliargs import join_negative_coordinates, lat_lon_alt, non_negative, positive, whole_number, wind

DEFAULT_LISTEN = "tcp:127.0.0.1:5760"


class _SimTimeFormatter(logging.Formatter):
    """``sim-bridge [t=  12.34 s] message``: every log line carries simulated time."""

    def __init__(self) -> None:
        super().__init__()
        self.sim = None

    def format(self, record: logging.LogRecord) -> str:
        t = f"[t={self.sim.time_s:8.2f} s] " if self.sim is not None else ""
        text = f"sim-bridge {t}{record.levelname.lower() + ': ' if record.levelno >= logging.WARNING else ''}" \
               f"{record.getMessage()}"
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-bridge",
        description="The bundled Tarot T-18 simulator speaking MAVLink 2 like ArduPilot Copter 4.6 (use it like "
                    "SITL). Also: `sim-bridge plot-step --help`.",
    )
    p.add_argument("--listen", action="append", metavar="URL",
                   help=f"endpoint as MAVProxy spells it: tcp:HOST:PORT (server, clients may reconnect), "
                        f"udpin:HOST:PORT (listen), udpout:HOST:PORT (send there); repeatable, all endpoints see "
                        f"the same vehicle (default {DEFAULT_LISTEN})")
    p.add_argument("--wind", type=wind, metavar="F@HEADING_DEG",
                   help="constant wind force in newtons coming FROM a heading in degrees clockwise from north, "
                        "e.g. 5@90 (sets SIM_WIND_FORCE and SIM_WIND_DIR)")
    p.add_argument("--gusts", type=non_negative, metavar="RMS_N",
                   help="Dryden gusts on top of the wind, rms force in newtons (sets SIM_WIND_TURB)")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument("--speedup", type=positive, default=1.0, metavar="X",
                        help="simulated time runs X times wall time (default 1)")
    timing.add_argument("--lockstep", action="store_true",
                        help="simulated time advances only on COMMAND_LONG MAV_CMD_USER_1 (31010), "
                             "param1 = seconds to simulate")
    p.add_argument("--seed", type=whole_number(ge=0, why="the gust generator's seed"), default=0, metavar="N",
                   help="seed of the gust generator, >= 0 (default 0)")
    p.add_argument("--params", metavar="FILE.parm",
                   help="ArduPilot .parm file (NAME,VALUE lines) applied at start: gains, limits, SIM_WIND_*, ...")
    p.add_argument("--airframe", metavar="FILE.yaml",
                   help="airframe file (mass, inertia, rotors, drag; see sim_bridge/airframes/) (default: the "
                        "Tarot T-18); pair it with the autopilot's own --params")
    p.add_argument("--home", type=lat_lon_alt, metavar="LAT,LON,ALT",
                   help="start location in degrees and metres AMSL, negative values allowed as they are "
                        "(default ArduPilot SITL's -35.363262,149.165237,584)")
    p.add_argument("--sysid", type=int, default=None, metavar="N", help="MAVLink system id (default 1)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits, file mode 0600): every link signs "
                        "what it sends and refuses unsigned or wrongly signed messages except RADIO_STATUS and "
                        "RADIO, as ArduPilot with a signing key")
    p.add_argument("-v", "--verbose", action="store_true", help="also log debug lines (every STATUSTEXT)")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        import numba  # noqa: F401  (the compiled kernels; checked before anything imports them)
    except ImportError:
        from sim_bridge import NEEDS_NUMBA

        print(f"sim-bridge: {NEEDS_NUMBA}", file=sys.stderr)
        return 2
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] == "plot-step":
        from sim_bridge.plots import plot_step_main

        return int(plot_step_main(args_list[1:]) or 0)
    args = build_parser().parse_args(join_negative_coordinates(args_list, "--home"))

    # a stop request during start-up (imports, kernel compilation) must still end with exit code 0
    early_stop: list[int] = []

    def stop_early(signum: int, _frame: object) -> None:
        early_stop.append(signum)

    signal.signal(signal.SIGTERM, stop_early)
    signal.signal(signal.SIGINT, stop_early)

    from sim_bridge import params as core_params
    from sim_bridge.core import BatchSim
    from sim_bridge.endpoint.geo import GeoOrigin
    from sim_bridge.endpoint.params import ParamError
    from sim_bridge.endpoint.server import DEFAULT_HOME, Server

    formatter = _SimTimeFormatter()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(formatter)
    logger = logging.getLogger("sim_bridge")
    logger.handlers[:] = [handler]
    logger.setLevel(logging.DEBUG if args.verbose else logging.INFO)
    logger.propagate = False

    overrides: dict[str, float] = {}
    if args.params:
        try:
            overrides.update(core_params.parse_parm(open(args.params).read(), args.params))
        except (OSError, ValueError) as exc:
            print(f"sim-bridge: cannot read --params {args.params}: {exc}", file=sys.stderr)
            return 2
    if args.wind is not None:
        overrides["SIM_WIND_FORCE"], overrides["SIM_WIND_DIR"] = args.wind
    if args.gusts is not None:
        overrides["SIM_WIND_TURB"] = args.gusts
    if args.sysid is not None:
        overrides["SYSID_THISMAV"] = float(args.sysid)
    home = GeoOrigin.from_degrees(*args.home) if args.home else DEFAULT_HOME
    signing_key = None
    if args.signing_key:
        from mission.signing import SigningKeyError, read_signing_key

        try:
            signing_key = read_signing_key(args.signing_key)
        except SigningKeyError as exc:
            print(f"sim-bridge: --signing-key: {exc}", file=sys.stderr)
            return 2

    try:
        sim = BatchSim(1, seed=args.seed, airframe=args.airframe)
    except ValueError as exc:  # names the airframe file and the field
        print(f"sim-bridge: --airframe: {exc}", file=sys.stderr)
        return 2
    formatter.sim = sim
    if args.airframe:
        logger.info("airframe %s (%s)", sim.airframe["name"], args.airframe)
    try:
        server = Server(sim, args.listen or [DEFAULT_LISTEN], speedup=args.speedup, lockstep=args.lockstep,
                        home=home, param_overrides=overrides, signing_key=signing_key)
    except ParamError as exc:
        reason = str(exc).removeprefix("bad parameters: ")  # the table's own prefix: said once here
        print(f"sim-bridge: bad parameters{' in ' + args.params if args.params else ''}: {reason}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"sim-bridge: {exc}", file=sys.stderr)
        return 2
    from sim_bridge.airframe import hover_throttle

    hover, set_hover = hover_throttle(sim.airframe), sim.params["MOT_THST_HOVER"]
    if abs(set_hover - hover) > 0.1 * hover:  # ArduPilot would learn it; this autopilot trims with its integrator
        logger.warning("MOT_THST_HOVER %.3f but %s hovers at %.3f: give the airframe's own --params",
                       set_hover, sim.airframe["name"], hover)
    try:
        urls = server.open()
    except ValueError as exc:
        print(f"sim-bridge: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sim-bridge: {exc.strerror or exc}", file=sys.stderr)
        return 1
    try:
        server.install_signal_handlers()
        if signing_key is not None:
            logger.info("MAVLink 2 signing on: unsigned messages other than RADIO_STATUS and RADIO are refused")
        print(f"sim-bridge ready {' '.join(urls)}", file=sys.stderr, flush=True)
        if early_stop:
            logger.info("received %s during start-up: stopping", signal.Signals(early_stop[0]).name)
        else:
            server.run()
    finally:
        server.close()
    logger.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
