"""Command line of `mission`: mission files, legs and MAVLink mission transfer.

Every subcommand exits 0 on success and 1 with one line ``mission: error: ...`` on stderr on failure
(2 for usage errors); ``--json`` prints one JSON object on stdout instead of text.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from mission.cliargs import join_negative_coordinates, mavlink_id, positive, whole_number
from mission.model import Mission, MissionError, Origin

EXIT_OK = 0
EXIT_FAILED = 1


class CliError(Exception):
    """A failure to report in one line."""


# --- helpers -------------------------------------------------------------------------------------------------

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


def _load(path: str, fmt: str | None = None) -> Mission:
    from mission.formats import load_mission

    mission = load_mission(path, fmt)
    _print_notes(mission, path)
    return mission


def _print_notes(mission: Mission, where: str, from_file: bool = True) -> None:
    """What the operator must know about a mission besides its path, on stderr (stdout stays for results):
    the file's extras (a plan's geofence, rally points), the items the supervisor does not execute and, for a
    file, the values ArduCopter will not keep (a downloaded mission is what the vehicle kept)."""
    from mission.copter_storage import copter_losses
    from mission.mavlink_items import unexecuted_report

    reports = [r for r in (unexecuted_report(mission), copter_losses(mission) if from_file else None) if r]
    for note in (*mission.notes, *reports):
        _note(where, note)


#: The notes printed by this run, also given to a ``--json`` reader as "notes" (stderr is not parsed by scripts).
_notes: list[str] = []


def _note(where: str, text: str) -> None:
    _notes.append(f"{where}: {text}")
    print(f"mission: note: {where}: {text}", file=sys.stderr)


def _display_anchor(mission: Mission) -> Origin | None:
    """For a lat/lon mission without origin (relative heights need none): the first item's place, so legs can
    be shown; uploading it needs no anchor at all. Its altitude is unknown (0 here), so it serves only
    missions whose heights are all relative: see :func:`_amsl_without_origin`."""
    if mission.origin is not None or mission.has_local_items:
        return None
    first = next((item for item in mission.items if item.lat_deg is not None), None)
    return None if first is None else Origin(first.lat_deg, first.lon_deg, 0.0)


def _amsl_without_origin(mission: Mission) -> str | None:
    """Why the legs of this mission cannot be planned here, or None: an AMSL altitude becomes a height above
    home only with home's AMSL altitude, which a mission without origin does not have."""
    if mission.origin is not None:
        return None
    for index, item in enumerate(mission.items):
        if item.alt_m is not None and item.ned_m is None and item.alt_frame.value == "amsl":
            return (f"item {index} ({item.kind.value}): its altitude is AMSL and the mission has no origin, so its "
                    "height above home (and the legs) cannot be known; add an origin (home, with its AMSL "
                    "altitude) to the file, or give the item alt_frame: relative")
    return None


def _legs(mission: Mission, box_m: float | None = None) -> list:
    from mission.legs import mission_legs

    problem = _amsl_without_origin(mission)
    if problem:
        raise CliError(f"cannot plan legs: {problem}")
    return mission_legs(mission, box_m=box_m, frame_origin=_display_anchor(mission))


def _emit(args: argparse.Namespace, payload: dict[str, Any], text: str) -> None:
    if args.json:
        print(json.dumps({**payload, "notes": list(_notes)}, allow_nan=False))
    else:
        print(text)


def _item_row(index: int, seq: int, item: Any) -> dict[str, Any]:
    row: dict[str, Any] = {"index": index, "seq": seq, "type": item.kind.value}
    if item.command is not None:
        from mission.mavlink_vocab import command_name

        row.update(command=item.command, command_name=command_name(item.command), frame=item.frame,
                   params=list(item.params or ()))
    if item.ned_m is not None:
        row.update(north_m=item.ned_m[0], east_m=item.ned_m[1], alt_m=-item.ned_m[2], alt_frame="relative")
    else:
        if item.lat_deg is not None:
            row.update(lat_deg=item.lat_deg, lon_deg=item.lon_deg)
        if item.alt_m is not None:
            row.update(alt_m=item.alt_m, alt_frame=item.alt_frame.value)
    for name in ("hold_s", "acceptance_radius_m", "speed_mps", "turns", "loiter_radius_m"):
        value = getattr(item, name)
        if value:
            row[name] = value
    return row


