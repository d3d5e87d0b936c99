"""Ground-station mission files: QGroundControl ``.plan`` (JSON, read) and ``QGC WPL 110`` text (read/write).

Both are MAVLink mission items in disguise, so both go through :func:`mission.mavlink_items.wire_to_mission`
with float degrees (no degE7 rounding): reading then writing ``.waypoints`` keeps every number exactly.
A complex item (survey, corridor scan) is read as the simple items QGC saved inside it
(``TransectStyleComplexItem.Items``), which are exactly what QGC uploads; one without saved items (structure
scan, landing pattern) is refused by name. A plan's geofence and rally points are not part of the mission: they
become a note on the mission (``Mission.notes``) that the CLI prints, never silently ignored.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from typing import Any

from mission.copter_storage import file_losses
from mission.mavlink_items import WireItem, mission_to_wire, wire_to_mission
from mission.model import FLOAT32_MAX, MAX_ITEMS, Mission, MissionError, MissionSettings, short_repr, wire_float

WPL_HEADER = "QGC WPL 110"


# --- QGroundControl .plan ----------------------------------------------------------------------------------

def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def loads_plan(text: str, source: str = "<plan>") -> Mission:
    """Read a QGroundControl ``.plan`` file (format version 1, mission version 2).

    :param text: the JSON text
    :param source: file name for error messages
    :raises MissionError: naming the file, the item and what was expected
    """
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise MissionError(f"{source}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
    except ValueError as exc:
        raise MissionError(f"{source}: not valid JSON: {exc}") from None
    except RecursionError:  # e.g. 100 000 '[': Python's JSON parser recurses once per level
        raise MissionError(f"{source}: not a QGroundControl plan: JSON nesting too deep") from None
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise MissionError(f"{source}: not a QGroundControl plan (expected a JSON object with \"fileType\": \"Plan\")")
    if data.get("version") != 1:
        raise MissionError(f"{source}: plan file version {data.get('version')!r} is not supported (expected 1)")
    mission = data.get("mission")
    if not isinstance(mission, dict):
        raise MissionError(f"{source}: mission: expected an object, got {type(mission).__name__}")
    if mission.get("version") != 2:
        raise MissionError(f"{source}: mission.version {mission.get('version')!r} is not supported (expected 2; "
                           "re-save the plan with a current QGroundControl)")
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3 and all(_is_number(v) for v in home)):
        raise MissionError(f"{source}: mission.plannedHomePosition: expected [lat, lon, alt AMSL], got "
                           f"{short_repr(home)}")
    home = [wire_float(v, f"{source}: mission.plannedHomePosition[{i}]") for i, v in enumerate(home)]
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise MissionError(f"{source}: mission.items: expected a list, got {type(raw_items).__name__}")
    if not raw_items:
        raise MissionError(f"{source}: mission.items: the plan has no mission items")
    if len(raw_items) > MAX_ITEMS:
        raise MissionError(f"{source}: mission.items: {len(raw_items)} items; at most {MAX_ITEMS} are supported")
    wire = [WireItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, float(home[0]), float(home[1]), float(home[2]))]
    for index, raw in enumerate(raw_items):
        where = f"{source}: mission.items[{index}]"
        if not isinstance(raw, dict):
            raise MissionError(f"{where}: expected an object, got {type(raw).__name__}")
        kind = raw.get("type")
        if kind == "ComplexItem":
            for sub_index, sub in enumerate(_complex_items(raw, where)):
                _append_simple(wire, sub, f"{where}.TransectStyleComplexItem.Items[{sub_index}]")
        elif kind == "SimpleItem":
            _append_simple(wire, raw, where)
        else:
            raise MissionError(f"{where}: type {kind!r} is not supported (expected \"SimpleItem\" or \"ComplexItem\")")
        if len(wire) > MAX_ITEMS + 1:
            raise MissionError(f"{where}: the plan expands to more than {MAX_ITEMS} items; at most {MAX_ITEMS} are "
                               "supported")
    settings = MissionSettings()
    speeds = {}
    for key in ("hoverSpeed", "cruiseSpeed"):  # QGC's planned speeds (m/s): a multirotor flies hoverSpeed
        if key in mission:
            value = mission[key]
            if not (_is_number(value) and 0 < value <= FLOAT32_MAX):
                raise MissionError(f"{source}: mission.{key}: expected a speed > 0 in m/s, got {short_repr(value)}")
            speeds[key] = float(value)
    if "hoverSpeed" in speeds:
        settings = MissionSettings(speed_mps=speeds["hoverSpeed"])
    parsed = wire_to_mission(wire, settings=settings, where=f"{source}: mission item seq")
    lost = file_losses(wire)
    return dataclasses.replace(parsed, notes=_plan_extras(data) + ((lost,) if lost else ()))


def _complex_items(raw: dict[str, Any], where: str) -> list[Any]:
    """The simple items a QGC complex item saved (survey, corridor scan: TransectStyleComplexItem.Items), in the
    order QGC uploads them; a complex item without them (structure scan, landing patterns) is refused."""
    name = raw.get("complexItemType", "unknown")
    transect = raw.get("TransectStyleComplexItem")
    items = transect.get("Items") if isinstance(transect, dict) else None
    if not isinstance(items, list) or not items:
        raise MissionError(f"{where}: complex item '{name}' holds no saved mission items (QGroundControl saves them "
                           "for surveys and corridor scans); in QGroundControl, open and re-save the plan, or convert "
                           "it to waypoints")
    return items


def _append_simple(wire: list[WireItem], raw: Any, where: str) -> None:
    """One QGC SimpleItem as the next wire item."""
    if not isinstance(raw, dict):
        raise MissionError(f"{where}: expected an object, got {type(raw).__name__}")
    if raw.get("type", "SimpleItem") != "SimpleItem":
        raise MissionError(f"{where}: type {short_repr(raw.get('type'))} is not supported (expected \"SimpleItem\")")
    for key, top in (("command", 65535), ("frame", 255)):  # MISSION_ITEM_INT's uint16 command, uint8 frame
        value = raw.get(key)
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise MissionError(f"{where}.{key}: expected an integer, got {short_repr(value)}")
        if not 0 <= value <= top:
            raise MissionError(f"{where}.{key}: {short_repr(value)} does not fit MAVLink's {key} field (0..{top})")
    params = raw.get("params")
    if not (isinstance(params, list) and len(params) == 7):
        raise MissionError(f"{where}.params: expected a list of 7 numbers (null allowed), got {short_repr(params)}")
    values: list[float] = []
    for p_index, value in enumerate(params):
        if value is None:
            values.append(math.nan)
        elif isinstance(value, int | float) and not isinstance(value, bool):
            values.append(wire_float(value, f"{where}.params[{p_index}]"))
        else:
            raise MissionError(f"{where}.params[{p_index}]: expected a number or null, got {short_repr(value)}")
    auto = raw.get("autoContinue", True)
    if not isinstance(auto, bool):
        raise MissionError(f"{where}.autoContinue: expected true or false, got {short_repr(auto)}")
    for p_index in (4, 5, 6):
        if math.isnan(values[p_index]):
            values[p_index] = 0.0  # QGC writes null coordinates for commands without a position
    wire.append(WireItem(len(wire), raw["frame"], raw["command"], 0, int(auto), values[0], values[1], values[2],
                         values[3], values[4], values[5], values[6]))


def _plan_extras(data: dict[str, Any]) -> tuple[str, ...]:
    """A note naming the plan's geofence and rally points, which are not part of the mission."""
    fence = data.get("geoFence") if isinstance(data.get("geoFence"), dict) else {}
    rally = data.get("rallyPoints") if isinstance(data.get("rallyPoints"), dict) else {}
    polygons, circles = fence.get("polygons") or [], fence.get("circles") or []
    points = rally.get("points") or []
    parts = []
    if polygons or circles:
        parts.append(f"a geofence ({len(polygons)} polygon{'s' * (len(polygons) != 1)}, {len(circles)} "
                     f"circle{'s' * (len(circles) != 1)})")
    if points:
        parts.append(f"{len(points)} rally point{'s' * (len(points) != 1)}")
    if not parts:
        return ()
    return (f"the plan also holds {' and '.join(parts)}: they are not part of the mission, so the mission tools "
            "neither check nor upload them; upload them with the ground station",)


