"""Our YAML mission format: read (schema-validated, errors with file:line:column) and write.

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
  - {type: land}
```
Item fields: ``type`` (waypoint, takeoff, land, rtl, loiter_time, loiter_unlim, loiter_turns); a position as
``north_m``/``east_m`` (local; ``alt_m`` is then the height above home) or ``lat_deg``/``lon_deg``
(``alt_m`` in ``alt_frame``: relative (default) or amsl); ``alt_m`` (null = none; when left out, items with
a horizontal position and take-offs get ``settings.default_alt_m``); ``hold_s``; ``acceptance_radius_m``;
``speed_mps`` (speed on the way to this item); ``turns`` and ``loiter_radius_m`` for loiters.
"""

from __future__ import annotations

import math
from typing import Any

import jsonschema
import yaml
from yaml.constructor import ConstructorError, SafeConstructor

from mission.model import (
    MAX_ITEMS,
    AltFrame,
    ItemKind,
    Mission,
    MissionError,
    MissionItem,
    MissionSettings,
    Origin,
)

FORMAT_VERSION = 1
#: A YAML document with more nodes than this is refused before it is turned into Python objects
#: (alias bombs, absurd files): a 10 000-item mission needs ~ 130 000.
MAX_NODES = 400_000

_NUMBER = {"type": "number"}
_ITEM_PROPERTIES: dict[str, Any] = {
    "type": {"enum": [k.value for k in ItemKind]},
    "north_m": _NUMBER,
    "east_m": _NUMBER,
    "lat_deg": {"type": "number", "minimum": -90, "maximum": 90},
    "lon_deg": {"type": "number", "minimum": -180, "maximum": 180},
    "alt_m": {"type": ["number", "null"]},
    "alt_frame": {"enum": [f.value for f in AltFrame]},
    "hold_s": {"type": "number", "minimum": 0},
    "acceptance_radius_m": {"type": "number", "exclusiveMinimum": 0},
    "speed_mps": {"type": "number", "exclusiveMinimum": 0},
    "turns": {"type": "number", "minimum": 0},
    "loiter_radius_m": {"type": "number", "exclusiveMinimum": 0},
}

SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["version", "items"],
    "additionalProperties": False,
    "properties": {
        "version": {"const": FORMAT_VERSION},
        "name": {"type": ["string", "null"]},
        "origin": {
            "type": ["object", "null"],
            "required": ["lat_deg", "lon_deg", "alt_amsl_m"],
            "additionalProperties": False,
            "properties": {
                "lat_deg": {"type": "number", "minimum": -90, "maximum": 90},
                "lon_deg": {"type": "number", "minimum": -180, "maximum": 180},
                "alt_amsl_m": {"type": "number", "minimum": -500, "maximum": 10000},
            },
        },
        "settings": {
            "type": "object",
            "additionalProperties": False,
            "properties": {
                "bounding_box_m": {"type": "number", "exclusiveMinimum": 0},
                "default_alt_m": _NUMBER,
                "speed_mps": {"type": "number", "exclusiveMinimum": 0},
                "acceptance_radius_m": {"type": "number", "exclusiveMinimum": 0},
            },
        },
        "items": {
            "type": "array",
            "minItems": 1,
            "maxItems": MAX_ITEMS,
            "items": {
                "type": "object",
                "required": ["type"],
                "additionalProperties": False,
                "properties": _ITEM_PROPERTIES,
                "dependentRequired": {"north_m": ["east_m"], "east_m": ["north_m"], "lat_deg": ["lon_deg"],
                                      "lon_deg": ["lat_deg"]},
            },
        },
    },
}

_VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)
_Path = tuple[str | int, ...]