def _leg_row(leg: Any) -> dict[str, Any]:
    return {"index": leg.index, "item_seq": leg.item_seq, "is_item_end": leg.is_item_end,
            "start_ned_m": [round(float(v), 4) for v in leg.start_ned_m],
            "target_ned_m": [round(float(v), 4) for v in leg.target_ned_m], "length_m": round(leg.length_m, 4),
            "speed_mps": leg.speed_mps, "acceptance_radius_m": leg.acceptance_radius_m,
            "corridor_half_width_m": leg.corridor_half_width_m}


def _summary(mission: Mission, box_m: float | None, speed_mps: float | None) -> dict[str, Any]:
    from mission.legs import estimated_time_s, total_length_m
    from mission.mavlink_items import mavlink_seqs

    legs = _legs(mission, box_m)
    speed = speed_mps or mission.settings.speed_mps
    if speed_mps:
        legs = [dataclasses.replace(leg, speed_mps=speed_mps) for leg in legs]
    seqs = mavlink_seqs(mission)
    return {
        "name": mission.name,
        "origin": dataclasses.asdict(mission.origin) if mission.origin else None,
        "settings": dataclasses.asdict(mission.settings),
        "items": [_item_row(i, seqs[i], item) for i, item in enumerate(mission.items)],
        "legs": [_leg_row(leg) for leg in legs],
        "item_count": len(mission.items),
        "leg_count": len(legs),
        "total_length_m": round(total_length_m(legs), 3),
        "estimated_time_s": round(estimated_time_s(legs, speed), 1),
        "speed_mps": speed,
        "bounding_box_m": box_m or mission.settings.bounding_box_m,
    }


def _fmt_pos(row: dict[str, Any]) -> str:
    if "command_name" in row:
        return f"{row['command_name']} (not executed)"
    if "north_m" in row:
        return f"N {row['north_m']:9.3f}  E {row['east_m']:9.3f}  alt {row['alt_m']:7.2f} rel"
    parts = []
    if "lat_deg" in row:
        parts.append(f"{row['lat_deg']:.7f}, {row['lon_deg']:.7f}")
    if "alt_m" in row:
        parts.append(f"alt {row['alt_m']:.2f} {'rel' if row['alt_frame'] == 'relative' else 'AMSL'}")
    return "  ".join(parts) or "(here)"


# --- subcommands ---------------------------------------------------------------------------------------------

