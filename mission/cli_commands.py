"""The `mission` subcommands, one function each (``cmd_*``, given the parsed arguments, returning the exit code):
the file commands (validate, show, convert, plot) and the vehicle commands (upload, download, clear).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from typing import Any

from mission.cli_report import (
    EXIT_OK,
    CliError,
    add_note,
    amsl_without_origin,
    display_anchor,
    emit,
    mission_summary,
    origin_text,
    plan_legs,
    position_text,
    print_notes,
    progress_printer,
    run_notes,
)
from mission.model import Mission, MissionError, Origin


def _load(path: str, fmt: str | None = None) -> Mission:
    from mission.formats import load_mission

    mission = load_mission(path, fmt)
    print_notes(mission, path)
    return mission


def cmd_validate(args: argparse.Namespace) -> int:
    mission = _load(args.file, args.format)
    summary = mission_summary(mission, args.box, None)
    emit(args, {"ok": True, "file": args.file, "item_count": summary["item_count"],
                 "leg_count": summary["leg_count"], "total_length_m": summary["total_length_m"]},
          f"{args.file}: ok: {summary['item_count']} items, {summary['leg_count']} legs, "
          f"{summary['total_length_m']:.1f} m")
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    mission = _load(args.file, args.format)
    s = mission_summary(mission, args.box, args.speed)
    if args.json:
        print(json.dumps({"ok": True, **s, "notes": list(run_notes)}, allow_nan=False))
        return EXIT_OK
    out = [f"mission {mission.name or args.file}"]
    if mission.origin:
        o = mission.origin
        out.append(f"origin (home): {o.lat_deg:.7f}, {o.lon_deg:.7f}, {o.alt_amsl_m:.2f} m AMSL")
    elif display_anchor(mission) is not None:
        out.append("origin: none (lat/lon items, heights above home); legs shown about the first lat/lon item")
    else:
        out.append("origin: none (local frame, anchored at the vehicle's home on upload)")
    out.append("")
    out.append(f"{'#':>4} {'seq':>4}  {'type':<13} {'position':<52} {'hold s':>6} {'radius m':>8} {'speed':>6}")
    for row in s["items"]:
        out.append(f"{row['index']:>4} {row['seq']:>4}  {row['type']:<13} {position_text(row):<52} "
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
    emit(args, {"ok": True, "input": args.input, "output": args.output, "format": out_format,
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
        add_note(output, f"a .waypoints file holds only the items, so {', '.join(dropped)} "
              f"{'is' if len(dropped) == 1 else 'are'} not written (reading it back gives the defaults)")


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
    raise CliError(f"{source} has its own origin {origin_text(mission.origin)}, which --origin "
                   f"{origin_text(origin)} contradicts: {what}; drop --origin to use the file's, or pass "
                   "--force-origin to re-anchor at --origin")


def _client(args: argparse.Namespace) -> tuple[Any, Any]:
    from mission.link import open_link
    from mission.transfer import MissionClient

    link = open_link(args.connect, source_system=args.source_system, source_component=args.source_component,
                     target_system=args.target_system, heartbeat_timeout_s=args.heartbeat_timeout)
    client = MissionClient(link.conn, link.target_system, link.target_component, item_timeout_s=args.item_timeout,
                           retries=args.retries, deadline_s=args.deadline, progress=progress_printer(args))
    return link, client


def cmd_upload(args: argparse.Namespace) -> int:
    from mission.mavlink_items import mission_to_wire

    mission = _load(args.file, args.format)
    if amsl_without_origin(mission) is None:  # (AMSL lat/lon items need no home on the vehicle: frame 5)
        plan_legs(mission)  # refuse a mission that cannot be planned before touching the vehicle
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
        items = mission_to_wire(mission, home=home)
        client.upload_items(items)
    finally:
        link.close()
    verified = " (final ACK lost; confirmed by download)" if client.last_upload_verified_by_download else ""
    emit(args, {"ok": True, "file": args.file, "items_sent": len(items), "anchor": anchor,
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
    from mission.mavlink_items import wire_to_mission

    link, client = _client(args)
    try:
        items = client.download_items()
    finally:
        link.close()
    try:
        mission = wire_to_mission(items)
    except MissionError as exc:  # an ArduPilot mission the supervisor cannot fly (a DO_JUMP loop, a spline, ...)
        return _download_as_held(args, link.target_system, items, out_format, str(exc))
    print_notes(mission, f"system {link.target_system}", from_file=False)
    if not mission.items:
        home_only = " (only home)" if mission.origin is not None else ""
        raise CliError(f"system {link.target_system} has no mission{home_only}; nothing written")
    if args.local:
        _check_local_anchor(mission, f"system {link.target_system}",
                            "its home is not set yet (seq 0 is 0/0); download without --local, or once it has home")
        mission = mission.to_local_ned()
    save_mission(mission, args.output, out_format)
    emit(args, {"ok": True, "output": args.output, "format": out_format, "item_count": len(mission.items),
                 "origin": dataclasses.asdict(mission.origin) if mission.origin else None},
          f"downloaded {len(mission.items)} items (plus home) from system {link.target_system} -> {args.output}")
    return EXIT_OK


def _download_as_held(args: argparse.Namespace, system: int, items: list[Any], out_format: str, why: str) -> int:
    """A downloaded mission the mission model refuses: written item for item to a .waypoints file (as MAVProxy's
    ``wp save`` would: nothing of the vehicle's mission is lost), refused for a format that holds only the model."""
    from mission.formats import write_text_atomic
    from mission.gcs_formats import dumps_waypoint_items

    if out_format != "waypoints" or args.local:
        raise CliError(f"system {system}: {why}; `mission download -o FILE.waypoints` (without --local) writes this "
                       "mission as the vehicle holds it")
    write_text_atomic(args.output, dumps_waypoint_items(items))
    add_note(f"system {system}", f"written as the vehicle holds it, but the supervisor cannot fly it ({why}); "
          "`mission upload` refuses the file too: load it back with a ground station (QGC, Mission Planner, "
          "MAVProxy `wp load`)")
    emit(args, {"ok": True, "output": args.output, "format": out_format, "item_count": len(items) - 1,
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
    emit(args, {"ok": True, "cleared": True}, f"cleared the mission of system {link.target_system}")
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    from mission.plot import plot_mission

    mission = _load(args.file, args.format)
    legs = plan_legs(mission, args.box)
    plot_mission(mission, legs, args.output, title=mission.name or args.file, box_m=args.box)
    emit(args, {"ok": True, "file": args.file, "output": args.output, "leg_count": len(legs)},
          f"{args.file}: plotted {len(legs)} legs -> {args.output}")
    return EXIT_OK
