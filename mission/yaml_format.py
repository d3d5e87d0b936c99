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

import math
import re
from typing import Any

import jsonschema
import yaml
from yaml.constructor import ConstructorError, SafeConstructor

from mission.model import (
    MAX_ITEMS,
    MIN_BOUNDING_BOX_M,
    AltFrame,
    ItemKind,
    Mission,
    MissionError,
    MissionItem,
    MissionSettings,
    Origin,
    short_repr,
    wire_float,
)
from mission.suggest import did_you_mean

FORMAT_VERSION = 1
#: A YAML document with more nodes (keys and values, aliases counted in full) than this is refused while
#: it is being read (alias bombs, absurd files): a 10 000-item mission with every field needs ~ 250 000.
MAX_NODES = 300_000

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
    "loiter_radius_m": {"type": "number", "not": {"const": 0}},  # negative = counter-clockwise
    "command": {"type": "integer", "minimum": 0, "maximum": 65535},  # a 'command' item's MAV_CMD
    "frame": {"type": "integer", "minimum": 0, "maximum": 255},  # its MAV_FRAME (default 2, MISSION)
    "params": {"type": "array", "minItems": 7, "maxItems": 7, "items": _NUMBER},  # param1..4, x, y, z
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
                "bounding_box_m": {"type": "number", "minimum": MIN_BOUNDING_BOX_M},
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


class _Resolver(yaml.resolver.Resolver):
    """PyYAML's YAML 1.1 resolver, plus the floats YAML 1.2 (and JSON) write without a dot or an exponent sign:
    YAML 1.1 reads ``1e10``, ``5e-1`` or ``1.5e3`` as text, so ``hold_s: 1e3`` was "expected a number, got text"."""


_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))

