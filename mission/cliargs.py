"""Command-line argument types shared by every CLI of the project (`mission`, `sim-bridge`, `supervisor`).

Each returns an argparse ``type=`` function whose errors read ``expected a number > 0, got 'x'``, so every
command words a bad number the same way; argparse prefixes the option (``argument --speed: ...``).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _bounds_text(gt: float | None, ge: float | None, le: float | None) -> str:
    parts = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
             f"<= {le:g}" if le is not None else ""]
    return " and ".join(p for p in parts if p)


def number(*, gt: float | None = None, ge: float | None = None, le: float | None = None,
           why: str = "") -> Callable[[str], float]:
    """A finite float within the bounds. :param why: said after the error, e.g. "the gust generator's seed"."""
    bounds = _bounds_text(gt, ge, le)
    expected = f"a number {bounds}".rstrip()
    suffix = f" ({why})" if why else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (math.isfinite(value) and (gt is None or value > gt) and (ge is None or value >= ge)
                and (le is None or value <= le)):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}{suffix}")
        return value

    return parse


def whole_number(*, ge: int | None = None, le: int | None = None, why: str = "",
                 name: str = "a whole number") -> Callable[[str], int]:
    """An int within the bounds. :param name: what it is, e.g. "an id" (then the bounds read ``1..255``)."""
    if name != "a whole number" and ge is not None and le is not None:
        expected = f"{name} {ge}..{le}"
    else:
        expected = f"{name} {_bounds_text(None, ge, le)}".rstrip()
    suffix = f" ({why})" if why else ""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if (ge is not None and value < ge) or (le is not None and value > le):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}{suffix}")
        return value

    return parse


positive = number(gt=0)
non_negative = number(ge=0)
#: A MAVLink system or component id: 1..255 (a uint8; 0 is the broadcast address, nobody's own).
mavlink_id = whole_number(ge=1, le=255, name="an id", why="MAVLink ids are one byte")


WIND_EXPECTED = "expected F@DEG, a force >= 0 N from a heading in degrees (e.g. 5@90)"


def parse_force_from_heading(text: str) -> tuple[float, float]:
    """'F@DEG' -> (force_n, from_heading_deg in [0, 360)): a steady wind force of F newtons coming FROM DEG degrees
    clockwise from north (as SIM_WIND_DIR). :raises ValueError: with :data:`WIND_EXPECTED`"""
    force, sep, heading = text.partition("@")
    try:
        f, h = float(force), float(heading)
    except ValueError:
        f = h = float("nan")
    if not sep or not (math.isfinite(f) and f >= 0 and math.isfinite(h)):
        raise ValueError(WIND_EXPECTED)
    return f, h % 360.0


def wind(text: str) -> tuple[float, float]:
    """argparse type of :func:`parse_force_from_heading`."""
    try:
        return parse_force_from_heading(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def lat_lon_alt(text: str) -> tuple[float, float, float]:
    """``LAT_DEG,LON_DEG,ALT_AMSL_M`` (a home or an origin): latitude within ±90°, longitude within ±180°."""
    try:
        lat, lon, alt = (float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT_DEG,LON_DEG,ALT_AMSL_M, got {text!r}") from None
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"expected LAT_DEG,LON_DEG,ALT_AMSL_M with latitude within +-90 and "
                                         f"longitude within +-180 deg, got {text!r}")
    return lat, lon, alt


def join_negative_coordinates(argv: list[str], option: str) -> list[str]:
    """``OPTION -35.36,149.16,584`` as ``OPTION=-35.36,149.16,584``: argparse takes a value that starts with '-'
    for an option, so a southern or western position would need the '=' form otherwise (mission's --origin,
    sim-bridge's --home)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] == option and i + 1 < len(argv) and argv[i + 1].startswith("-") and "," in argv[i + 1]:
            out.append(f"{option}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


__all__ = ["WIND_EXPECTED", "join_negative_coordinates", "lat_lon_alt", "mavlink_id", "non_negative", "number",
           "parse_force_from_heading", "positive", "whole_number", "wind"]
