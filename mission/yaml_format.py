"""Our YAML mission format: read (schema-validated, errors with file:line:column) and write. This room turns a
valid document into a Mission and back; the reader is ``yaml_events``, the rules ``yaml_schema``.

```yaml
version: 1                 # format version, required
name: my-mission           # optional label
origin:                    # optional: home (lat/lon deg, AMSL m); omit for a plain local frame
  {lat_deg: -35.3632621, lon_deg: 149.1652374, alt_amsl_m: 584.09}
settings:                  # optional, these are the defaults
  {bounding_box_m: 20.0, default_alt_m: 10.0, speed_mps: 3.0, acceptance_radius_m: 0.635}
items:                     # required, 1..10000 items, flown in order
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: 10, east_m: 0, alt_m: 10}            # local: metres from home, height above home
  - {type: waypoint, lat_deg: -35.36317, lon_deg: 149.16524, alt_m: 12, alt_frame: relative}
  - {type: loiter_time, hold_s: 5}
  - {type: delay, hold_s: 3}                                        # NAV_DELAY: wait where it is
  - {type: command, command: 203, frame: 2, params: [0, 0, 0, 0, 1, 0, 0]}  # camera shot: carried, not executed
  - {type: land}
```
Item fields: ``type`` (waypoint, takeoff, land, rtl, loiter_time, loiter_unlim, loiter_turns, delay, command); a
position as
``north_m``/``east_m`` (local; ``alt_m`` is then the height above home) or ``lat_deg``/``lon_deg``
(``alt_m`` in ``alt_frame``: relative (default) or amsl); ``alt_m`` (null = none; when left out, items with
a horizontal position and take-offs get ``settings.default_alt_m``); ``hold_s``; ``acceptance_radius_m``;
``speed_mps`` (speed on the way to this item); ``turns`` and ``loiter_radius_m`` (negative = counter-clockwise)
for loiters; ``command``, ``frame`` and ``params`` (param1..4, x, y, z) for a ``command`` item, a DO/CONDITION
item the supervisor carries to the autopilot but does not execute (mission.mavlink_vocab.CARRIED_COMMANDS).
Each type takes only the fields MAVLink carries for it (:data:`mission.model.KIND_FIELDS`).
"""

from __future__ import annotations

from typing import Any

import yaml

