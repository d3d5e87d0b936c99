"""The safe YAML reader under our mission format: plain values straight from the event stream, with the
file:line:column of every value and key, a node budget against alias bombs, and the standard tags only.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.constructor import ConstructorError, SafeConstructor

from mission.model import MAX_ITEMS
from mission.values import MissionError, short_repr

#: A YAML document with more nodes (keys and values, aliases counted in full) than this is refused while
#: it is being read (alias bombs, absurd files): a 10 000-item mission with every field needs ~ 250 000.
MAX_NODES = 300_000
Path = tuple[str | int, ...]
#: The floats YAML 1.2 (and JSON) write without a dot or an exponent sign, which YAML 1.1 (PyYAML) reads as text.
YAML12_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$")
YAML12_FLOAT_FIRST = list("-+0123456789.")


class Marks:
    """Line/column (1-based) of every value and every mapping key, by path."""

    def __init__(self) -> None:
        self.values: dict[Path, tuple[int, int]] = {}
        self.keys: dict[Path, tuple[int, int]] = {}

    def at(self, path: Path, key: bool = False) -> tuple[int, int] | None:
        table = self.keys if key else self.values
        while True:
            if path in table:
                return table[path]
            if not path:
                return None
            path = path[:-1]
            table = self.values


def located(source: str, marks: Marks, path: Path, key: bool = False) -> str:
    mark = marks.at(path, key)
    location = f"{source}:{mark[0]}:{mark[1]}" if mark else source
    return f"{location}: {dotted(path)}" if path else location


def dotted(path: Path) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


class _Resolver(yaml.resolver.Resolver):
    """PyYAML's YAML 1.1 resolver, plus the floats YAML 1.2 (and JSON) write without a dot or an exponent sign:
    YAML 1.1 reads ``1e10``, ``5e-1`` or ``1.5e3`` as text, so ``hold_s: 1e3`` was "expected a number, got text"."""


_Resolver.add_implicit_resolver("tag:yaml.org,2002:float", YAML12_FLOAT, YAML12_FLOAT_FIRST)

_STANDARD_SCALAR_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "timestamp")}


def parse_events(text: str, source: str, marks: Marks) -> tuple[bool, Any]:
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

    def node(event: yaml.Event, path: Path, depth: int) -> tuple[Any, int]:
        if depth > 20:
            raise MissionError(f"{at(event)}: nesting deeper than 20 levels")
        marks.values[path] = (event.start_mark.line + 1, event.start_mark.column + 1)
        if isinstance(event, yaml.AliasEvent):
            if event.anchor not in anchors:
                raise MissionError(f"{at(event)}: {dotted(path)}: unknown alias *{event.anchor}")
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
                raise MissionError(f"{at(event)}: {dotted(path)}: unsupported YAML tag {tag}")
            scalar = yaml.ScalarNode(tag, event.value, event.start_mark, event.end_mark, event.style)
            try:
                value = constructor.construct_object(scalar)
            except (ConstructorError, ValueError, OverflowError) as exc:
                reason = getattr(exc, "problem", None) or str(exc).splitlines()[0]
                raise MissionError(f"{at(event)}: {dotted(path)}: cannot read value {event.value!r}: "
                                   f"{reason}") from None
        elif isinstance(event, yaml.SequenceStartEvent):
            if event.tag not in (None, "!", "tag:yaml.org,2002:seq"):
                raise MissionError(f"{at(event)}: {dotted(path)}: unsupported YAML tag {event.tag}")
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
                raise MissionError(f"{at(event)}: {dotted(path)}: unsupported YAML tag {event.tag}")
            value = {}
            while not isinstance(key_event := next(events), yaml.MappingEndEvent):
                if not isinstance(key_event, yaml.ScalarEvent):
                    raise MissionError(f"{at(key_event)}: {dotted(path)}: mapping keys must be plain words")
                key = key_event.value
                key_path = path + (key,)
                if key in value:
                    raise MissionError(f"{at(key_event)}: {dotted(key_path)}: duplicate key '{key}'")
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


def describe(value: Any) -> str:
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