class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper with the reader's extra float resolver, so a text the reader would take for a number
    (a name ``1e3``) is written quoted and reads back as that text."""


_Dumper.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))

_STANDARD_SCALAR_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "timestamp")}


def _parse_events(text: str, source: str, marks: _Marks) -> tuple[bool, Any]:
    """Build Python values straight from the YAML event stream, recording marks, with a node budget.

    Working on events (not yaml.compose) lets a hostile or absurd file be refused after MAX_NODES nodes
    instead of after building millions of node objects. Only the standard tags are accepted.
    Returns (found_a_document, value).
    """
    resolver = _Resolver()
    constructor = SafeConstructor()
    events = yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    anchors: dict[str, tuple[Any, int]] = {}
    budget = [MAX_NODES]

    def at(event: yaml.Event) -> str:
        return f"{source}:{event.start_mark.line + 1}:{event.start_mark.column + 1}"

    def spend(count: int) -> None:
        budget[0] -= count
        if budget[0] < 0:
            raise MissionError(f"{source}: the YAML document has more than {MAX_NODES} nodes; refusing it")

    def node(event: yaml.Event, path: _Path, depth: int) -> tuple[Any, int]:
        if depth > 20:
            raise MissionError(f"{at(event)}: nesting deeper than 20 levels")
        marks.values[path] = (event.start_mark.line + 1, event.start_mark.column + 1)
        if isinstance(event, yaml.AliasEvent):
            if event.anchor not in anchors:
                raise MissionError(f"{at(event)}: {_dotted(path)}: unknown alias *{event.anchor}")
            value, count = anchors[event.anchor]
            spend(count)
            return value, count
        spend(1)
        count = 1
        if isinstance(event, yaml.ScalarEvent):
            tag = event.tag
            if tag is None or tag == "!":
                tag = resolver.resolve(yaml.ScalarNode, event.value, event.implicit)
            if tag not in _STANDARD_SCALAR_TAGS:
                raise MissionError(f"{at(event)}: {_dotted(path)}: unsupported YAML tag {tag}")
            scalar = yaml.ScalarNode(tag, event.value, event.start_mark, event.end_mark, event.style)
            try:
                value = constructor.construct_object(scalar)
            except (ConstructorError, ValueError, OverflowError) as exc:
                reason = getattr(exc, "problem", None) or str(exc).splitlines()[0]
                raise MissionError(f"{at(event)}: {_dotted(path)}: cannot read value {event.value!r}: "
                                   f"{reason}") from None
        elif isinstance(event, yaml.SequenceStartEvent):
            if event.tag not in (None, "!", "tag:yaml.org,2002:seq"):
                raise MissionError(f"{at(event)}: {_dotted(path)}: unsupported YAML tag {event.tag}")
            value = []
            while not isinstance(child := next(events), yaml.SequenceEndEvent):
                if path == ("items",) and len(value) >= MAX_ITEMS:
                    raise MissionError(f"{at(child)}: items: more than {MAX_ITEMS} items; at most {MAX_ITEMS} are "
                                       "supported (ArduPilot's mission storage is finite)")
                item, n = node(child, path + (len(value),), depth + 1)
                value.append(item)
                count += n
        elif isinstance(event, yaml.MappingStartEvent):
            if event.tag not in (None, "!", "tag:yaml.org,2002:map"):
                raise MissionError(f"{at(event)}: {_dotted(path)}: unsupported YAML tag {event.tag}")
            value = {}
            while not isinstance(key_event := next(events), yaml.MappingEndEvent):
                if not isinstance(key_event, yaml.ScalarEvent):
                    raise MissionError(f"{at(key_event)}: {_dotted(path)}: mapping keys must be plain words")
                key = key_event.value
                key_path = path + (key,)
                if key in value:
                    raise MissionError(f"{at(key_event)}: {_dotted(key_path)}: duplicate key '{key}'")
                marks.keys[key_path] = (key_event.start_mark.line + 1, key_event.start_mark.column + 1)
                spend(1)
                item, n = node(next(events), key_path, depth + 1)
                value[key] = item
                count += n + 1
        else:
            raise MissionError(f"{at(event)}: unexpected YAML event {type(event).__name__}")
        anchor = getattr(event, "anchor", None)
        if anchor:
            anchors[anchor] = (value, count)
        return value, count

    found = False
    result: Any = None
    for event in events:
        if isinstance(event, yaml.DocumentStartEvent):
            if found:
                raise MissionError(f"{at(event)}: more than one YAML document; a mission file holds one")
            found = True
            result, _ = node(next(events), (), 0)
    return found, result


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int | float):
        return f"number {short_repr(value)}"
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
        # a misspelled key is both unknown and the missing one: name the key as written
        extra = [k for k in (error.instance or {}) if k not in error.schema.get("properties", {})]
        hint = next((f" ('{k}' is no field: did you mean '{missing[0]}'?)" for k in extra
                     if did_you_mean(k, missing[:1])), "")
        return f"{_where(source, marks, path)}: missing required field '{missing[0]}'{hint}"
    if v == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        extra = sorted(set(error.instance) - set(allowed))
        return (f"{_where(source, marks, path + (extra[0],), key=True)}: unknown field"
                f"{did_you_mean(extra[0], allowed)} (allowed: {', '.join(allowed)})")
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
        return (f"{_where(source, marks, path)}: expected one of {', '.join(map(str, error.validator_value))}, "
                f"got {got}{did_you_mean(error.instance, error.validator_value)}")
    if v == "const":
        return f"{_where(source, marks, path)}: expected {error.validator_value!r}, got {got}"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        words = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}[v]
        return f"{_where(source, marks, path)}: expected a number {words} {error.validator_value}, got {got}"
    if v == "not" and error.validator_value == {"const": 0}:
        return f"{_where(source, marks, path)}: expected a non-zero number (negative = counter-clockwise), got {got}"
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
    elif isinstance(value, int | float) and not isinstance(value, bool):
        try:  # every number of a mission file goes to a float32 (or a smaller) MAVLink field
            wire_float(value, "")
        except MissionError as exc:
            raise MissionError(f"{_where(source, marks, path)}{exc}") from None


def loads_yaml(text: str, source: str = "<yaml>") -> Mission:
    """Parse and validate a YAML mission.

    :param text: the document
    :param source: file name for error messages
    :raises MissionError: with ``file:line:column: field: what was expected``
    """
    marks = _Marks()
    try:
        found, data = _parse_events(text, source, marks)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise MissionError(f"{where}: not valid YAML: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise MissionError(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not found:
        raise MissionError(f"{source}: the file is empty (expected a mission with 'version' and 'items')")
    if not isinstance(data, dict):
        raise MissionError(f"{_where(source, marks, ())}: expected a mapping with 'version' and 'items', "
                           f"got {_describe(data)}")
    errors = list(_VALIDATOR.iter_errors(data))
    if errors:
        # the first problem in file order (what someone fixing the file top-down wants), most relevant first
        first = min(errors, key=lambda e: (_error_mark(e, marks), _irrelevance(e)))
        raise MissionError(_schema_message(first, source, marks))
    _check_finite(data, (), source, marks)
    return _build(data, source, marks)


def _error_mark(error: jsonschema.ValidationError, marks: _Marks) -> tuple[int, int]:
    """Where in the file an error is (the same place its message names)."""
    path: _Path = tuple(error.absolute_path)
    if error.validator == "additionalProperties" and isinstance(error.instance, dict):
        extra = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        if extra:
            return marks.at(path + (extra[0],), key=True) or (0, 0)
    if error.validator == "dependentRequired" and isinstance(error.instance, dict):
        keys = [k for k in error.validator_value if k in error.instance]
        if keys:
            return marks.at(path + (keys[0],), key=True) or (0, 0)
    return marks.at(path) or (0, 0)


def _irrelevance(error: jsonschema.ValidationError) -> int:
    # at one place, a wrong type says more than the bounds that follow from it
    order = ["type", "enum", "const", "required", "additionalProperties", "dependentRequired"]
    return order.index(error.validator) if error.validator in order else len(order)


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