def cmd_validate(args: argparse.Namespace) -> int:
    mission = _load(args.file, args.format)
    summary = _summary(mission, args.box, None)
    _emit(args, {"ok": True, "file": args.file, "item_count": summary["item_count"],
                 "leg_count": summary["leg_count"], "total_length_m": summary["total_length_m"]},
          f"{args.file}: ok: {summary['item_count']} items, {summary['leg_count']} legs, "
          f"{summary['total_length_m']:.1f} m")
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    mission = _load(args.file, args.format)
    s = _summary(mission, args.box, args.speed)
    if args.json:
        print(json.dumps({"ok": True, **s, "notes": list(_notes)}, allow_nan=False))
        return EXIT_OK
    out = [f"mission {mission.name or args.file}"]
    if mission.origin:
        o = mission.origin
        out.append(f"origin (home): {o.lat_deg:.7f}, {o.lon_deg:.7f}, {o.alt_amsl_m:.2f} m AMSL")
    elif _display_anchor(mission) is not None:
        out.append("origin: none (lat/lon items, heights above home); legs shown about the first lat/lon item")
    else:
        out.append("origin: none (local frame, anchored at the vehicle's home on upload)")
    out.append("")
    out.append(f"{'#':>4} {'seq':>4}  {'type':<13} {'position':<52} {'hold s':>6} {'radius m':>8} {'speed':>6}")
    for row in s["items"]:
        out.append(f"{row['index']:>4} {row['seq']:>4}  {row['type']:<13} {_fmt_pos(row):<52} "
                   f"{row.get('hold_s', 0):>6g} {row.get('acceptance_radius_m', '-')!s:>8} "
                   f"{row.get('speed_mps', '-')!s:>6}")
    out.append("")
    out.append(f"legs (bounding box {s['bounding_box_m']:g} m):")
    out.append(f"{'leg':>4} {'seq':>4} {'end':>3}  {'start N/E/D m':<28} {'target N/E/D m':<28} {'length m':>8}")
    for leg in s["legs"]:
        start = " ".join(f"{v:8.2f}" for v in leg["start_ned_m"])
        target = " ".join(f"{v:8.2f}" for v in leg["target_ned_m"])
        out.append(f"{leg['index']:>4} {leg['item_seq']:>4} {'*' if leg['is_item_end'] else '':>3}  {start:<28} "
                   f"{target:<28} {leg['length_m']:>8.2f}")
    minutes, seconds = divmod(s["estimated_time_s"], 60)
    out.append("")
    out.append(f"total {s['total_length_m']:.1f} m in {s['leg_count']} legs; estimated {int(minutes)} min "
               f"{seconds:.0f} s at {s['speed_mps']:g} m/s (WPNAV_SPEED, no acceleration, plus holds)")
    print("\n".join(out))
    return EXIT_OK


def cmd_convert(args: argparse.Namespace) -> int:
    from mission.formats import format_of, save_mission

    mission = _load(args.input, args.format)
    if args.origin is not None:
        _check_origin_override(mission, args.origin, args.force_origin, args.input)
        mission = dataclasses.replace(mission, origin=args.origin)
    if args.local:
        _check_local_anchor(mission, args.input, "pass --origin LAT,LON,ALT_AMSL (home) to convert it about")
        mission = mission.to_local_ned()
    out_format = args.to or format_of(args.output)
    save_mission(mission, args.output, out_format)
    if out_format == "waypoints":
        _note_not_written(mission, args.output)
    _emit(args, {"ok": True, "input": args.input, "output": args.output, "format": out_format,
                 "item_count": len(mission.items)},
          f"{args.input} -> {args.output} ({out_format}, {len(mission.items)} items)")
    return EXIT_OK


def _note_not_written(mission: Mission, output: str) -> None:
    """A .waypoints file holds MAVLink items only: say which of the mission's name and settings it drops."""
    from mission.model import MissionSettings

    defaults = MissionSettings()
    dropped = [f"name {mission.name!r}"] if mission.name else []
    dropped += [f"{field.name} {getattr(mission.settings, field.name):g}"
                for field in dataclasses.fields(MissionSettings)
                if field.name != "default_alt_m"  # already applied: every item is written with its altitude
                and getattr(mission.settings, field.name) != getattr(defaults, field.name)]
    if dropped:
        _note(output, f"a .waypoints file holds only the items, so {', '.join(dropped)} "
              f"{'is' if len(dropped) == 1 else 'are'} not written (reading it back gives the defaults)")


def _fmt_origin(origin: Origin) -> str:
    return f"{origin.lat_deg:.7f},{origin.lon_deg:.7f},{origin.alt_amsl_m:g}"


def _check_local_anchor(mission: Mission, source: str, remedy: str) -> None:
    """--local needs the origin (home) to turn lat/lon into north/east: name the first item that needs it."""
    if mission.origin is not None:
        return
    from mission.mavlink_items import mavlink_seqs

    index = next((i for i, item in enumerate(mission.items) if item.lat_deg is not None), None)
    if index is not None:
        raise CliError(f"{source}: --local: seq {mavlink_seqs(mission)[index]} ({mission.items[index].kind.value}) "
                       f"is at lat/lon and the mission has no origin (home) to place it north/east of; {remedy}")