from mission.model import (
    AltFrame,
    ItemKind,
    Mission,
    MissionError,
    MissionItem,
    MissionSettings,
    Origin,
)
from mission.yaml_events import YAML12_FLOAT, YAML12_FLOAT_FIRST, Marks, Path, describe, located, parse_events
from mission.yaml_schema import FORMAT_VERSION, VALIDATOR, check_numbers, error_mark, irrelevance, schema_message


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper with the reader's extra float resolver, so a text the reader would take for a number
    (a name ``1e3``) is written quoted and reads back as that text."""


_Dumper.add_implicit_resolver("tag:yaml.org,2002:float", YAML12_FLOAT, YAML12_FLOAT_FIRST)


def loads_yaml(text: str, source: str = "<yaml>") -> Mission:
    """Parse and validate a YAML mission.

    :param text: the document
    :param source: file name for error messages
    :raises MissionError: with ``file:line:column: field: what was expected``
    """
    marks = Marks()
    try:
        found, data = parse_events(text, source, marks)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise MissionError(f"{where}: not valid YAML: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise MissionError(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not found:
        raise MissionError(f"{source}: the file is empty (expected a mission with 'version' and 'items')")
    if not isinstance(data, dict):
        raise MissionError(f"{located(source, marks, ())}: expected a mapping with 'version' and 'items', "
                           f"got {describe(data)}")
    errors = list(VALIDATOR.iter_errors(data))
    if errors:
        # the first problem in file order (what someone fixing the file top-down wants), most relevant first
        first = min(errors, key=lambda e: (error_mark(e, marks), irrelevance(e)))
        raise MissionError(schema_message(first, source, marks))
    check_numbers(data, (), source, marks)
    return _build(data, source, marks)


def _build(data: dict[str, Any], source: str, marks: Marks) -> Mission:
    try:
        settings = MissionSettings(**(data.get("settings") or {}))
    except (MissionError, TypeError) as exc:
        raise MissionError(f"{located(source, marks, ('settings',))}: {exc}") from None
    origin = None
    if data.get("origin") is not None:
        o = data["origin"]
        origin = Origin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_amsl_m"]))
    items: list[MissionItem] = []
    for index, raw in enumerate(data["items"]):
        path: Path = ("items", index)
        try:
            items.append(_build_item(raw, settings))
        except MissionError as exc:
            raise MissionError(f"{located(source, marks, path)}: {exc}") from None
    mission = Mission(items=items, origin=origin, settings=settings, name=data.get("name"))
    try:
        mission.validate()
    except MissionError as exc:
        raise MissionError(f"{source}: {exc}") from None
    return mission


def _build_item(raw: dict[str, Any], settings: MissionSettings) -> MissionItem:
    kind = ItemKind(raw["type"])
    if kind is not ItemKind.COMMAND:
        extra = [name for name in ("command", "frame", "params") if name in raw]
        if extra:
            raise MissionError(f"{extra[0]} belongs to 'command' items only, not to a {kind.value}")
    else:
        if "command" not in raw:
            raise MissionError("a command item needs command (its MAV_CMD number)")
        others = [name for name in raw if name not in ("type", "command", "frame", "params", "speed_mps")]
        if others:
            raise MissionError(f"{others[0]} means nothing for a command item (it takes command, frame, params and "
                               "speed_mps)")
        return MissionItem(kind=kind, command=raw["command"], frame=raw.get("frame", 2),
                           params=tuple(raw.get("params", (0,) * 7)), speed_mps=_opt(raw.get("speed_mps")))
    frame = AltFrame(raw.get("alt_frame", AltFrame.RELATIVE.value))
    local = "north_m" in raw
    has_global = "lat_deg" in raw
    if local and has_global:
        raise MissionError("give either north_m/east_m or lat_deg/lon_deg, not both")
    if "alt_m" in raw:
        alt = raw["alt_m"]
    elif local or has_global or kind is ItemKind.TAKEOFF:
        alt = settings.default_alt_m
    else:
        alt = None
    common: dict[str, Any] = {
        "hold_s": float(raw.get("hold_s", 0.0)),
        "acceptance_radius_m": _opt(raw.get("acceptance_radius_m")),
        "speed_mps": _opt(raw.get("speed_mps")),
        "turns": _opt(raw.get("turns")),
        "loiter_radius_m": _opt(raw.get("loiter_radius_m")),
    }
    if local:
        if frame is not AltFrame.RELATIVE:
            raise MissionError("local items (north_m/east_m) take alt_m as height above home: drop alt_frame: amsl")
        if alt is None:
            raise MissionError("a local position needs alt_m (height above home)")
        return MissionItem(kind=kind, ned_m=(float(raw["north_m"]), float(raw["east_m"]), -float(alt)), **common)
    if has_global:
        if alt is None:
            raise MissionError("a lat/lon position needs alt_m")
        return MissionItem(kind=kind, lat_deg=float(raw["lat_deg"]), lon_deg=float(raw["lon_deg"]),
                           alt_m=float(alt), alt_frame=frame, **common)
    return MissionItem(kind=kind, alt_m=None if alt is None else float(alt), alt_frame=frame, **common)


def _opt(value: Any) -> float | None:
    return None if value is None else float(value)


# --- writer ------------------------------------------------------------------------------------------------

def _num(value: float) -> float | int:
    value = float(value)
    return int(value) if value.is_integer() and abs(value) < 1e15 else value


def item_to_dict(item: MissionItem) -> dict[str, Any]:
    """The YAML mapping of one item (only fields that differ from the defaults)."""
    out: dict[str, Any] = {"type": item.kind.value}
    if item.kind is ItemKind.COMMAND:
        assert item.params is not None
        out.update(command=item.command, frame=item.frame, params=[_num(v) for v in item.params])
        if item.speed_mps is not None:
            out["speed_mps"] = _num(item.speed_mps)
        return out
    if item.ned_m is not None:
        out["north_m"] = _num(item.ned_m[0])
        out["east_m"] = _num(item.ned_m[1])
        out["alt_m"] = _num(-item.ned_m[2])
    else:
        if item.lat_deg is not None:
            out["lat_deg"] = float(item.lat_deg)
            out["lon_deg"] = float(item.lon_deg)
        if item.kind not in (ItemKind.RTL, ItemKind.DELAY):
            out["alt_m"] = None if item.alt_m is None else _num(item.alt_m)
        if item.alt_frame is not AltFrame.RELATIVE:
            out["alt_frame"] = item.alt_frame.value
    if item.hold_s:
        out["hold_s"] = _num(item.hold_s)
    for name in ("acceptance_radius_m", "speed_mps", "turns", "loiter_radius_m"):
        value = getattr(item, name)
        if value is not None:
            out[name] = _num(value)
    return out


def dumps_yaml(mission: Mission) -> str:
    """The mission as a YAML document that :func:`loads_yaml` reads back to an equal mission."""
    mission.validate()

    def flow(mapping: dict[str, Any]) -> str:
        return yaml.dump(mapping, Dumper=_Dumper, default_flow_style=True, sort_keys=False, width=10_000).strip()

    lines = ["# rl-supervisor mission (YAML format version 1; see docs/missions.md)",
             f"version: {FORMAT_VERSION}"]
    if mission.name is not None:
        lines.append(f"name: {flow({'n': mission.name})[4:-1]}")
    if mission.origin is not None:
        o = mission.origin
        lines.append("origin: " + flow({"lat_deg": float(o.lat_deg), "lon_deg": float(o.lon_deg),
                                        "alt_amsl_m": _num(o.alt_amsl_m)}))
    s = mission.settings
    lines.append("settings: " + flow({"bounding_box_m": _num(s.bounding_box_m), "default_alt_m": _num(s.default_alt_m),
                                      "speed_mps": _num(s.speed_mps),
                                      "acceptance_radius_m": _num(s.acceptance_radius_m)}))
    lines.append("items:")
    lines.extend("  - " + flow(item_to_dict(item)) for item in mission.items)
    return "\n".join(lines) + "\n"
