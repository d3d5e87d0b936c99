"""The numbers a mission may hold: finite, within what MAVLink's float32 fields carry and what ArduPilot stores,
each refused with a ``MissionError`` naming the field (every mission room checks its values here).
"""

from __future__ import annotations

import math

import numpy as np


class MissionError(ValueError):
    """A mission that is invalid or cannot be converted; the message says where and why."""


#: Largest magnitude MAVLink's float32 fields (param1..4, z) carry; a bigger number is sent as inf (or makes
#: pymavlink's struct.pack raise), so it is refused here, where the file and the field can still be named.
FLOAT32_MAX = 3.4028234663852886e38

#: Largest altitude magnitude (m) ArduPilot can store: AP_Mission keeps ``z * 100`` as an int32 in whole cm.
MAX_ALT_M = (2**31 - 1) / 100.0


def short_repr(value: object) -> str:
    """``repr`` of a value for a one-line message, cut short (a 400-digit number, a long list)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:30]}... ({len(text)} characters)"


def wire_float(value: object, what: str) -> float:
    """``value`` as the float a MAVLink float32 field carries, or a MissionError naming ``what``: not a number,
    not finite, or beyond float32 (a 400-digit integer, 1e308), which pymavlink cannot pack.

    :param value: a number from a file or a caller
    :param what: the field, for the message (``waypoint.alt_m``, ``mission.items[2].params[6]``)
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise MissionError(f"{what} must be a number, got {type(value).__name__} {short_repr(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond any double
        number = None
    if number is not None and not math.isfinite(number):
        raise MissionError(f"{what} must be finite, got {number}")
    if number is None or abs(number) > FLOAT32_MAX:
        shown = short_repr(value) if number is None else f"{number:g}"
        raise MissionError(f"{what}: {shown} is not a finite number MAVLink can carry (float32, at most "
                           f"{FLOAT32_MAX:.3g})")
    return number


def check_finite(value: object, what: str) -> None:
    wire_float(value, what)


def check_alt(value: object, what: str) -> None:
    """An altitude: a float32 on the wire, and whole cm in an int32 in ArduPilot's mission storage."""
    if abs(wire_float(value, what)) > MAX_ALT_M:
        raise MissionError(f"{what}: {float(value):g} m is not an altitude ArduPilot can store (whole cm in an int32: "
                           f"at most {MAX_ALT_M:.0f} m)")


def check_lat_lon(lat_deg: object, lon_deg: object, what: str) -> None:
    check_finite(lat_deg, f"{what} lat_deg")
    check_finite(lon_deg, f"{what} lon_deg")
    if not -90.0 <= float(lat_deg) <= 90.0:
        raise MissionError(f"{what}: latitude {lat_deg} deg is outside [-90, 90]")
    if not -180.0 <= float(lon_deg) <= 180.0:
        raise MissionError(f"{what}: longitude {lon_deg} deg is outside [-180, 180]")
