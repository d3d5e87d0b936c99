"""Command line of `mission`: mission files, legs and MAVLink mission transfer. This room builds the parser and
runs a command (``cli_commands``), turning every failure into one line (``cli_report``).

Every subcommand exits 0 on success and 1 with one line ``mission: error: ...`` on stderr on failure
(2 for usage errors); ``--json`` prints one JSON object on stdout instead of text.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import NoReturn

from mission.cli_commands import cmd_clear, cmd_convert, cmd_download, cmd_plot, cmd_show, cmd_upload, cmd_validate
from mission.cli_report import EXIT_FAILED, EXIT_OK, CliError, run_notes
from mission.cliargs import join_negative_coordinates, mavlink_id, positive, whole_number
from mission.model import MissionError, Origin


def _origin_arg(text: str) -> Origin:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
        return Origin(lat, lon, alt)
    except (ValueError, MissionError) as exc:
        raise argparse.ArgumentTypeError(f"expected LAT_DEG,LON_DEG,ALT_AMSL_M, got {text!r} ({exc})") from None


def _box(text: str) -> float:
    from mission.model import MIN_BOUNDING_BOX_M

    value = positive(text)
    if value < MIN_BOUNDING_BOX_M:
        raise argparse.ArgumentTypeError(f"expected a box of at least {MIN_BOUNDING_BOX_M:g} m, got {text!r} "
                                         "(legs shorter than the capture radius are reached as they begin)")
    return value


def _add_link_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", required=True, metavar="URL",
                   help="vehicle connection as MAVProxy spells it: tcp:127.0.0.1:5760, udpin:127.0.0.1:14550, "
                        "udpout:127.0.0.1:14550, /dev/ttyACM0,115200")
    p.add_argument("--target-system", type=mavlink_id, default=None, metavar="ID",
                   help="the vehicle's system id (default: the first autopilot heard)")
    p.add_argument("--source-system", type=mavlink_id, default=255, metavar="ID", help="our system id (default 255)")
    p.add_argument("--source-component", type=mavlink_id, default=190, metavar="ID",
                   help="our component id (default 190)")
    p.add_argument("--heartbeat-timeout", type=positive, default=10.0, metavar="S",
                   help="seconds to wait for the vehicle's HEARTBEAT (default 10)")
    p.add_argument("--item-timeout", type=positive, default=1.5, metavar="S",
                   help="seconds to wait for each answer before sending again (default 1.5)")
    p.add_argument("--retries", type=whole_number(ge=0), default=5, metavar="N",
                   help="resends in a row without any answer before the vehicle counts as silent (default 5); more "
                        "while it still answers some of them, as on a lossy radio")
    p.add_argument("--deadline", type=positive, default=None, metavar="S",
                   help="overall limit for the transfer in seconds (default 60 + 1 per item); raise it for a bad "
                        "radio")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error under ``--json`` also prints ``{"ok": false, "error": ...}`` on stdout, so a
    script reading stdout gets its one JSON object for every failure (the usage and exit code 2 stay)."""

    json_errors = False

    def error(self, message: str) -> NoReturn:
        if self.json_errors:
            print(json.dumps({"ok": False, "error": f"{self.prog}: {message}"}))
        super().error(message)


