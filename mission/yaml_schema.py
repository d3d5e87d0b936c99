"""What a YAML mission document must be: the JSON schema of our format, the one-line message (file:line:column,
field, what was expected) for the first violation in file order, and the numbers check (finite, float32).
"""

from __future__ import annotations

import math
from typing import Any

import jsonschema

from mission.model import MAX_ITEMS, MIN_BOUNDING_BOX_M, AltFrame, ItemKind
from mission.suggest import did_you_mean
from mission.values import MissionError, wire_float
from mission.yaml_events import Marks, Path, describe, located

FORMAT_VERSION = 1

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

VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def schema_message(error: jsonschema.ValidationError, source: str, marks: Marks) -> str:
    path: Path = tuple(error.absolute_path)
    v = error.validator
    if v == "required":
        missing = [r for r in error.validator_value if r not in (error.instance or {})]
        # a misspelled key is both unknown and the missing one: name the key as written
        extra = [k for k in (error.instance or {}) if k not in error.schema.get("properties", {})]
        hint = next((f" ('{k}' is no field: did you mean '{missing[0]}'?)" for k in extra
                     if did_you_mean(k, missing[:1])), "")
        return f"{located(source, marks, path)}: missing required field '{missing[0]}'{hint}"
    if v == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        extra = sorted(set(error.instance) - set(allowed))
        return (f"{located(source, marks, path + (extra[0],), key=True)}: unknown field"
                f"{did_you_mean(extra[0], allowed)} (allowed: {', '.join(allowed)})")
    if v == "dependentRequired":
        for key, needs in error.validator_value.items():
            if key in error.instance:
                for need in needs:
                    if need not in error.instance:
                        return f"{located(source, marks, path + (key,), key=True)}: '{key}' needs '{need}' too"
    got = describe(error.instance)
    if v == "type":
        wanted = error.validator_value
        wanted = " or ".join(wanted) if isinstance(wanted, list) else wanted
        article = "an" if str(wanted)[0] in "aeiou" else "a"
        return f"{located(source, marks, path)}: expected {article} {wanted}, got {got}"
    if v == "enum":
        choices = ", ".join(map(str, error.validator_value))
        return f"{located(source, marks, path)}: expected one of {choices}, got {got}" \
            f"{did_you_mean(error.instance, error.validator_value)}"
    if v == "const":
        return f"{located(source, marks, path)}: expected {error.validator_value!r}, got {got}"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        words = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}[v]
        return f"{located(source, marks, path)}: expected a number {words} {error.validator_value}, got {got}"
    if v == "not" and error.validator_value == {"const": 0}:
        return f"{located(source, marks, path)}: expected a non-zero number (negative = counter-clockwise), got {got}"
    if v == "minItems":
        return f"{located(source, marks, path)}: expected at least {error.validator_value} item(s), got none"
    if v == "maxItems":
        return (f"{located(source, marks, path)}: {len(error.instance)} items; at most {error.validator_value} "
                "are supported")
    return f"{located(source, marks, path)}: {error.message}"


def error_mark(error: jsonschema.ValidationError, marks: Marks) -> tuple[int, int]:
    """Where in the file an error is (the same place its message names)."""
    path: Path = tuple(error.absolute_path)
    if error.validator == "additionalProperties" and isinstance(error.instance, dict):
        extra = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        if extra:
            return marks.at(path + (extra[0],), key=True) or (0, 0)
    if error.validator == "dependentRequired" and isinstance(error.instance, dict):
        keys = [k for k in error.validator_value if k in error.instance]
        if keys:
            return marks.at(path + (keys[0],), key=True) or (0, 0)
    return marks.at(path) or (0, 0)


def irrelevance(error: jsonschema.ValidationError) -> int:
    # at one place, a wrong type says more than the bounds that follow from it
    order = ["type", "enum", "const", "required", "additionalProperties", "dependentRequired"]
    return order.index(error.validator) if error.validator in order else len(order)


def check_numbers(value: Any, path: Path, source: str, marks: Marks) -> None:
    if isinstance(value, dict):
        for key, child in value.items():
            check_numbers(child, path + (key,), source, marks)
    elif isinstance(value, list):
        for i, child in enumerate(value):
            check_numbers(child, path + (i,), source, marks)
    elif isinstance(value, float) and not math.isfinite(value):
        raise MissionError(f"{located(source, marks, path)}: expected a finite number, got {value}")
    elif isinstance(value, int | float) and not isinstance(value, bool):
        try:  # every number of a mission file goes to a float32 (or a smaller) MAVLink field
            wire_float(value, "")
        except MissionError as exc:
            raise MissionError(f"{located(source, marks, path)}{exc}") from None
