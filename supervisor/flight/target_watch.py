"""The GUIDED-target watch: is the autopilot's POSITION_TARGET_LOCAL_NED still one of our setpoints?

``TargetWatch.verdict`` answers at each target report: None (ours, or too early to tell) or the stop to make.
"""

from __future__ import annotations

import asyncio
import time

from supervisor.flight.stops import FlightStop, PilotOverride
from supervisor.telemetry import Telemetry
from supervisor.vehicle import SentSetpoint, Vehicle

# GUID_OPTIONS bit 6 WPNavUsedForPosControl: position targets go to WPNav, POSITION_TARGET_LOCAL_NED does not show them
GUID_OPTION_WPNAV_FOR_POSITION = 64
# a GUIDED target (POSITION_TARGET_LOCAL_NED) this far from every recent setpoint of ours is someone else's
FOREIGN_TARGET_TOLERANCE_M = 0.05
# autopilot seconds since the autopilot had the first setpoint after the one its target still shows (or the
# flight's first, when none was ever shown): it does not take them
UNFOLLOWED_S = 1.5


def is_position_target(type_mask: int) -> bool:
    """A POSITION_TARGET_LOCAL_NED type_mask of a position target: position used, velocity ignored."""
    return (type_mask & 0x07) == 0 and (type_mask & 0x38) == 0x38


class TargetWatch:
    """One flight's view of the autopilot's GUIDED target against the setpoints sent.

    :param usable: preflight found POSITION_TARGET_LOCAL_NED usable for it (GUID_OPTIONS); off, no verdicts.
    :param setpoints_at_start: how many setpoints had been sent when the flight began.
    """

    def __init__(self, telemetry: Telemetry, vehicle: Vehicle, setpoints_at_start: int = 0,
                 usable: bool = False) -> None:
        self.telemetry = telemetry
        self.vehicle = vehicle
        self.usable = usable
        self.setpoints_at_start = setpoints_at_start
        # the number (Vehicle.recent_setpoints) of our latest setpoint the autopilot reported as its GUIDED
        # target this flight (0 = none yet)
        self.synced = 0

    def verdict(self, where: str) -> FlightStop | None:
        """The autopilot's GUIDED target just reported, judged: None while it is ours (or cannot be told yet),
        else the stop. Not ours: a GCS's "fly to here" (DO_REPOSITION, a GUIDED MISSION_ITEM, its own
        SET_POSITION_TARGET) or a second supervisor commands the vehicle, and the mode stays GUIDED, so no
        HEARTBEAT shows it; streaming on would overwrite the pilot's target at every setpoint."""
        sent = self.vehicle.recent_setpoints
        if not (self.usable and sent and sent[-1].number > self.setpoints_at_start):
            return None
        # ours: one of our setpoints, not older than the last one the autopilot showed (a target that goes back
        # to an older setpoint of ours was sent by someone else)
        shown = self.shown(max(self.synced, self.setpoints_at_start + 1))
        what = self.what()
        if shown:
            self.synced = shown
            newer = next((e for e in sent if e.number > shown), None)  # newer, different setpoints: none taken?
            waited_ms = self._untaken_ms(newer) if newer is not None else None
            if waited_ms is not None and waited_ms >= UNFOLLOWED_S * 1000:
                return FlightStop(f"the autopilot's GUIDED target ({what}) is still the daemon's setpoint of "
                                  f"{sent[-1].number - shown} setpoints ago during {where}: it has not "
                                  f"taken the newer ones for {waited_ms / 1000:.1f} s (a link that drops them, "
                                  "a fence?); commanding stopped", kind="not_followed")
            return None
        if not self.synced:  # GUIDED's own start target, until our first setpoint takes over ...
            first = next(e for e in sent if e.number > self.setpoints_at_start)
            waited_ms = self._untaken_ms(first)
            if waited_ms is not None and waited_ms >= UNFOLLOWED_S * 1000:  # ... which it should have by now
                return FlightStop(f"the autopilot's GUIDED target ({what}) never showed the daemon's setpoints "
                                  f"({sent[-1].number - self.setpoints_at_start} sent over "
                                  f"{waited_ms / 1000:.1f} s) during {where}: it does not take them "
                                  "(another controller, or a link that drops them?); commanding stopped",
                                  kind="not_followed")
            return None
        # once ours, ArduPilot's target changes only when someone sends one: our next setpoint would erase
        # the other controller's at once, so the first report of it is the moment to stand down
        return PilotOverride(f"pilot override: the autopilot's GUIDED target ({what}) is not the daemon's "
                             f"setpoint, during {where}: another controller (a GCS's fly-to, a second "
                             "supervisor?) commands the vehicle; commanding stopped", kind="override")

    def shown(self, oldest: int) -> int:
        """The number (>= ``oldest``) of the newest of our recent setpoints that the autopilot's GUIDED target
        shows, 0 for none."""
        t = self.telemetry
        if not is_position_target(t.target_type_mask):
            return 0
        target = t.target_ned_m
        tx, ty, tz = float(target[0]), float(target[1]), float(target[2])
        tol = FOREIGN_TARGET_TOLERANCE_M
        for e in reversed(self.vehicle.recent_setpoints):
            if e.number < oldest:
                break
            if abs(tx - e.north_m) <= tol and abs(ty - e.east_m) <= tol and abs(tz - e.down_m) <= tol:
                return e.number
        return 0

    def _untaken_ms(self, sent: SentSetpoint) -> float | None:
        """Autopilot milliseconds from when the autopilot had ``sent`` (its TIMESYNC answer) to the target report
        just read; None while that cannot be told. Both ends are the autopilot's clock, so a daemon or a link
        that is late with telemetry (a busy companion computer, a simulator at a speed-up, a queueing radio)
        judges what the autopilot did, not its own delay. Without the answer (an autopilot that does not answer
        TIMESYNC, an uplink that drops everything) it counts from the sending, once UNFOLLOWED_S of wall time
        has passed as well."""
        now_ms = self.telemetry.target_boot_ms
        if sent.processed_ms is not None:
            return now_ms - sent.processed_ms
        if time.monotonic() - sent.sent_s >= UNFOLLOWED_S:
            return now_ms - sent.boot_ms
        return None

    def what(self) -> str:
        """The autopilot's GUIDED target, described for a report."""
        t = self.telemetry
        if is_position_target(t.target_type_mask):
            return f"position {[round(float(v), 2) for v in t.target_ned_m]} m"
        return f"type_mask 0x{t.target_type_mask:04X}, not a position target"

    async def foreign_since(self, since: float) -> str:
        """The autopilot's GUIDED target as reported after ``since``, described, when it is none of this
        flight's setpoints (another controller took over); '' when it is ours, or unknown (an autopilot that
        never reported our setpoints as its target this flight is not waited for)."""
        t = self.telemetry
        if not (self.usable and self.synced):  # no report ever showed our setpoints: nothing to compare with
            return ""
        try:
            async with asyncio.timeout(1.0):  # POSITION_TARGET_LOCAL_NED comes at the telemetry rate in GUIDED
                while t.target_rx < since:
                    await asyncio.sleep(0.02)
        except TimeoutError:
            return ""
        return "" if self.shown(self.setpoints_at_start + 1) else self.what()