def build_parser(json_errors: bool = False) -> argparse.ArgumentParser:
    """The `mission` parser. :param json_errors: usage errors are also printed as JSON on stdout (``--json``)"""
    parser_class = type("_JsonParser" if json_errors else "_TextParser", (_Parser,), {"json_errors": json_errors})
    parser = parser_class(
        prog="mission", description="Mission files (YAML, QGC .plan, .waypoints), bounding-box legs and MAVLink "
                                    "mission transfer to ArduPilot.")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout (for scripts)")
    # not required= here: argparse would then answer a bad option before the command ("mission --jsn show")
    # with "COMMAND is required" instead of naming it; main() asks for the command itself
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, help_text: str, func: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                       help="print one JSON object on stdout (for scripts)")
        p.set_defaults(func=func)
        return p

    fmt_help = "input format: yaml, plan or waypoints (default: from the extension)"
    p = add("validate", "check a mission file and plan its legs", cmd_validate)
    p.add_argument("file", help="mission file (.yaml, .plan, .waypoints)")
    p.add_argument("--format", choices=["yaml", "plan", "waypoints"], help=fmt_help)
    p.add_argument("--box", type=_box, help="bounding box in m, >= 1 (default: the mission's, 20)")

    p = add("show", "print the items and legs, lengths and the estimated flight time", cmd_show)
    p.add_argument("file", help="mission file")
    p.add_argument("--format", choices=["yaml", "plan", "waypoints"], help=fmt_help)
    p.add_argument("--box", type=_box, help="bounding box in m, >= 1 (default: the mission's, 20)")
    p.add_argument("--speed", type=positive, help="cruise speed in m/s for the estimate (default: the mission's)")

    p = add("convert", "convert between formats (writes atomically)", cmd_convert)
    p.add_argument("input", help="mission file to read")
    p.add_argument("output", help="file to write (.yaml or .waypoints)")
    p.add_argument("--format", choices=["yaml", "plan", "waypoints"], help=fmt_help)
    p.add_argument("--to", choices=["yaml", "waypoints"], help="output format (default: from the extension)")
    p.add_argument("--origin", type=_origin_arg, metavar="LAT,LON,ALT",
                   help="anchor a local mission at this home (deg, deg, m AMSL), e.g. for .waypoints")
    p.add_argument("--force-origin", action="store_true",
                   help="replace an existing, different origin with --origin (moves local items)")
    p.add_argument("--local", action="store_true", help="write positions as local north/east/alt about the origin")

    p = add("upload", "upload a mission to the vehicle", cmd_upload)
    p.add_argument("file", help="mission file")
    p.add_argument("--format", choices=["yaml", "plan", "waypoints"], help=fmt_help)
    p.add_argument("--origin", type=_origin_arg, metavar="LAT,LON,ALT",
                   help="anchor a local mission without origin here instead of the vehicle's home (the "
                        "file's own origin wins: a different --origin is refused without --force-origin)")
    p.add_argument("--force-origin", action="store_true",
                   help="anchor at --origin even though the file has a different origin")
    _add_link_options(p)

    p = add("download", "download the vehicle's mission to a file (written atomically)", cmd_download)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write (.yaml or .waypoints)")
    p.add_argument("--to", choices=["yaml", "waypoints"], help="output format (default: from the extension)")
    p.add_argument("--local", action="store_true", help="write positions as local north/east/alt about home")
    _add_link_options(p)

    p = add("clear", "delete the vehicle's mission", cmd_clear)
    _add_link_options(p)

    p = add("plot", "draw the top view and altitude profile with the legs marked (PNG)", cmd_plot)
    p.add_argument("file", help="mission file")
    p.add_argument("-o", "--output", required=True, metavar="PNG", help="image to write")
    p.add_argument("--format", choices=["yaml", "plan", "waypoints"], help=fmt_help)
    p.add_argument("--box", type=_box, help="bounding box in m, >= 1 (default: the mission's, 20)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    run_notes.clear()
    parser = build_parser(json_errors="--json" in argv)
    args = parser.parse_args(join_negative_coordinates(argv, "--origin"))
    if args.command is None:
        parser.error("the following arguments are required: COMMAND")
    from mission.link import LinkError
    from mission.transfer import MissionTransferError

    try:
        return args.func(args)
    except (CliError, MissionError, MissionTransferError, LinkError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except KeyboardInterrupt:
        message = "interrupted"
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        sys.stderr.close()
        return EXIT_OK
    except Exception as exc:  # a bug: still one line, with the type so it can be reported
        message = f"internal error ({type(exc).__name__}): {exc}"
    if getattr(args, "json", False):
        print(json.dumps({"ok": False, "error": message}))
    print(f"mission: error: {message}", file=sys.stderr)
    return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