class _Marks:
    """Line/column (1-based) of every value and every mapping key, by path."""

    def __init__(self) -> None:
        self.values: dict[_Path, tuple[int, int]] = {}
        self.keys: dict[_Path, tuple[int, int]] = {}

    def at(self, path: _Path, key: bool = False) -> tuple[int, int] | None:
        table = self.keys if key else self.values
        while True:
            if path in table:
                return table[path]
            if not path:
                return None
            path = path[:-1]
            table = self.values


def _where(source: str, marks: _Marks, path: _Path, key: bool = False) -> str:
    mark = marks.at(path, key)
    location = f"{source}:{mark[0]}:{mark[1]}" if mark else source
    return f"{location}: {_dotted(path)}" if path else location


def _dotted(path: _Path) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _to_python(node: yaml.Node, source: str, marks: _Marks) -> Any:
    constructor = SafeConstructor()
    budget = [MAX_NODES]

    def convert(n: yaml.Node, path: _Path, depth: int) -> Any:
        budget[0] -= 1
        if budget[0] < 0:
            raise MissionError(f"{source}: the YAML document has more than {MAX_NODES} nodes; refusing it")
        if depth > 20:
            raise MissionError(f"{source}:{n.start_mark.line + 1}: nesting deeper than 20 levels")
        marks.values[path] = (n.start_mark.line + 1, n.start_mark.column + 1)
        if isinstance(n, yaml.MappingNode):
            out: dict[str, Any] = {}
            for key_node, value_node in n.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise MissionError(f"{source}:{key_node.start_mark.line + 1}:{key_node.start_mark.column + 1}: "
                                       "mapping keys must be plain words")
                key = key_node.value
                if key in out:
                    raise MissionError(f"{source}:{key_node.start_mark.line + 1}:{key_node.start_mark.column + 1}: "
                                       f"{_dotted(path + (key,))}: duplicate key '{key}'")
                marks.keys[path + (key,)] = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
                out[key] = convert(value_node, path + (key,), depth + 1)
            return out
        if isinstance(n, yaml.SequenceNode):
            return [convert(child, path + (i,), depth + 1) for i, child in enumerate(n.value)]
        try:
            return constructor.construct_object(n)
        except (ConstructorError, ValueError, OverflowError) as exc:
            raise MissionError(f"{source}:{n.start_mark.line + 1}:{n.start_mark.column + 1}: {_dotted(path)}: "
                               f"cannot read value {n.value!r}: {exc}") from None

    return convert(node, (), 0)


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int | float):
        return f"number {value}"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"text {shown!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _schema_message(error: jsonschema.ValidationError, source: str, marks: _Marks) -> str:
    path: _Path = tuple(error.absolute_path)
    v = error.validator
    if v == "required":
        missing = [r for r in error.validator_value if r not in (error.instance or {})]
        return f"{_where(source, marks, path)}: missing required field '{missing[0]}'"
    if v == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        extra = sorted(set(error.instance) - set(allowed))
        return (f"{_where(source, marks, path + (extra[0],), key=True)}: unknown field "
                f"(allowed: {', '.join(allowed)})")
    if v == "dependentRequired":
        for key, needs in error.validator_value.items():
            if key in error.instance:
                for need in needs:
                    if need not in error.instance:
                        return f"{_where(source, marks, path + (key,), key=True)}: '{key}' needs '{need}' too"
    got = _describe(error.instance)
    if v == "type":
        wanted = error.validator_value
        wanted = " or ".join(wanted) if isinstance(wanted, list) else wanted
        article = "an" if str(wanted)[0] in "aeiou" else "a"
        return f"{_where(source, marks, path)}: expected {article} {wanted}, got {got}"
    if v == "enum":
        return f"{_where(source, marks, path)}: expected one of {', '.join(map(str, error.validator_value))}, got {got}"
    if v == "const":
        return f"{_where(source, marks, path)}: expected {error.validator_value!r}, got {got}"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        words = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}[v]
        return f"{_where(source, marks, path)}: expected a number {words} {error.validator_value}, got {got}"
    if v == "minItems":
        return f"{_where(source, marks, path)}: expected at least {error.validator_value} item(s), got none"
    if v == "maxItems":
        return (f"{_where(source, marks, path)}: {len(error.instance)} items; at most {error.validator_value} "
                "are supported")
    return f"{_where(source, marks, path)}: {error.message}"


