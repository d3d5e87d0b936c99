"""The flight's states and the ways a flight stops early (each a ``FlightStop`` with a ``kind`` for the operator).

Also the few MAVLink numbers every room of the flight core shares (GUIDED, STATUSTEXT severities).
"""

from __future__ import annotations

from enum import StrEnum

from supervisor.telemetry import COPTER_MODES

GUIDED = COPTER_MODES["GUIDED"]
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6


class State(StrEnum):
    """IDLE → PREFLIGHT → [TAKEOFF] → FLYING → ENDING → IDLE; FLYING → LINK_LOST → IDLE (see machine.py)."""

    IDLE = "idle"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    FLYING = "flying"
    ENDING = "ending"
    LINK_LOST = "link_lost"
    ABORTING = "aborting"


class FlightStop(Exception):
    """Ends a flight early; ``reason`` is what `supervisor status` reports as the last error."""

    def __init__(self, reason: str, kind: str = "error") -> None:
        super().__init__(reason)
        self.reason = reason
        self.kind = kind


class PreflightError(FlightStop):
    def __init__(self, reason: str, kind: str = "preflight_failed") -> None:
        super().__init__(reason, kind)


class LinkLost(FlightStop):
    pass


class PilotOverride(FlightStop):
    pass


class CorridorBreach(FlightStop):
    pass


class Disarmed(FlightStop):
    pass


class MissionChanged(FlightStop):
    pass


class AuthorityLost(FlightStop):
    """The wind needs more lean than ANGLE_MAX leaves (supervisor.authority): no leg can be flown."""
