"""Asking the autopilot for a flight mode: DO_SET_MODE with its ACK checked, and the modes asked for here.

A HEARTBEAT showing a mode in ``expected`` is our own request, not a pilot's override.
"""

from __future__ import annotations

import asyncio
import logging
import time

from supervisor.flight.reports import Reports
from supervisor.flight.stops import FlightStop
from supervisor.telemetry import COPTER_MODES, mode_name
from supervisor.vehicle import CommandError, Vehicle


class ModeRequests:
    """The mode requests of the flight core.

    :param heartbeat_timeout_s: how long a HEARTBEAT may take to show a mode acknowledged.
    """

    def __init__(self, vehicle: Vehicle, reports: Reports, heartbeat_timeout_s: float) -> None:
        self.vehicle = vehicle
        self.telemetry = vehicle.telemetry
        self.reports = reports
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.expected: set[int] = set()  # modes asked for here: a HEARTBEAT showing one is no override
        self.accepted = False  # a mode asked for after commanding stopped was accepted (reset as a flight starts)

    async def checked(self, mode: str) -> None:
        """DO_SET_MODE with its ACK checked, then wait for a HEARTBEAT that shows the new mode (the ACK
        comes first; until the heartbeat agrees, the old mode would read as a pilot's override).

        :raises CommandError: refused; :raises FlightStop: acknowledged, but never shown."""
        number = COPTER_MODES[mode]
        self.expected.add(number)
        try:
            try:
                await self.vehicle.set_mode(mode)
            except CommandError as exc:  # the ACK names the command, not the mode asked for
                raise CommandError(f"asking for {mode}: {exc}; the vehicle is in {mode_name(self.telemetry.mode)}") \
                    from None
            deadline = time.monotonic() + self.heartbeat_timeout_s
            while self.telemetry.mode != number:
                if time.monotonic() > deadline:
                    raise FlightStop(f"{mode} acknowledged but the autopilot's HEARTBEAT still shows "
                                     f"{mode_name(self.telemetry.mode)}", kind="command_failed")
                await asyncio.sleep(0.01)
        finally:
            self.expected.discard(number)
        self.reports.event("mode_set", mode=mode)

    async def logged(self, mode: str, why: str) -> str:
        """DO_SET_MODE with its ACK checked, reported either way. Returns '' when accepted, else the error."""
        try:
            await self.vehicle.set_mode(mode)
        except CommandError as exc:
            self.reports.report(f"{why}: asking for {mode} failed: {exc}", logging.ERROR)
            return str(exc)
        self.accepted = True
        self.reports.report(f"{why}: asked for {mode} (accepted)", logging.INFO)
        return ""
