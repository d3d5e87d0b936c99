"""What `mission` tells the operator: one-line errors and exit codes, notes on stderr (also in ``--json``), the
item and leg tables and summaries, transfer progress, and the legs as the operator is shown them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from typing import Any

from mission.model import Mission, Origin

EXIT_OK = 0
EXIT_FAILED = 1


class CliError(Exception):
    """A failure to report in one line."""


#: The notes printed by this run, also given to a ``--json`` reader as "notes" (stderr is not parsed by scripts).
run_notes: list[str] = []


def add_note(where: str, text: str) -> None:
    run_notes.append(f"{where}: {text}")
    print(f"mission: note: {where}: {text}", file=sys.stderr)


def print_notes(mission: Mission, where: str, from_file: bool = True) -> None:
    """What the operator must know about a mission besides its path, on stderr (stdout stays for results):
    the file's extras (a plan's geofence, rally points), the items the supervisor does not execute and, for a
    file, the values ArduCopter will not keep (a downloaded mission is what the vehicle kept)."""
    from mission.copter_storage import copter_losses
    from mission.mavlink_items import unexecuted_report

    reports = [r for r in (unexecuted_report(mission), copter_losses(mission) if from_file else None) if r]
    for note in (*mission.notes, *reports):
        add_note(where, note)


def display_anchor(mission: Mission) -> Origin | None:
    """For a lat/lon mission without origin (relative heights need none): the first item's place, so legs can
    be shown; uploading it needs no anchor at all. Its altitude is unknown (0 here), so it serves only
    missions whose heights are all relative: see :func:`amsl_without_origin`."""
    if mission.origin is not None or mission.has_local_items:
        return None
    first = next((item for item in mission.items if item.lat_deg is not None), None)
    return None if first is None else Origin(first.lat_deg, first.lon_deg, 0.0)


def amsl_without_origin(mission: Mission) -> str | None:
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


def plan_legs(mission: Mission, box_m: float | None = None) -> list:
    from mission.legs import mission_legs

    problem = amsl_without_origin(mission)
    if problem:
        raise CliError(f"cannot plan legs: {problem}")
    return mission_legs(mission, box_m=box_m, frame_origin=display_anchor(mission))


def emit(args: argparse.Namespace, payload: dict[str, Any], text: str) -> None:
    if args.json:
        print(json.dumps({**payload, "notes": list(run_notes)}, allow_nan=False))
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


def mission_summary(mission: Mission, box_m: float | None, speed_mps: float | None) -> dict[str, Any]:
    from mission.legs import estimated_time_s, total_length_m
    from mission.mavlink_items import mavlink_seqs

    legs = plan_legs(mission, box_m)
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


def position_text(row: dict[str, Any]) -> str:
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


def origin_text(origin: Origin) -> str:
    return f"{origin.lat_deg:.7f},{origin.lon_deg:.7f},{origin.alt_amsl_m:g}"


def progress_printer(args: argparse.Namespace) -> Callable[[str, int, int], None]:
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