def _is_number(value: Any) -> bool:
    try:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    except OverflowError:  # an integer beyond any double (JSON has no limit)
        return False


# --- QGC WPL 110 -------------------------------------------------------------------------------------------

def loads_waypoints(text: str, source: str = "<waypoints>") -> Mission:
    """Read a ``QGC WPL 110`` file (Mission Planner / QGC ``.waypoints``); item 0 is home.

    :param text: the file's text
    :param source: file name for error messages
    :raises MissionError: naming the file, the line and what was expected
    """
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise MissionError(f"{source}:1: expected the header '{WPL_HEADER}', got {first!r}")
    wire: list[WireItem] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue  # blank lines and MAVProxy's "# comment" lines
        if len(wire) > MAX_ITEMS:
            raise MissionError(f"{source}:{number}: more than {MAX_ITEMS} items after home; at most {MAX_ITEMS} "
                               "are supported (ArduPilot's mission storage is finite)")
        # any run of whitespace separates fields, as pymavlink's mavwp (MAVProxy `wp load`) reads them: a
        # trailing tab or a hand-edited line mixing tabs and spaces is still 12 numbers
        fields = line.split()
        if len(fields) != 12:
            raise MissionError(f"{source}:{number}: expected 12 tab-separated fields (index, current, frame, "
                               f"command, param1-4, lat, lon, alt, autocontinue), got {len(fields)}")
        try:
            ints = [int(fields[i]) for i in (0, 1, 2, 3, 11)]
        except ValueError:
            bad = next(f for i, f in enumerate(fields) if i in (0, 1, 2, 3, 11) and not _is_int(f))
            raise MissionError(f"{source}:{number}: expected an integer, got {bad!r}") from None
        floats: list[float] = []
        for i in range(4, 11):
            try:
                value = float(fields[i])
            except ValueError:
                raise MissionError(f"{source}:{number}: field {i + 1}: expected a number, got {fields[i]!r}") from None
            floats.append(value)
        index, current, frame, command, auto = ints
        if index != len(wire):
            raise MissionError(f"{source}:{number}: item index {index}, expected {len(wire)} (items must be "
                               "numbered 0, 1, 2, ... in order)")
        wire.append(WireItem(index, frame, command, current, auto, *floats))
    if not wire:
        raise MissionError(f"{source}: no items after the header (expected at least home and one item)")
    if len(wire) == 1:
        raise MissionError(f"{source}: only the home item; the mission has no items")
    mission = wire_to_mission(wire, where=f"{source}: item")
    lost = file_losses(wire)
    return dataclasses.replace(mission, notes=(lost,)) if lost else mission