def _check_origin_override(mission: Mission, origin: Origin, force: bool, source: str) -> None:
    """--origin against the file's own origin: the file's wins (docs/missions.md, "Uploading a local mission"), so a
    different --origin is refused unless --force-origin says to re-anchor."""
    if mission.origin is None or mission.origin == origin or force:
        return
    what = ("its local (north_m/east_m) items would move to another place" if mission.has_local_items else
            "its lat/lon items would not move, only its home")
    raise CliError(f"{source} has its own origin {_fmt_origin(mission.origin)}, which --origin "
                   f"{_fmt_origin(origin)} contradicts: {what}; drop --origin to use the file's, or pass "
                   "--force-origin to re-anchor at --origin")


def _progress_printer(args: argparse.Namespace) -> Callable[[str, int, int], None]:
    tty = sys.stderr.isatty()
    last: dict[str, Any] = {"phase": None, "shown": -1}

    def report(phase: str, done: int, total: int) -> None:
        if args.json or args.quiet:
            return
        if phase != last["phase"]:
            last.update(phase=phase, shown=-1)
        if done == last["shown"]:
            return  # the same count again (an upload reports its last item, then the ACK): shown once
        if tty:
            end = "\n" if done == total else ""
            print(f"\r{phase}: {done}/{total} items", end=end, file=sys.stderr, flush=True)
            last["shown"] = done
        elif done == total or done - last["shown"] >= max(1, total // 10):
            print(f"{phase}: {done}/{total} items", file=sys.stderr, flush=True)
            last["shown"] = done

    return report


def _client(args: argparse.Namespace) -> tuple[Any, Any]:
    from mission.link import open_link
    from mission.transfer import MissionClient

    link = open_link(args.connect, source_system=args.source_system, source_component=args.source_component,
                     target_system=args.target_system, heartbeat_timeout_s=args.heartbeat_timeout)
    client = MissionClient(link.conn, link.target_system, link.target_component, item_timeout_s=args.item_timeout,
                           retries=args.retries, deadline_s=args.deadline, progress=_progress_printer(args))
    return link, client


def cmd_upload(args: argparse.Namespace) -> int:
    from mission.mavlink_items import mission_to_mavlink

    mission = _load(args.file, args.format)
    if _amsl_without_origin(mission) is None:  # (AMSL lat/lon items need no home on the vehicle: frame 5)
        _legs(mission)  # refuse a mission that cannot be planned before touching the vehicle
    anchor: str | None = None
    if args.origin is not None:
        if not mission.has_local_items:
            raise CliError("--origin anchors local (north_m/east_m) items, and this mission has none")
        _check_origin_override(mission, args.origin, args.force_origin, args.file)
        if mission.origin is None or args.force_origin:
            anchor = "--origin"
        mission = dataclasses.replace(mission, origin=args.origin)
    if anchor is None and mission.has_local_items and mission.origin is not None:
        anchor = "mission origin"
    link, client = _client(args)
    try:
        home = None
        if mission.has_local_items and mission.origin is None:
            home = link.home(timeout_s=args.heartbeat_timeout)
            if home is None:
                raise CliError("the vehicle reports no home (HOME_POSITION) or EKF origin (GPS_GLOBAL_ORIGIN) yet, "
                               "so this local mission cannot be placed; wait for a GPS fix or pass --origin")
            anchor = "vehicle home"
        items = mission_to_mavlink(mission, home=home)
        client.upload_items(items)
    finally:
        link.close()
    verified = " (final ACK lost; confirmed by download)" if client.last_upload_verified_by_download else ""
    _emit(args, {"ok": True, "file": args.file, "items_sent": len(items), "anchor": anchor,
                 "verified_by_download": client.last_upload_verified_by_download},
          f"uploaded {args.file}: {len(items)} items (home + {len(items) - 1}) to system {link.target_system}"
          + (f", local frame anchored at the {anchor}" if anchor else "") + verified)
    return EXIT_OK


def cmd_download(args: argparse.Namespace) -> int:
    from mission.formats import WRITABLE, format_of, save_mission

    out_format = args.to or format_of(args.output)
    if out_format not in WRITABLE:  # before the vehicle is asked: nothing downloaded only to be thrown away
        raise CliError(f"{args.output}: writing {out_format} files is not supported; write .yaml or .waypoints "
                       "(which QGroundControl opens)")
    directory = os.path.dirname(args.output) or "."
    if not os.path.isdir(directory):  # likewise: the download would be lost when the write fails
        raise CliError(f"{args.output}: cannot write: directory {directory} "
                       f"{'is not a directory' if os.path.exists(directory) else 'does not exist'}")
    elif not os.access(directory, os.W_OK):
        raise CliError(f"{args.output}: cannot write: directory {directory} is not writable")
    from mission.mavlink_items import mavlink_to_mission

    link, client = _client(args)
    try:
        items = client.download_items()
    finally:
        link.close()
    try:
        mission = mavlink_to_mission(items)
    except MissionError as exc:  # an ArduPilot mission the supervisor cannot fly (a DO_JUMP loop, a spline, ...)
        return _download_as_held(args, link.target_system, items, out_format, str(exc))
    _print_notes(mission, f"system {link.target_system}", from_file=False)
    if not mission.items:
        home_only = " (only home)" if mission.origin is not None else ""
        raise CliError(f"system {link.target_system} has no mission{home_only}; nothing written")
    if args.local:
        _check_local_anchor(mission, f"system {link.target_system}",
                            "its home is not set yet (seq 0 is 0/0); download without --local, or once it has home")
        mission = mission.to_local_ned()
    save_mission(mission, args.output, out_format)
    _emit(args, {"ok": True, "output": args.output, "format": out_format, "item_count": len(mission.items),
                 "origin": dataclasses.asdict(mission.origin) if mission.origin else None},
          f"downloaded {len(mission.items)} items (plus home) from system {link.target_system} -> {args.output}")
    return EXIT_OK


def _download_as_held(args: argparse.Namespace, system: int, items: list[Any], out_format: str, why: str) -> int:
    """A downloaded mission the mission model refuses: written item for item to a .waypoints file (as MAVProxy's
    ``wp save`` would: nothing of the vehicle's mission is lost), refused for a format that holds only the model."""
    from mission.formats import write_text_atomic
    from mission.gcs_formats import dumps_waypoint_items
    from mission.mavlink_items import WireItem, xy_to_float

    if out_format != "waypoints" or args.local:
        raise CliError(f"system {system}: {why}; `mission download -o FILE.waypoints` (without --local) writes this "
                       "mission as the vehicle holds it")
    wire = [WireItem(i.seq, i.frame, i.command, i.current, i.autocontinue, i.param1, i.param2, i.param3, i.param4,
                     *xy_to_float(i.command, i.x, i.y), float(i.z)) for i in items]
    write_text_atomic(args.output, dumps_waypoint_items(wire))
    _note(f"system {system}", f"written as the vehicle holds it, but the supervisor cannot fly it ({why}); "
          "`mission upload` refuses the file too: load it back with a ground station (QGC, Mission Planner, "
          "MAVProxy `wp load`)")
    _emit(args, {"ok": True, "output": args.output, "format": out_format, "item_count": len(items) - 1,
                 "flyable": False, "reason": why},
          f"downloaded {len(items) - 1} items (plus home) from system {system} -> {args.output} (as the vehicle "
          "holds them; not flyable by the supervisor)")
    return EXIT_OK


def cmd_clear(args: argparse.Namespace) -> int:
    link, client = _client(args)
    try:
        client.clear()
    finally:
        link.close()
    _emit(args, {"ok": True, "cleared": True}, f"cleared the mission of system {link.target_system}")
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    from mission.plot import plot_mission

    mission = _load(args.file, args.format)
    legs = _legs(mission, args.box)
    plot_mission(mission, legs, args.output, title=mission.name or args.file, box_m=args.box)
    _emit(args, {"ok": True, "file": args.file, "output": args.output, "leg_count": len(legs)},
          f"{args.file}: plotted {len(legs)} legs -> {args.output}")
    return EXIT_OK


# --- parser --------------------------------------------------------------------------------------------------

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
    _notes.clear()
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
