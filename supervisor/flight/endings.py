"""How a flight ends: the end action after the last leg, the wait for a lost link to return, and what the
ground station is told when a stopped flight leaves the vehicle holding in GUIDED.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from mission.model import ItemKind, Mission
from supervisor.flight.stops import GUIDED, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING, PilotOverride, State
from supervisor.telemetry import COPTER_MODES, mode_name

if TYPE_CHECKING:
    from supervisor.flight.run import FlightRun


def end_mode(mission: Mission | None, end_action: str) -> str:
    """The mode the flight ends in: the mission's own ending (LAND, RTL, an unlimited loiter's HOLD), else
    ``flight.end_action`` (upper case; "HOLD" = stay in GUIDED at the last waypoint)."""
    end = mission.path_end() if mission is not None else None
    last = end.kind if end is not None else None  # the item that ended the path, not the list's last
    if last is ItemKind.LAND:
        return "LAND"
    if last is ItemKind.RTL:
        return "RTL"
    if mission is not None and any(item.kind is ItemKind.LOITER_UNLIM for item in mission.items):
        # NAV_LOITER_UNLIM (the last navigation item: mission.legs.flight_refusal) holds there for ever, as
        # AUTO does without sticks; LOITER mode would follow the throttle stick instead
        return "HOLD"
    return end_action.upper()


async def end_action(run: FlightRun) -> None:
    """After the last leg: hold the last waypoint, or ask for the end mode (never against a pilot's mode)."""
    ex = run.ex
    mode = end_mode(run.mission, run.settings.flight.end_action)
    if run.telemetry.mode != GUIDED:  # the pilot took over as the last leg ended: never fight the pilot
        raise PilotOverride(f"pilot override as the mission ended: mode is {mode_name(run.telemetry.mode)}; "
                            f"end action {mode} not commanded", kind="override")
    if mode == "HOLD":
        hold_last_waypoint(run)
        return
    ex.modes.expected.add(COPTER_MODES[mode])
    try:
        await ex.modes.checked(mode)
    finally:
        ex.modes.expected.discard(COPTER_MODES[mode])
    run.reports.event("end_action", mode=mode)


def hold_last_waypoint(run: FlightRun) -> None:
    """End action "hold": GUIDED keeps a position target for ever, with no stick input, so the last leg's
    waypoint (not the policy's last offset setpoint) is sent once more and the vehicle is left there. The
    ground station is told, since a hover in GUIDED looks like the companion still flying; `supervisor
    abort` then asks for BRAKE."""
    target = np.asarray(run.legs[-1].target_ned_m, float)
    run.vehicle.send_position_target(target, run.yaw_hold_rad, run.telemetry.position_boot_ms)
    run.vehicle.send_statustext(MAV_SEVERITY_INFO, "RL supervisor done: GUIDED holds the last waypoint")
    run.ex.left_holding = True
    run.reports.event("end_action", mode="GUIDED", hold_ned_m=target)


async def on_authority_lost(run: FlightRun) -> None:
    """Beyond authority: ask for ``flight.on_authority_lost`` (ACK checked; "hold" keeps GUIDED at the current
    position) and tell the ground station why, since the vehicle is about to do something nobody asked for."""
    ex, t = run.ex, run.telemetry
    choice = run.settings.flight.on_authority_lost
    if choice == "hold":
        here = np.asarray(t.position_ned_m, float)
        run.vehicle.send_position_target(here, run.yaw_hold_rad, t.position_boot_ms)
        run.reports.event("authority_lost", mode="GUIDED", hold_ned_m=here)
        ex.last_error += "; holding in GUIDED where it is"
        return  # tell_the_pilot says "RL supervisor off (authority_lost): GUIDED holds"
    mode = choice.upper()
    error = await ex.modes.logged(mode, why="beyond authority")
    run.reports.event("authority_lost", mode=mode, error=error)
    ex.last_error += f"; asked for {mode}" + (f", refused: {error}" if error else " (accepted)")
    if error:  # GUIDED holds, and tell_the_pilot says so
        return
    run.vehicle.send_statustext(MAV_SEVERITY_WARNING, f"RL sup: wind beyond ANGLE_MAX, {mode}")


async def after_link_loss(run: FlightRun) -> None:
    """Wait for the link to come back, then ask for BRAKE/LOITER — unless the pilot already took over."""
    ex, t = run.ex, run.telemetry
    ex.lost_at = time.monotonic()
    ex.set_state(State.LINK_LOST, ex.last_error)
    timeout_s = run.settings.flight.telemetry_timeout_s
    hb_timeout = run.settings.link.heartbeat_timeout_s
    # fresh heartbeat AND fresh position: the vehicle is talking to us again. A fresh heartbeat alone
    # (the position estimate still missing) is enough to see that the pilot or a failsafe took over.
    heartbeats_at_loss = t.counts["HEARTBEAT"]
    reboots_at_loss = t.reboots
    lost_since = time.monotonic() - timeout_s
    said_position = False

    def operator_waiting() -> bool:
        """An abort/land asked for during the loss, and the autopilot has been heard since: send it now, even
        without a position (a position estimate that never returns must not hold it back)."""
        return bool(ex.link_return_mode) and t.heartbeat_rx > ex.link_return_asked_at

    def back() -> bool:  # heard again, and either a position or a reason to act without one
        return t.heartbeat_fresh(hb_timeout) and (t.state_fresh(timeout_s) or t.mode != GUIDED or not t.armed
                                                  or operator_waiting())

    while True:
        if not said_position and t.counts["HEARTBEAT"] - heartbeats_at_loss >= 2 and not t.state_fresh(timeout_s):
            # HEARTBEATs for a second and more, but no position: the link is up, the position estimate is not
            said_position = True
            unusable = t.age_s(t.position_unusable_rx) <= timeout_s  # they come, but not finite
            text = ("position estimate lost: the autopilot's HEARTBEAT continues without "
                    f"{'a finite ' if unusable else ''}LOCAL_POSITION_NED "
                    f"(GPS/EKF failure?){ex.autopilot_says(lost_since)}")
            ex.report(text)
            ex.last_error += f"; {text}"
        if back():
            ex.heartbeat_event.clear()
            try:  # a HEARTBEAT that arrived after the link came back: the mode as it is now
                async with asyncio.timeout(hb_timeout):
                    await ex.heartbeat_event.wait()
            except TimeoutError:
                pass
            if back():
                break
        await asyncio.sleep(0.02)
    try:  # an ATTITUDE from the autopilot as it is now: its clock tells whether it rebooted meanwhile
        back_at = time.monotonic()
        async with asyncio.timeout(hb_timeout):
            while t.attitude_rx < back_at - timeout_s:
                await asyncio.sleep(0.02)
    except TimeoutError:
        pass
    if t.reboots != reboots_at_loss:
        ex.report("the autopilot rebooted while the link was down (its clock started again)")
        ex.last_error += "; the autopilot rebooted"
    if t.mode != GUIDED or not t.armed:
        what = mode_name(t.mode) + ("" if t.armed else ", disarmed")
        ex.report(f"vehicle in {what}{ex.autopilot_says(lost_since)}: left alone", logging.INFO)
        ex.last_error += f"; vehicle in {what}: left alone"
        return
    foreign = "" if ex.link_return_mode else await run.watch.foreign_since(back_at)
    if foreign:  # a GCS's fly-to (or another supervisor) flies the vehicle in GUIDED now: never fight it
        ex.report(f"the autopilot's GUIDED target ({foreign}) is not the daemon's: another controller flies "
                  "the vehicle; left alone", logging.INFO)
        ex.last_error += "; another controller's GUIDED target: left alone"
        return
    mode = ex.link_return_mode or run.settings.flight.on_link_return.upper()
    error = await ex.modes.logged(mode, why="link back after loss")
    ex.last_error += f"; link back, asked for {mode}" + (f", refused: {error}" if error else "")


def tell_the_pilot(run: FlightRun, outcome: str) -> None:
    """A flight that stopped commanding and left the vehicle armed in GUIDED (SIGTERM, an internal error, a
    leg timeout, a refused BRAKE...) says so to the ground station: GUIDED holds the last position target
    for ever, and from the GCS that hover looks like the companion still flying. Not after an override, a
    disarm or an operator's abort/land (they know), nor once a mode was asked for and accepted."""
    ex, t = run.ex, run.telemetry
    # an operator's abort/land that cancelled the flight while it was handling another end (a lost link, a
    # corridor breach) asks for its mode itself, right after this: the outcome names the other end
    operator = ex.stop_reason is not None and ex.stop_reason.kind == "abort"
    if (not run.commanded or outcome in ("completed", "override", "disarmed", "abort") or ex.modes.accepted
            or operator or not t.armed or t.mode != GUIDED):
        return
    text = f"RL supervisor off ({outcome}): GUIDED holds"
    run.vehicle.send_statustext(MAV_SEVERITY_WARNING, text)
    ex.left_holding = True
    ex.report(f"told the ground station: {text!r}", logging.INFO)