def _is_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


def _fmt(value: float) -> str:
    value = float(value)
    if math.isnan(value):
        return "0"
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)  # shortest text that reads back to the same double (exponent form when tiny)


def dumps_waypoints(mission: Mission) -> str:
    """The mission as ``QGC WPL 110`` text; needs lat/lon, so a local mission needs an origin.

    Numbers are written with full precision, so reading the file back gives the same items. Mission settings
    and the name have no place in this format and are not written.
    """
    if mission.origin is None and mission.has_local_items:
        raise MissionError("a .waypoints file holds lat/lon: give the local mission an origin first "
                           "(e.g. mission convert --origin LAT,LON,ALT_AMSL)")
    return dumps_waypoint_items(mission_to_wire(mission, upload=False))


def dumps_waypoint_items(wire: Sequence[WireItem]) -> str:
    """MAVLink items (seq 0 = home) as ``QGC WPL 110`` text, exactly as given: what MAVProxy's ``wp save`` writes
    of a vehicle's mission, including items the mission model refuses (a DO_JUMP loop, a spline waypoint).
    """
    lines = [WPL_HEADER]
    for w in wire:
        current = 1 if w.seq == 0 else 0  # Mission Planner marks home as current
        fields = [str(w.seq), str(current), str(w.frame), str(w.command), _fmt(w.param1), _fmt(w.param2),
                  _fmt(w.param3), _fmt(w.param4), _fmt(w.x), _fmt(w.y), _fmt(w.z), str(w.autocontinue)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"
