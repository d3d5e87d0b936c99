"""The take-off: from the ground to flight.takeoff_alt_m in GUIDED, and home as set again at arming.

Flown only when preflight finds the vehicle landed and flight.takeoff is true.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING

from supervisor.flight.stops import FlightStop
from supervisor.vehicle import CommandError

if TYPE_CHECKING:
    from supervisor.flight.run import FlightRun


async def take_off(run: FlightRun) -> None:
    """GUIDED, arm, MAV_CMD_NAV_TAKEOFF to flight.takeoff_alt_m above home; done at 95 % of it (autopilot clock)."""
    ex, t = run.ex, run.telemetry
    alt = run.settings.flight.takeoff_alt_m
    timeout_s = run.settings.flight.takeoff_timeout_s
    await ex.modes.checked("GUIDED")
    ex.commanding = run.commanded = True  # from here a pilot's mode change is an override
    ex.left_holding = ex.orphan_guided = False  # commanded by this flight now
    await run.vehicle.arm()  # resending ARM is safe: an armed vehicle accepts it again
    run.armed_at = time.monotonic()
    try:
        await run.vehicle.takeoff(alt)
    except CommandError as exc:
        if "no COMMAND_ACK" not in str(exc):
            raise
        ex.report(f"{exc}; watching the altitude instead")
    start_boot = t.position_boot_ms
    home_z = float(t.home_ned_m[2]) if t.home_ned_m is not None else 0.0
    while True:
        await run.next_position()
        if -(t.position_ned_m[2] - home_z) >= 0.95 * alt:
            run.reports.event("takeoff_done", altitude_m=-(t.position_ned_m[2] - home_z))
            return
        if t.position_boot_ms - start_boot > timeout_s * 1000:
            raise FlightStop(f"take-off did not reach {alt:.1f} m within {timeout_s:.0f} s",
                             kind="takeoff_timeout")


async def home_since(run: FlightRun, since: float) -> None:
    """Make sure HOME_POSITION was heard after ``since`` (ArduPilot sets home again at arming): usually the
    stream has brought it during the climb; else ask for it (REQUEST_MESSAGE) and wait a moment."""
    t = run.telemetry
    if t.home_rx > since:
        return
    try:
        await run.vehicle.request_message("HOME_POSITION")
        async with asyncio.timeout(2 * run.vehicle.command_timeout_s):
            while t.home_rx <= since:
                await asyncio.sleep(0.01)
    except (CommandError, TimeoutError) as exc:
        run.ex.report(f"HOME_POSITION not heard since arming ({exc or 'no answer'}): legs planned from the "
                      "home reported before arming")