def _check_finite(value: Any, path: _Path, source: str, marks: _Marks) -> None:
    if isinstance(value, dict):
        for key, child in value.items():
            _check_finite(child, path + (key,), source, marks)
    elif isinstance(value, list):
        for i, child in enumerate(value):
            _check_finite(child, path + (i,), source, marks)
    elif isinstance(value, float) and not math.isfinite(value):
        raise MissionError(f"{_where(source, marks, path)}: expected a finite number, got {value}")


def loads_yaml(text: str, source: str = "<yaml>") -> Mission:
    """Parse and validate a YAML mission.

    :param text: the document
    :param source: file name for error messages
    :raises MissionError: with ``file:line:column: field: what was expected``
    """
    try:
        node = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise MissionError(f"{where}: not valid YAML: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise MissionError(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if node is None:
        raise MissionError(f"{source}: the file is empty (expected a mission with 'version' and 'items')")
    marks = _Marks()
    data = _to_python(node, source, marks)
    if not isinstance(data, dict):
        raise MissionError(f"{_where(source, marks, ())}: expected a mapping with 'version' and 'items', "
                           f"got {_describe(data)}")
    error = jsonschema.exceptions.best_match(_VALIDATOR.iter_errors(data), key=_error_order)
    if error is not None:
        raise MissionError(_schema_message(error, source, marks))
    _check_finite(data, (), source, marks)
    return _build(data, source, marks)


def _error_order(error: jsonschema.ValidationError) -> tuple:
    # earliest place in the file first, then jsonschema's own relevance
    path = tuple(error.absolute_path)
    return (-len(path),) + jsonschema.exceptions.relevance(error)


def _build(data: dict[str, Any], source: str, marks: _Marks) -> Mission:
    try:
        settings = MissionSettings(**(data.get("settings") or {}))
    except (MissionError, TypeError) as exc:
        raise MissionError(f"{_where(source, marks, ('settings',))}: {exc}") from None
    origin = None
    if data.get("origin") is not None:
        o = data["origin"]
        origin = Origin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_amsl_m"]))
    items: list[MissionItem] = []
    for index, raw in enumerate(data["items"]):
        path: _Path = ("items", index)
        try:
            items.append(_build_item(raw, settings))
        except MissionError as exc:
            raise MissionError(f"{_where(source, marks, path)}: {exc}") from None
    mission = Mission(items=items, origin=origin, settings=settings, name=data.get("name"))
    try:
        mission.validate()
    except MissionError as exc:
        raise MissionError(f"{source}: {exc}") from None
    return mission


def _build_item(raw: dict[str, Any], settings: MissionSettings) -> MissionItem:
    kind = ItemKind(raw["type"])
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
    if kind is ItemKind.WAYPOINT and alt is None:
        raise MissionError("a waypoint needs a position (north_m/east_m or lat_deg/lon_deg) or at least alt_m")
    if kind is ItemKind.RTL and alt is not None:
        raise MissionError("rtl takes no position or altitude (ArduPilot's RTL_ALT decides)")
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
    if item.ned_m is not None:
        out["north_m"] = _num(item.ned_m[0])
        out["east_m"] = _num(item.ned_m[1])
        out["alt_m"] = _num(-item.ned_m[2])
    else:
        if item.lat_deg is not None:
            out["lat_deg"] = float(item.lat_deg)
            out["lon_deg"] = float(item.lon_deg)
        if item.kind is not ItemKind.RTL:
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
        return yaml.safe_dump(mapping, default_flow_style=True, sort_keys=False, width=10_000).strip()

    lines = ["# rl-supervisor mission (YAML format version 1; see README, section Missions)",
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
