"""The flight executor: an explicit state machine that flies the autopilot's mission leg by leg in GUIDED.

    IDLE → PREFLIGHT → [TAKEOFF, if configured and landed] → FLYING (legs) → ENDING (hold/BRAKE/LOITER/LAND/RTL) → IDLE
    any state → abort → IDLE;   FLYING with stale telemetry → LINK_LOST → (link back: BRAKE/LOITER) → IDLE

Setpoints are paced by the autopilot's clock (``time_boot_ms`` of LOCAL_POSITION_NED), so a simulator at a
speed-up is flown correctly, while staleness is judged on the wall clock. Every setpoint passes
``guard.guard_setpoint``. The executor never fights the pilot: a mode change away from GUIDED that it did
not ask for stops all commanding at once, and nothing resumes on its own.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import re
import time
from collections.abc import Awaitable, Callable
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.authority import AuthorityLimits, AuthorityMonitor, angle_max_rad
from supervisor.config import Config
from supervisor.flightlog import FlightLog, prune
from supervisor.guard import GuardLimits, guard_setpoint
from supervisor.policy import Contract, NumpyPolicy, build_observation, setpoint_from_action
from supervisor.telemetry import COPTER_MODES, Telemetry, mode_name
from supervisor.vehicle import CommandError, SentSetpoint, Vehicle

log = logging.getLogger("supervisor.executor")

GUIDED = COPTER_MODES["GUIDED"]
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
MAV_STATE_CRITICAL = 5  # HEARTBEAT system_status from here up: a failsafe, an emergency, termination
MAV_STATE_NAMES = {5: "CRITICAL", 6: "EMERGENCY", 7: "POWEROFF", 8: "FLIGHT_TERMINATION"}
# LOCAL_POSITION_NED up to this much older than the last one used is a late duplicate; further back is a reboot
REORDER_TOLERANCE_MS = 1000
# GUID_OPTIONS bit 6 WPNavUsedForPosControl: position targets go to WPNav, POSITION_TARGET_LOCAL_NED does not show them
GUID_OPTION_WPNAV_FOR_POSITION = 64
# a GUIDED target (POSITION_TARGET_LOCAL_NED) this far from every recent setpoint of ours is someone else's
FOREIGN_TARGET_TOLERANCE_M = 0.05
# a setpoint report (policy fallback, guard intervention) said again within this many wall seconds is counted,
# not logged: a policy failing at every setpoint would write 3 warnings a second and push every other report
# out of `supervisor status`
REPEAT_REPORT_S = 10.0
# autopilot seconds since the autopilot had the first setpoint after the one its target still shows (or the
# flight's first, when none was ever shown): it does not take them
UNFOLLOWED_S = 1.5
# parameters the autopilot learns in flight and saves itself: not gains a policy was trained with, and never
# equal to the trained value for long (MOT_THST_HOVER, learned with MOT_HOVER_LEARN 2 by default, went 0.39 →
# 0.36 within one SITL flight), so comparing them would make gain_mismatch: refuse refuse every real vehicle
LEARNED_PARAMS = frozenset({"MOT_THST_HOVER"})
# the lowest RC3 (µs) inside ArduCopter's throttle deadband with its defaults (RC3_MIN 1000, RC3_MAX 2000, RC3_DZ
# 30, THR_DZ 100: mid-stick ± THR_DZ, get_pilot_desired_climb_rate): below it LOITER, ALT_HOLD and POSHOLD
# descend, at PILOT_SPEED_DN with the stick at its minimum
THROTTLE_HOLD_MIN_PWM = 1403
# the flight settings that may ask for a mode, and so for LOITER
LOITER_KEYS = ("end_action", "abort_mode", "on_link_return", "on_corridor_breach")


def _is_position_target(type_mask: int) -> bool:
    """A POSITION_TARGET_LOCAL_NED type_mask of a position target: position used, velocity ignored."""
    return (type_mask & 0x07) == 0 and (type_mask & 0x38) == 0x38


class State(StrEnum):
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


class AuthorityLost(FlightStop):
    """The wind needs more lean than ANGLE_MAX leaves (supervisor.authority): no leg can be flown."""


class MissionChanged(FlightStop):
    pass


class Executor:
    """Flies flights on request.

    :param config: the validated configuration.
    :param vehicle: the vehicle API (commands, setpoints).
    :param policy: the loaded policy, or None for the PID-only baseline.
    :param contract: the contract setpoints follow (the policy's, or the configuration's without one).
    :param mission_loader: ``async (timeout_s) -> Mission`` (downloads the mission from the autopilot, giving up
        after ``timeout_s``: the preflight deadline bounds the transfer itself, not only the wait for it).
    :param on_state: called with a status line whenever the state changes (sd_notify STATUS).
    """

    def __init__(self, config: Config, vehicle: Vehicle, policy: NumpyPolicy | None, contract: Contract,
                 mission_loader: Callable[[float], Awaitable[Any]] | None = None,
                 on_state: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.flight_cfg = config.flight
        self.vehicle = vehicle
        self.telemetry: Telemetry = vehicle.telemetry
        self.policy = policy
        self.contract = contract
        self.mission_loader = mission_loader
        self.on_state = on_state
        self.state = State.IDLE
        self.legs: list[Any] = []
        self.leg_index = -1
        self.last_error = ""
        self.last_outcome = ""
        self.flights = 0
        self.events: list[str] = []
        self.flight_log: FlightLog | None = None
        self.use_policy = policy is not None
        self._commanding = False
        self._expected_modes: set[int] = set()
        self._task: asyncio.Task[None] | None = None
        self._stop_reason: FlightStop | None = None
        self._position_event = asyncio.Event()
        self._heartbeat_event = asyncio.Event()
        self._telemetry_count = 0
        self._position_seen = False
        self._armed_seen = False  # the HEARTBEAT showed the vehicle armed while we were commanding
        self._link_return_mode = ""  # set by an abort during a lost link: the mode to ask for when it returns
        self._commanded = False
        self._mode_set_at_end = False
        self._link_return_asked_at = 0.0
        self._lost_at = 0.0  # when the current link loss was declared
        self._mode_lock = asyncio.Lock()  # one abort/land at a time: exactly one mode request each
        self._left_holding = False  # the last flight ended with "RL supervisor off (...): GUIDED holds"
        # the mission items the autopilot held when this flight downloaded its mission (MISSION_COUNT, home
        # excluded, as MISSION_CURRENT.total counts them), and when: None = nothing to compare with
        self._mission_total: int | None = None
        self._mission_total_at = 0.0
        # the number (Vehicle.recent_setpoints) of our latest setpoint the autopilot reported as its GUIDED
        # target this flight (0 = none yet), and how many setpoints had been sent when the flight began
        self._target_synced = 0
        self._setpoints_at_start = 0
        self._target_check = False  # preflight found POSITION_TARGET_LOCAL_NED usable for it (GUID_OPTIONS)
        self._authority: AuthorityMonitor | None = None  # from the ANGLE_MAX read at preflight; None = unwatched
        self.latencies_us: list[float] = []
        self._repeats: dict[str, list[Any]] = {}  # report kind -> [texts not logged since, when last logged]
        self.inference_us: list[float] = []
        vehicle.add_listener(self.on_message)

    # -- inputs from the link --------------------------------------------------------------------------
    def on_message(self, msg: Any, t_rx: float) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self._position_event.set()
        elif kind == "MISSION_CURRENT":
            self._check_mission(t_rx)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self._check_target()
        elif kind == "HEARTBEAT":
            self._heartbeat_event.set()
            if not self._commanding:
                return
            mode = self.telemetry.mode
            if mode != GUIDED and mode not in self._expected_modes:
                # never fight the pilot: stop before anything else runs on this loop
                self._commanding = False
                self._stop(PilotOverride(f"pilot override: mode changed to {mode_name(mode)} "
                                         f"during {self._where()}{self._autopilot_says()}", kind="override"))
            elif self.telemetry.armed:
                self._armed_seen = True
            elif self._armed_seen:
                # disarmed in GUIDED (a disarm switch, a forced disarm, a crash check): nothing to fly any more,
                # and a re-arm must not find us streaming targets
                self._commanding = False
                self._stop(Disarmed(f"autopilot disarmed during {self._where()}{self._autopilot_says()}: "
                                    "commanding stopped", kind="disarmed"))

    def _check_mission(self, t_rx: float) -> None:
        """The mission on the autopilot cleared or replaced (MISSION_CURRENT.total changed) since this flight
        downloaded it: the legs being flown are not the operator's mission any more. Stop commanding at once;
        the flight's end asks for ``flight.abort_mode`` (the path it would fly is not the one on the vehicle)."""
        base, now = self._mission_total, self.telemetry.mission_total
        if base is None or now is None or now == base or t_rx <= self._mission_total_at:
            return
        if self.state not in (State.PREFLIGHT, State.TAKEOFF, State.FLYING):
            return
        self._commanding = False
        what = "cleared" if now == 0 else f"{now} now"
        self._stop(MissionChanged(f"mission changed on the autopilot during {self._where()} ({base} items when "
                                  f"downloaded, {what}): commanding stopped; `supervisor fly` flies the mission "
                                  "the autopilot holds now", kind="mission_changed"))

    def _check_target(self) -> None:
        """The autopilot's GUIDED target is not one we sent: a GCS's "fly to here" (DO_REPOSITION, a GUIDED
        MISSION_ITEM, its own SET_POSITION_TARGET) or a second supervisor commands the vehicle, and the mode
        stays GUIDED, so no HEARTBEAT shows it. Streaming on would overwrite the pilot's target at every
        setpoint: stop commanding and leave the vehicle to them (no mode asked for)."""
        sent = self.vehicle.recent_setpoints
        if not (self._target_check and self._commanding and self.state == State.FLYING and sent
                and sent[-1].number > self._setpoints_at_start):
            return
        # ours: one of our setpoints, not older than the last one the autopilot showed (a target that goes back
        # to an older setpoint of ours was sent by someone else)
        shown = self._setpoints_shown(max(self._target_synced, self._setpoints_at_start + 1))
        what = self._target_what()
        if shown:
            self._target_synced = shown
            newer = next((e for e in sent if e.number > shown), None)  # newer, different setpoints: none taken?
            waited_ms = self._untaken_ms(newer) if newer is not None else None
            if waited_ms is not None and waited_ms >= UNFOLLOWED_S * 1000:
                self._commanding = False
                self._stop(FlightStop(f"the autopilot's GUIDED target ({what}) is still the daemon's setpoint of "
                                      f"{sent[-1].number - shown} setpoints ago during {self._where()}: it has not "
                                      f"taken the newer ones for {waited_ms / 1000:.1f} s (a link that drops them, "
                                      "a fence?); commanding stopped", kind="not_followed"))
            return
        if not self._target_synced:  # GUIDED's own start target, until our first setpoint takes over ...
            first = next(e for e in sent if e.number > self._setpoints_at_start)
            waited_ms = self._untaken_ms(first)
            if waited_ms is not None and waited_ms >= UNFOLLOWED_S * 1000:  # ... which it should have by now
                self._commanding = False
                self._stop(FlightStop(f"the autopilot's GUIDED target ({what}) never showed the daemon's setpoints "
                                      f"({sent[-1].number - self._setpoints_at_start} sent over "
                                      f"{waited_ms / 1000:.1f} s) during {self._where()}: it does not take them "
                                      "(another controller, or a link that drops them?); commanding stopped",
                                      kind="not_followed"))
            return
        # once ours, ArduPilot's target changes only when someone sends one: our next setpoint would erase
        # the other controller's at once, so the first report of it is the moment to stand down
        self._commanding = False
        self._stop(PilotOverride(f"pilot override: the autopilot's GUIDED target ({what}) is not the daemon's "
                                 f"setpoint, during {self._where()}: another controller (a GCS's fly-to, a second "
                                 "supervisor?) commands the vehicle; commanding stopped", kind="override"))

    def _setpoints_shown(self, oldest: int) -> int:
        """The number (>= ``oldest``) of the newest of our recent setpoints that the autopilot's GUIDED target
        shows, 0 for none."""
        t = self.telemetry
        if not _is_position_target(t.target_type_mask):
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

    def _target_what(self) -> str:
        t = self.telemetry
        if _is_position_target(t.target_type_mask):
            return f"position {[round(float(v), 2) for v in t.target_ned_m]} m"
        return f"type_mask 0x{t.target_type_mask:04X}, not a position target"

    async def _foreign_target_since(self, since: float) -> str:
        """The autopilot's GUIDED target as reported after ``since``, described, when it is none of this
        flight's setpoints (another controller took over); '' when it is ours, or unknown (an autopilot that
        never reported our setpoints as its target this flight is not waited for)."""
        t = self.telemetry
        if not (self._target_check and self._target_synced):  # no report ever showed our setpoints: nothing to
            return ""                                         # compare with
        try:
            async with asyncio.timeout(1.0):  # POSITION_TARGET_LOCAL_NED comes at the telemetry rate in GUIDED
                while t.target_rx < since:
                    await asyncio.sleep(0.02)
        except TimeoutError:
            return ""
        return "" if self._setpoints_shown(self._setpoints_at_start + 1) else self._target_what()

    def _where(self) -> str:
        if self.state == State.PREFLIGHT:
            return "preflight"
        if self.state == State.TAKEOFF or self.leg_index < 0:
            return "the take-off"
        return f"leg {self.leg_index + 1}/{len(self.legs)}"

    def _autopilot_says(self, since: float | None = None) -> str:
        """The autopilot's latest STATUSTEXT since ``since`` (default: the last 2 s; a failsafe names itself
        there), as a suffix for a report."""
        since = time.monotonic() - 2.0 if since is None else since
        texts = [s.text for s in self.telemetry.statustexts if s.rx_wall >= since]
        return f" (autopilot: {texts[-1]})" if texts else ""

    def _stop(self, reason: FlightStop) -> None:
        if self._stop_reason is None:
            self._stop_reason = reason
        if self._task is not None and not self._task.done():
            self._task.cancel()

    # -- operator requests -------------------------------------------------------------------------------
    def request_fly(self, no_policy: bool = False) -> str:
        """Start a flight. :raises RuntimeError: when one is already running (the message says which state)."""
        if self._task is not None and not self._task.done():
            raise RuntimeError(f"cannot fly: a flight is in progress (state {self.state})")
        self._stop_reason = None
        self.use_policy = self.policy is not None and not no_policy
        self._task = asyncio.get_running_loop().create_task(self._flight(), name="flight")
        return "flight started" + ("" if self.use_policy else " (plain legs, no policy)")

    async def request_abort(self, reason: str = "operator abort") -> str:
        """Stop commanding at once and ask for the configured abort mode (BRAKE by default).

        A second abort while one is under way waits for it and finds the flight over: one mode request only."""
        self._commanding = False
        async with self._mode_lock:
            return await self._abort(reason)

    async def _abort(self, reason: str) -> str:
        was = self.state
        mode = self.flight_cfg["abort_mode"].upper()
        if self._link_down():
            return f"aborted ({reason}); {self._ask_when_link_returns(mode, reason)}"
        await self._end_flight(FlightStop(reason, kind="abort"))
        # idle, but the last flight left the vehicle holding in GUIDED and told the ground station so: the
        # operator's abort is what that message invites, and it must not be a no-op
        if self.telemetry.mode == GUIDED and (was != State.IDLE or self._left_holding):
            error = await self._set_mode_logged(mode, why=reason)
            if error:
                raise CommandError(f"aborted ({reason}): commanding stopped, but {mode} was refused: {error}; "
                                   f"the vehicle is in {mode_name(self.telemetry.mode)}")
            self._left_holding = False
            return f"aborted ({reason}); {mode} accepted"
        return f"aborted ({reason}); mode left as {mode_name(self.telemetry.mode)}"

    def _link_down(self) -> bool:
        """Waiting for a lost link that has sent no HEARTBEAT since: a command now would go nowhere."""
        return self.state == State.LINK_LOST and self.telemetry.heartbeat_rx <= self._lost_at

    def _ask_when_link_returns(self, mode: str, reason: str) -> str:
        """An abort/land during a lost link: a mode request now would go nowhere, and cancelling the wait would
        lose the request the link's return brings, so keep waiting and ask for ``mode`` then. Returns the reply."""
        t = self.telemetry
        self._link_return_mode, self._link_return_asked_at = mode, time.monotonic()
        self._report(f"{reason} while the link is lost: {mode} will be asked for when it returns")
        return (f"commanding had already stopped (link lost); {mode} will be asked for when the link returns "
                f"(vehicle last seen in {mode_name(t.mode)} {t.age_s(t.heartbeat_rx):.1f} s ago)")

    async def request_land(self) -> str:
        """Stop commanding and switch to LAND. :raises CommandError: when the autopilot refuses LAND."""
        self._commanding = False
        async with self._mode_lock:
            if self._link_down():
                return self._ask_when_link_returns("LAND", "operator requested LAND")
            await self._end_flight(FlightStop("operator requested LAND", kind="abort"))
            error = await self._set_mode_logged("LAND", why="operator requested LAND")
        if error:
            raise CommandError(f"LAND refused: {error}; the vehicle is in {mode_name(self.telemetry.mode)}")
        return "LAND accepted"

    async def shutdown(self, reason: str = "SIGTERM") -> None:
        """Stop commanding (no mode change: the autopilot holds the last position target) and end the flight."""
        self._commanding = False
        await self._end_flight(FlightStop(f"daemon stopping ({reason}): commanding stopped", kind="shutdown"))

    async def _end_flight(self, reason: FlightStop, timeout_s: float = 5.0) -> None:
        """Cancel the flight task and wait for it (cancelling again if a cancel was absorbed)."""
        deadline = time.monotonic() + timeout_s
        while self._task is not None and not self._task.done() and time.monotonic() < deadline:
            self._stop(reason)
            await asyncio.wait([self._task], timeout=0.2)

    # -- status ------------------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        t = self.telemetry
        hb_age = t.age_s(t.heartbeat_rx)
        return {
            "state": str(self.state),
            "leg": self.leg_index + 1 if self.leg_index >= 0 else 0,
            "legs": len(self.legs),
            "link_age_s": None if math.isinf(hb_age) else round(hb_age, 3),
            "position_age_s": None if math.isinf(t.age_s(t.position_rx)) else round(t.age_s(t.position_rx), 3),
            "mode": mode_name(t.mode),
            "armed": t.armed,
            "policy": "on" if self.use_policy else "off",
            "last_error": self.last_error,
            "last_outcome": self.last_outcome,
            "flights": self.flights,
            "setpoints_sent": self.vehicle.setpoints_sent,
            "flight_log": str(self.flight_log.path) if self.flight_log is not None else None,
        }

    def _set_state(self, state: State, detail: str = "") -> None:
        self.state = state
        line = f"{state}" + (f": {detail}" if detail else "")
        log.info("state %s", line)
        self._event("state", state=str(state), detail=detail)
        if self.on_state is not None:
            self.on_state(line)

    def _event(self, what: str, **fields: Any) -> None:
        if self.flight_log is not None:
            self.flight_log.write("event", self.telemetry.boot_ms / 1000.0, event=what, **fields)

    def _report_repeating(self, text: str) -> None:
        """A setpoint's report: logged the first time its kind (the text without its numbers) comes up, then
        at most once per ``REPEAT_REPORT_S`` with the count of those not logged in between."""
        kind = re.sub(r"-?\d[\d.e+-]*", "#", text)
        now = time.monotonic()
        seen = self._repeats.get(kind)
        if seen is not None and now - seen[1] < REPEAT_REPORT_S:
            seen[0] += 1
            return
        more = f" ({seen[0]} more like this in the last {now - seen[1]:.0f} s)" if seen and seen[0] else ""
        self._repeats[kind] = [0, now]
        self._report(text + more, logging.WARNING)

    def _flush_repeats(self) -> None:
        """At the flight's end: how many of each repeating report were not logged since the last one."""
        for kind, (count, _at) in self._repeats.items():
            if count:
                self._report(f"{count} more like this since it was last logged: {kind}", logging.WARNING)
        self._repeats.clear()

    def _report(self, text: str, level: int = logging.WARNING) -> None:
        log.log(level, "%s", text)
        self.events.append(text)
        del self.events[:-20]
        self._event("report", text=text)

    # -- the flight ----------------------------------------------------------------------------------------
    async def _flight(self) -> None:
        self.flights += 1
        self.legs, self.leg_index, self.last_error, self.last_outcome = [], -1, "", ""
        self._armed_seen = False
        self._link_return_mode = ""
        self._commanded = False  # this flight commanded the vehicle (take-off or setpoints)
        self._left_holding = False
        self._mission_total = None
        self._target_synced, self._setpoints_at_start = 0, self.vehicle.setpoints_sent
        self._target_check = False
        self._mode_set_at_end = False  # a mode asked for after commanding stopped was accepted
        self.latencies_us.clear()
        self.inference_us.clear()
        self._position_seen = False
        try:
            keep = self.config.log["keep_flights"]
            if keep > 0:  # room for this flight's log (a directory not made yet holds none)
                prune(self.config.log["flight_dir"], keep - 1)
            self.flight_log = FlightLog(self.config.log["flight_dir"])
        except OSError as exc:
            self.last_error = f"cannot write flight log in {self.config.log['flight_dir']}: {exc}"
            log.error("%s", self.last_error)
            self.flight_log = None
            return
        log.info("flight %d: log %s", self.flights, self.flight_log.path)
        outcome = "completed"
        try:
            self._set_state(State.PREFLIGHT)
            await self._preflight()
            if self.telemetry.landed:
                if not self.flight_cfg["takeoff"]:
                    raise PreflightError("vehicle is on the ground and flight.takeoff is false")
                self._set_state(State.TAKEOFF, f"{self.flight_cfg['takeoff_alt_m']:.1f} m")
                await self._takeoff()
                await self._home_since(self._armed_at)
            else:
                # asked for even when the last HEARTBEAT said GUIDED: that may be older than a mode change just
                # made (our own BRAKE after an abort; ArduPilot sends HEARTBEAT at 1 Hz), and ArduCopter's
                # set_mode returns at once, without re-initialising the mode, when it is in GUIDED already
                await self._set_mode_checked("GUIDED")
            self._yaw_hold_rad = float(self.telemetry.euler_rad[2]) if self.flight_cfg["hold_yaw"] else None
            # the first leg starts where the vehicle is now: after a take-off that is up at the take-off
            # altitude, not on the ground where preflight planned (and checked) the mission
            # (and from the latest home: ArduPilot sets home again when it arms)
            self._take_home()
            try:
                self.legs = self._plan_legs(self.telemetry.position_ned_m)
            except PreflightError as exc:
                raise FlightStop(exc.reason.replace("preflight: ", "", 1), kind="plan_failed") from None
            self._write_start()
            self._set_state(State.FLYING, f"{len(self.legs)} legs, policy {'on' if self.use_policy else 'off'}")
            await self._fly_legs()
            self._commanding = False
            self._mission_total = None  # flown: a mission uploaded from now on is for the next flight
            self._set_state(State.ENDING)
            await self._end_action()
        except asyncio.CancelledError:
            self._commanding = False
            stop = self._stop_reason or FlightStop("flight cancelled", kind="abort")
            outcome = stop.kind
            self.last_error = stop.reason
            self._report(stop.reason)
            if isinstance(stop, MissionChanged) and self._commanded and self.telemetry.mode == GUIDED:
                mode = self.flight_cfg["abort_mode"].upper()
                error = await self._set_mode_logged(mode, why="mission changed")
                self.last_error += f"; asked for {mode}" + (f", refused: {error}" if error else "")
        except LinkLost as exc:
            self._commanding = False
            outcome = "link_lost"
            self.last_error = exc.reason
            self._report(exc.reason)
            await self._after_link_loss()
        except FlightStop as exc:
            self._commanding = False
            outcome = exc.kind if exc.kind != "error" else "failed"  # words for the operator, not class names
            self.last_error = exc.reason
            self._report(exc.reason)
            if isinstance(exc, CorridorBreach) and self.telemetry.mode == GUIDED:
                await self._set_mode_logged(self.flight_cfg["on_corridor_breach"].upper(), why="corridor breach")
            elif isinstance(exc, AuthorityLost) and self.telemetry.mode == GUIDED:
                await self._on_authority_lost()
        except CommandError as exc:
            self._commanding = False
            outcome = "command_failed"
            self.last_error = str(exc)
            self._report(str(exc))
        except Exception as exc:  # a bug must not leave the vehicle commanded: stop and report
            self._commanding = False
            outcome = "internal_error"
            self.last_error = f"internal error: {type(exc).__name__}: {exc}"
            log.exception("flight failed")
            self._report(self.last_error, logging.ERROR)
        finally:
            self._commanding = False
            self._flush_repeats()
            self.last_outcome = outcome
            self._tell_the_pilot(outcome)
            summary = self.summary()
            self._set_state(State.IDLE, f"last flight {outcome}" + (f": {self.last_error}" if self.last_error else ""))
            if self.flight_log is not None:
                self.flight_log.write("end", self.telemetry.boot_ms / 1000.0, outcome=outcome,
                                      error=self.last_error, summary=summary)
                self.flight_log.close()
            log.info("flight %d ended: %s %s", self.flights, outcome, summary)

    def _tell_the_pilot(self, outcome: str) -> None:
        """A flight that stopped commanding and left the vehicle armed in GUIDED (SIGTERM, an internal error, a
        leg timeout, a refused BRAKE...) says so to the ground station: GUIDED holds the last position target
        for ever, and from the GCS that hover looks like the companion still flying. Not after an override, a
        disarm or an operator's abort/land (they know), nor once a mode was asked for and accepted."""
        t = self.telemetry
        # an operator's abort/land that cancelled the flight while it was handling another end (a lost link, a
        # corridor breach) asks for its mode itself, right after this: the outcome names the other end
        operator = self._stop_reason is not None and self._stop_reason.kind == "abort"
        if (not self._commanded or outcome in ("completed", "override", "disarmed", "abort") or self._mode_set_at_end
                or operator or not t.armed or t.mode != GUIDED):
            return
        text = f"RL supervisor off ({outcome}): GUIDED holds"
        self.vehicle.send_statustext(MAV_SEVERITY_WARNING, text)
        self._left_holding = True
        self._report(f"told the ground station: {text!r}", logging.INFO)

    def summary(self) -> dict[str, Any]:
        lat = np.array(self.latencies_us) if self.latencies_us else np.array([np.nan])
        return {"legs_flown": max(self.leg_index, 0) if self.last_outcome != "completed" else len(self.legs),
                "legs": len(self.legs), "setpoints": len(self.latencies_us),
                "latency_p50_us": float(np.nanpercentile(lat, 50)) if self.latencies_us else None,
                "latency_p99_us": float(np.nanpercentile(lat, 99)) if self.latencies_us else None,
                **self._judged()}

    def _judged(self) -> dict[str, Any]:
        """The flight judged by supervisor.metrics from the log it has just written (path deviation, leg-line
        XTE, waypoints, time): the numbers `supervisor plot` gives for that log, by construction. Empty when
        there is no log to judge (it could not be written)."""
        from supervisor.flightlog import read_log
        from supervisor.metrics import judge_flight_log

        if self.flight_log is None or self.flight_log.failed:
            return {}
        try:
            judged = judge_flight_log(read_log(self.flight_log.path), outcome=self.last_outcome)
        except Exception as exc:  # the summary runs as the flight ends: never let it stop the end being recorded
            log.warning("flight %d: cannot judge the flight log %s (%s: %s)", self.flights, self.flight_log.path,
                        type(exc).__name__, exc)
            return {}
        if judged is None:
            return {}
        out = judged.metrics.as_dict()
        del out["outcome"]  # the end record's own
        return out

    # -- preflight -----------------------------------------------------------------------------------------
    async def _wait_until(self, predicate: Callable[[], bool], what: str, deadline: float,
                          messages: tuple[str, ...] = ()) -> None:
        """Wait for ``predicate``; at the deadline, say what was missing and why the autopilot refused to
        stream any of ``messages``."""
        while not predicate():
            if time.monotonic() >= deadline:
                refused = [self.vehicle.interval_errors[m] for m in messages if m in self.vehicle.interval_errors]
                raise PreflightError(f"preflight: {what} not available within "
                                     f"{self.flight_cfg['preflight_timeout_s']:.1f} s"
                                     + (f" ({'; '.join(refused)})" if refused else ""))
            await asyncio.sleep(0.02)

    async def _preflight(self) -> None:
        from mission.mavlink_items import mavlink_seqs, unexecuted_report

        cfg = self.flight_cfg
        deadline = time.monotonic() + cfg["preflight_timeout_s"]
        t = self.telemetry
        hb_timeout = self.config.link["heartbeat_timeout_s"]
        await self._wait_until(lambda: t.heartbeat_fresh(hb_timeout), "link (autopilot HEARTBEAT)", deadline)
        if t.system_status >= MAV_STATE_CRITICAL:
            # a failsafe is active (ArduCopter's HEARTBEAT says CRITICAL while any failsafe has triggered): its
            # RTL/LAND must not be undone by our GUIDED, nor a flight begun under a lost GCS or a low battery
            said = [s.text for s in t.statustexts if "failsafe" in s.text.lower()]
            raise PreflightError(f"preflight: the autopilot reports a failsafe (HEARTBEAT system_status "
                                 f"{MAV_STATE_NAMES.get(t.system_status, t.system_status)}"
                                 + (f", latest: {said[-1]!r}" if said else "")
                                 + f"); not taking the vehicle out of {mode_name(t.mode)}: clear the failsafe first")
        await self._wait_until(lambda: t.state_fresh(cfg["telemetry_timeout_s"]),
                               "position estimate (LOCAL_POSITION_NED and ATTITUDE)", deadline,
                               ("LOCAL_POSITION_NED", "ATTITUDE"))
        if t.home_ned_m is None:
            try:
                await self.vehicle.request_message("HOME_POSITION")
            except CommandError as exc:
                log.warning("HOME_POSITION request: %s", exc)
            await self._wait_until(lambda: t.home_ned_m is not None,
                                   "HOME_POSITION (the autopilot sets home once it has a position fix)", deadline,
                                   ("HOME_POSITION",))
        # the mission, from the autopilot
        if self.mission_loader is None:
            raise PreflightError("preflight: no mission source configured")
        budget_s = max(deadline - time.monotonic(), 1.0)
        count_rx = t.mission_count_rx
        try:
            async with asyncio.timeout(budget_s + 1.0):  # the transfer gives up first; this is the backstop
                mission = await self.mission_loader(budget_s)
        except TimeoutError:
            raise PreflightError("preflight: mission download timed out") from None
        except Exception as exc:
            raise PreflightError(f"preflight: mission download failed: {exc}") from None
        if mission is None or not mission.items:
            raise PreflightError("preflight: the autopilot holds no mission (upload one with `mission upload`)")
        self._mission = mission
        if t.mission_count_rx > count_rx and t.mission_count is not None:  # the MISSION_COUNT of this download
            self._mission_total, self._mission_total_at = max(t.mission_count - 1, 0), time.monotonic()
        if "MISSION_CURRENT" in self.vehicle.interval_errors:
            self._report(f"preflight warning: a mission cleared or replaced on the autopilot during the flight "
                         f"will not be noticed ({self.vehicle.interval_errors['MISSION_CURRENT']})")
        self._take_home()
        self.legs = self._plan_legs(t.position_ned_m)  # refuses an unusable mission before anything is armed
        seqs = mavlink_seqs(mission)
        with_speed = [seqs[n] for n, item in enumerate(mission.items) if item.speed_mps is not None]
        if with_speed:
            where = f"item{'s' if len(with_speed) > 1 else ''} {', '.join(map(str, with_speed))}"
            self._report(f"preflight: the mission's speed changes (before {where}) are "
                         "not flown: the legs fly at the autopilot's WPNAV_SPEED, the speed a policy is trained "
                         "and checked at")
        unexecuted = unexecuted_report(mission)  # camera, servo, ROI ... items: AUTO would run them, GUIDED won't
        if unexecuted:
            self._report(f"preflight: {unexecuted}")
        # the policy's contract and gains
        if self.use_policy:
            assert self.policy is not None
            self._check_policy_file()
            mismatch = contract_mismatch(self.policy.contract, self.config)
            if mismatch:
                raise PreflightError(f"preflight: policy contract does not match the configuration: {mismatch}")
            await self._check_gains(deadline)
        self._check_sticks()
        self._authority = await self._authority_monitor(deadline)
        self._target_check = await self._target_check_usable(deadline)

    async def _authority_monitor(self, deadline: float) -> AuthorityMonitor | None:
        """The beyond-authority watch (supervisor.authority) for the autopilot's own ANGLE_MAX (cdeg; ATC_ANGLE_MAX,
        deg, where that is its name), read within the preflight deadline; unread or out of range, the flight goes
        unwatched, said so. (PSC_ANGLE_MAX, 0 by default, is not read: set, it caps GUIDED's lean below ANGLE_MAX.)"""
        cfg = self.flight_cfg
        off = "the beyond-authority check (wind needing more lean than ANGLE_MAX) is off"
        try:
            remaining_s = deadline - time.monotonic()
            if remaining_s <= 0.05:
                raise CommandError("no time left within flight.preflight_timeout_s")
            timeout_s = min(self.vehicle.command_timeout_s, remaining_s / 5)
            try:
                cdeg = await self.vehicle.read_param("ANGLE_MAX", timeout_s=timeout_s, retries=1)
            except CommandError:  # ArduPilot after 4.6 (master) names it ATC_ANGLE_MAX, in degrees
                cdeg = 100.0 * await self.vehicle.read_param("ATC_ANGLE_MAX", timeout_s=timeout_s, retries=1)
            limits = AuthorityLimits(angle_max_rad(cdeg), lean_fraction=cfg["authority_lean_fraction"],
                                     window_s=cfg["authority_window_s"],
                                     min_progress_mps=cfg["authority_min_progress_mps"],
                                     recover_s=cfg["authority_recover_s"])
        except (CommandError, ValueError) as exc:
            self._report(f"preflight warning: ANGLE_MAX not usable ({exc}): {off}")
            return None
        return AuthorityMonitor(limits)

    async def _on_authority_lost(self) -> None:
        """Beyond authority: ask for ``flight.on_authority_lost`` (ACK checked; "hold" keeps GUIDED at the current
        position) and tell the ground station why, since the vehicle is about to do something nobody asked for."""
        choice = self.flight_cfg["on_authority_lost"]
        if choice == "hold":
            here = np.asarray(self.telemetry.position_ned_m, float)
            self.vehicle.send_position_target(here, self._yaw_hold_rad, self.telemetry.position_boot_ms)
            self._event("authority_lost", mode="GUIDED", hold_ned_m=here)
            self.last_error += "; holding in GUIDED where it is"
            return  # _tell_the_pilot says "RL supervisor off (authority_lost): GUIDED holds"
        mode = choice.upper()
        error = await self._set_mode_logged(mode, why="beyond authority")
        self._event("authority_lost", mode=mode, error=error)
        self.last_error += f"; asked for {mode}" + (f", refused: {error}" if error else " (accepted)")
        if error:  # GUIDED holds, and _tell_the_pilot says so
            return
        self.vehicle.send_statustext(MAV_SEVERITY_WARNING, f"RL sup: wind beyond ANGLE_MAX, {mode}")

    def _check_sticks(self) -> None:
        """LOITER follows the pilot's throttle stick: with no RC input, or the stick below its deadband, ArduPilot
        descends at PILOT_SPEED_DN until it hits the ground. Warn when the configuration may ask for LOITER and
        RC_CHANNELS does not show a throttle held in the deadband."""
        keys = [k for k in LOITER_KEYS if self.flight_cfg[k] == "loiter"]
        if not keys:
            return
        t = self.telemetry
        if not t.rc_rx:
            seen = "no RC_CHANNELS from the autopilot"
        elif t.rc_chancount == 0:
            seen = "RC_CHANNELS shows no RC receiver (chancount 0)"
        elif t.rc_throttle_pwm < THROTTLE_HOLD_MIN_PWM:
            seen = f"RC3 (throttle) reads {t.rc_throttle_pwm} µs, below the mid-stick deadband"
        else:
            return
        self._report(f"preflight warning: flight.{' and flight.'.join(keys)} {'asks' if len(keys) == 1 else 'ask'} "
                     f"for LOITER, but {seen}: "
                     "LOITER follows the throttle stick and without a pilot holding it mid it descends at "
                     "PILOT_SPEED_DN until it hits the ground; use hold or brake unless a pilot is at the sticks")

    async def _target_check_usable(self, deadline: float) -> bool:
        """Whether POSITION_TARGET_LOCAL_NED shows our setpoints, so that it can tell another controller's
        target or setpoints not followed: not with GUID_OPTIONS bit 6 (WPNavUsedForPosControl), whose position
        targets ArduCopter hands to WPNav without storing the target it reports. Read last, within what is left
        of the preflight deadline; unread, the check is off (a wrong "not followed" would end a good flight)."""
        remaining_s = deadline - time.monotonic()
        off = "the GUIDED target check (another controller's target, setpoints not followed) is off"
        try:
            if remaining_s <= 0.05:
                raise CommandError("no time left within flight.preflight_timeout_s")
            value = await self.vehicle.read_param("GUID_OPTIONS", timeout_s=min(self.vehicle.command_timeout_s,
                                                                                 remaining_s / 2), retries=1)
        except CommandError as exc:
            self._report(f"preflight: GUID_OPTIONS not read ({exc}): {off}", logging.INFO)
            return False
        if int(value) & GUID_OPTION_WPNAV_FOR_POSITION:
            self._report(f"preflight: GUID_OPTIONS {int(value)} has bit 6 (WPNav for position control), so the "
                         f"autopilot does not report the setpoints as its target: {off}")
            return False
        return True

    async def _home_since(self, since: float) -> None:
        """Make sure HOME_POSITION was heard after ``since`` (ArduPilot sets home again at arming): usually the
        stream has brought it during the climb; else ask for it (REQUEST_MESSAGE) and wait a moment."""
        t = self.telemetry
        if t.home_rx > since:
            return
        try:
            await self.vehicle.request_message("HOME_POSITION")
            async with asyncio.timeout(2 * self.vehicle.command_timeout_s):
                while t.home_rx <= since:
                    await asyncio.sleep(0.01)
        except (CommandError, TimeoutError) as exc:
            self._report(f"HOME_POSITION not heard since arming ({exc or 'no answer'}): legs planned from the "
                         "home reported before arming")

    def _check_policy_file(self) -> None:
        """The policy flown is the one loaded at start: say so when its file has changed on disk since."""
        import hashlib

        assert self.policy is not None
        path = self.policy.source
        try:
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
            now = f"SHA-256 now {digest[:12]}"
        except OSError as exc:
            digest, now = "", f"now unreadable ({exc.strerror or exc})"
        if digest != self.policy.sha256:
            self._report(f"preflight warning: policy file {path} changed on disk since the daemon started "
                         f"({now}, loaded {self.policy.sha256[:12]}): flying the policy loaded at start; "
                         "restart the service on the ground to load the new file")

    def _take_home(self) -> None:
        """The frame the mission is planned in: home as the autopilot last reported it."""
        from mission.model import Origin

        t = self.telemetry
        if t.home_lat_lon_alt is None or t.home_ned_m is None:  # voided by a reboot since it was checked
            raise FlightStop("home is unknown: the autopilot rebooted (or lost home) since preflight; not flying "
                             "the legs", kind="reboot")
        self._home_origin = Origin(*t.home_lat_lon_alt)
        self._home_ned = np.asarray(t.home_ned_m, float)

    def _plan_legs(self, position_ned_m: np.ndarray) -> list[Any]:
        """The downloaded mission as legs from ``position_ned_m`` (the autopilot's local NED frame).

        :raises PreflightError: the mission cannot be flown from there.
        """
        from mission.legs import mission_legs

        cfg = self.flight_cfg
        home_ned = self._home_ned
        try:
            legs = mission_legs(self._mission, box_m=self.contract.bounding_box_m,
                                start_ned_m=np.asarray(position_ned_m, float) - home_ned,
                                frame_origin=self._home_origin, corridor_half_width_m=cfg["corridor_half_width_m"])
        except Exception as exc:
            raise PreflightError(f"preflight: mission not usable: {exc}") from None
        if not legs:
            raise PreflightError("preflight: the mission has no positions to fly")
        radius = cfg["acceptance_radius_m"]
        legs = [dataclasses.replace(leg, start_ned_m=np.asarray(leg.start_ned_m, float) + home_ned,
                                    target_ned_m=np.asarray(leg.target_ned_m, float) + home_ned,
                                    acceptance_radius_m=leg.acceptance_radius_m if radius is None else radius)
                for leg in legs]
        for leg in legs:
            if not (np.all(np.isfinite(leg.start_ned_m)) and np.all(np.isfinite(leg.target_ned_m))):
                raise PreflightError(f"preflight: leg {leg.index} has non-finite coordinates")
        return legs

    def _write_start(self) -> None:
        """The flight log's start record: what flies (policy file and hash, contract, configuration) and the
        legs as planned from where the legs begin."""
        if self.flight_log is None:
            return
        t = self.telemetry
        policy = self.policy.identity() if self.use_policy and self.policy is not None else None
        self.flight_log.write("start", t.boot_ms / 1000.0, policy=policy,
                              monotonic_t0=self.flight_log.monotonic_t0,
                              contract=self.contract.to_dict(), config=self.config.to_dict(),
                              legs=[{"index": lg.index, "start_ned_m": lg.start_ned_m,
                                     "target_ned_m": lg.target_ned_m, "item_seq": lg.item_seq,
                                     "is_item_end": lg.is_item_end,
                                     "corridor_half_width_m": lg.corridor_half_width_m,
                                     "acceptance_radius_m": lg.acceptance_radius_m} for lg in self.legs],
                              position_ned_m=t.position_ned_m, home_ned_m=self._home_ned)

    async def _check_gains(self, deadline: float) -> None:
        """Compare the autopilot's live gains with the policy's trained ones, within the preflight deadline.

        Simulator-only settings (``SIM_*``) that the autopilot does not have are noted, not counted: a real
        ArduPilot has no SIM_ATT_RATE_HZ, and its absence says nothing about the gains. Parameters the autopilot
        learns in flight (``LEARNED_PARAMS``) are not compared at all."""
        assert self.policy is not None
        trained = {k: v for k, v in self.policy.metadata.gains.items() if k not in LEARNED_PARAMS}
        if not trained:
            self._report("preflight: the policy file records no trained gains; cannot compare", logging.INFO)
            return
        tol = self.config.policy["gain_tolerance"]
        tries = min(self.vehicle.command_retries, 2) + 1
        diffs, absent, unchecked = [], [], []
        for name, value in sorted(trained.items()):
            remaining_s = deadline - time.monotonic()
            if remaining_s <= 0.05:
                unchecked.append(name)
                continue
            try:
                live = await self.vehicle.read_param(
                    name, timeout_s=min(self.vehicle.command_timeout_s, remaining_s / tries), retries=tries - 1)
            except CommandError as exc:
                if name.startswith("SIM_"):
                    absent.append(name)
                else:
                    diffs.append(f"{name}: unreadable ({exc})")
                continue
            if abs(live - value) > tol * max(abs(value), 1e-6):
                diffs.append(f"{name}={live:g} (trained {value:g})")
        if absent:
            self._report(f"preflight: simulator-only settings not on this autopilot (not compared): "
                         f"{', '.join(absent)}", logging.INFO)
        if unchecked:
            diffs.append(f"{len(unchecked)} not read within flight.preflight_timeout_s "
                         f"({self.flight_cfg['preflight_timeout_s']:g} s): {', '.join(unchecked)}")
        if diffs:
            text = "autopilot gains differ from the policy's trained gains: " + ", ".join(diffs)
            if self.config.policy["gain_mismatch"] == "refuse":
                raise PreflightError("preflight: " + text)
            self._report("preflight warning: " + text)

    # -- take-off ------------------------------------------------------------------------------------------
    async def _takeoff(self) -> None:
        t = self.telemetry
        alt = self.flight_cfg["takeoff_alt_m"]
        await self._set_mode_checked("GUIDED")
        self._commanding = self._commanded = True  # from here a pilot's mode change is an override
        await self.vehicle.arm()  # resending ARM is safe: an armed vehicle accepts it again
        self._armed_at = time.monotonic()
        try:
            await self.vehicle.takeoff(alt)
        except CommandError as exc:
            if "no COMMAND_ACK" not in str(exc):
                raise
            self._report(f"{exc}; watching the altitude instead")
        start_boot = t.position_boot_ms
        home_z = float(t.home_ned_m[2]) if t.home_ned_m is not None else 0.0
        while True:
            await self._next_position()
            if -(t.position_ned_m[2] - home_z) >= 0.95 * alt:
                self._event("takeoff_done", altitude_m=-(t.position_ned_m[2] - home_z))
                return
            if t.position_boot_ms - start_boot > self.flight_cfg["takeoff_timeout_s"] * 1000:
                raise FlightStop(f"take-off did not reach {alt:.1f} m within "
                                 f"{self.flight_cfg['takeoff_timeout_s']:.0f} s", kind="takeoff_timeout")

    # -- legs ------------------------------------------------------------------------------------------------
    def _log_telemetry(self) -> None:
        """The flight log's telemetry record, written after the setpoint went out (off the latency path)."""
        if self.flight_log is None:
            return
        self._telemetry_count += 1
        if self._telemetry_count % self.config.log["telemetry_every"]:
            return
        t = self.telemetry
        self.flight_log.write("telemetry", t.position_boot_ms / 1000.0, leg=self.leg_index,
                              position_ned_m=t.position_ned_m, velocity_ned_mps=t.velocity_ned_mps,
                              euler_rad=t.euler_rad, rates_body_radps=t.rates_body_radps, mode=mode_name(t.mode))

    async def _next_position(self) -> None:
        """Wait for a fresh LOCAL_POSITION_NED; stale telemetry (wall clock) is a lost link."""
        if self._position_seen:
            self._log_telemetry()
        self._position_seen = True
        timeout_s = self.flight_cfg["telemetry_timeout_s"]
        self._position_event.clear()
        try:
            async with asyncio.timeout(timeout_s):
                await self._position_event.wait()
        except TimeoutError:
            raise LinkLost(f"link lost: no LOCAL_POSITION_NED for {timeout_s:.2f} s during {self._where()}; "
                           "commanding stopped", kind="link_lost") from None
        t = self.telemetry
        if not t.state_fresh(timeout_s):
            raise LinkLost(f"link lost: ATTITUDE older than {timeout_s:.2f} s; commanding stopped", kind="link_lost")
        if not t.heartbeat_fresh(self.config.link["heartbeat_timeout_s"]):
            raise LinkLost("link lost: no autopilot HEARTBEAT; commanding stopped", kind="link_lost")
        if self._commanding and t.mode != GUIDED:
            raise PilotOverride(f"pilot override: mode is {mode_name(t.mode)}", kind="override")

    async def _fly_legs(self) -> None:
        t = self.telemetry
        period_ms = self.contract.action_period_s * 1000.0
        self._commanding = self._commanded = True
        for leg in self.legs:
            self.leg_index = leg.index
            self._event("leg", leg=leg.index, target_ned_m=leg.target_ned_m)
            limits = self._guard_limits(leg)
            prev_offset: np.ndarray | None = None
            last_sp_boot: int | None = None
            next_due_ms = -math.inf
            leg_start_boot = t.position_boot_ms
            reached_boot: int | None = None
            first = True
            while True:
                if not first:
                    await self._next_position()
                first = False
                boot = t.position_boot_ms
                if last_sp_boot is not None and last_sp_boot - REORDER_TOLERANCE_MS <= boot < last_sp_boot:
                    continue  # a late sample (two routed links, a reordering network): stale, not a reboot
                if last_sp_boot is not None and boot < last_sp_boot:
                    raise FlightStop(f"the autopilot's clock went back from {last_sp_boot} to {boot} ms "
                                     "(a reboot?): commanding stopped", kind="reboot")
                pos = t.position_ned_m
                if reached_boot is None and leg.reached(pos):
                    reached_boot = boot
                    self._event("leg_reached", leg=leg.index, position_ned_m=pos)
                if reached_boot is not None and boot - reached_boot >= leg.hold_s * 1000.0:
                    break
                why = self._authority.update(boot / 1000.0, *t.euler_rad[:2], t.velocity_ned_mps, pos,
                                             leg.target_ned_m) if self._authority is not None else None
                if why:
                    raise AuthorityLost(f"{why}, during {self._where()}: legs stopped", kind="authority_lost")
                if boot - leg_start_boot > self.flight_cfg["leg_timeout_s"] * 1000.0:
                    raise FlightStop(f"leg {leg.index + 1}/{len(self.legs)} not reached within "
                                     f"{self.flight_cfg['leg_timeout_s']:.0f} s (autopilot time)", kind="leg_timeout")
                if boot < next_due_ms:
                    continue
                # f_RL on the autopilot's clock: the next action is due one period after this one was due
                # (not after it was taken), so telemetry jitter does not slow the average rate
                next_due_ms = max(next_due_ms + period_ms, boot + period_ms * 0.5) \
                    if math.isfinite(next_due_ms) else boot + period_ms
                dt_s = 0.0 if last_sp_boot is None else (boot - last_sp_boot) / 1000.0
                prev_offset = self._command(leg, limits, prev_offset, dt_s, boot)
                last_sp_boot = boot

    def _guard_limits(self, leg: Any) -> GuardLimits:
        return GuardLimits(max_offset_m=self.contract.max_offset_m,
                           max_offset_rate_mps=self.flight_cfg["max_offset_rate_mps"],
                           corridor_half_width_m=float(leg.corridor_half_width_m))

    def _command(self, leg: Any, limits: GuardLimits, prev_offset: np.ndarray | None, dt_s: float,
                 boot: int) -> np.ndarray | None:
        """One setpoint: observation → policy → guard → SET_POSITION_TARGET_LOCAL_NED. Returns the offset."""
        t_start = time.perf_counter()
        t = self.telemetry
        target = leg.target_ned_m
        obs = action = None
        events: list[str] = []
        candidate = target
        if self.use_policy:
            assert self.policy is not None
            try:
                t0 = time.perf_counter()
                obs = build_observation(t.position_ned_m, t.velocity_ned_mps, t.euler_rad, t.rates_body_radps,
                                        target, self.contract)
                action = self.policy.act(obs)
                self.inference_us.append((time.perf_counter() - t0) * 1e6)
                if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(action))):
                    raise ValueError(f"non-finite {'observation' if not np.all(np.isfinite(obs)) else 'action'}")
                candidate = setpoint_from_action(target, action, self.contract)
            except Exception as exc:
                events.append(f"policy failed ({type(exc).__name__}: {exc}): flying the plain leg target")
                candidate = target
        verdict = guard_setpoint(candidate, leg.start_ned_m, target, t.position_ned_m, prev_offset, dt_s, limits)
        if verdict.brake:  # reported once, as the flight's end
            raise CorridorBreach(verdict.events[0], kind="corridor_breach")
        events.extend(verdict.events)
        for text in events:
            self._report_repeating(text)
        if verdict.setpoint_ned_m is None:
            return prev_offset
        if not (self._commanding and t.mode == GUIDED):
            return prev_offset
        self.vehicle.send_position_target(verdict.setpoint_ned_m, self._yaw_hold_rad, boot)
        compute_us = (time.perf_counter() - t_start) * 1e6
        latency_us = (time.monotonic() - t.position_rx) * 1e6
        self.latencies_us.append(latency_us)
        if self.flight_log is not None:
            self.flight_log.write("setpoint", boot / 1000.0, leg=leg.index, observation=obs, action=action,
                                  offset_ned_m=verdict.offset_ned_m, setpoint_ned_m=verdict.setpoint_ned_m,
                                  target_ned_m=target, position_ned_m=t.position_ned_m,
                                  cross_track_m=leg.cross_track_m(t.position_ned_m),
                                  guarded=bool(verdict.events), latency_us=round(latency_us, 1),
                                  compute_us=round(compute_us, 1))
        return verdict.offset_ned_m

    # -- endings ---------------------------------------------------------------------------------------------
    async def _end_action(self) -> None:
        from mission.model import ItemKind

        mission = getattr(self, "_mission", None)
        end = mission.path_end() if mission is not None else None
        last = end.kind if end is not None else None  # the item that ended the path, not the list's last
        if last is ItemKind.LAND:
            mode = "LAND"
        elif last is ItemKind.RTL:
            mode = "RTL"
        elif mission is not None and any(item.kind is ItemKind.LOITER_UNLIM for item in mission.items):
            # NAV_LOITER_UNLIM (the last navigation item: mission.legs.flight_refusal) holds there for ever, as
            # AUTO does without sticks; LOITER mode would follow the throttle stick instead
            mode = "HOLD"
        else:
            mode = self.flight_cfg["end_action"].upper()
        if self.telemetry.mode != GUIDED:  # the pilot took over as the last leg ended: never fight the pilot
            raise PilotOverride(f"pilot override as the mission ended: mode is {mode_name(self.telemetry.mode)}; "
                                f"end action {mode} not commanded", kind="override")
        if mode == "HOLD":
            self._hold_last_waypoint()
            return
        self._expected_modes.add(COPTER_MODES[mode])
        try:
            await self._set_mode_checked(mode)
        finally:
            self._expected_modes.discard(COPTER_MODES[mode])
        self._event("end_action", mode=mode)

    def _hold_last_waypoint(self) -> None:
        """End action "hold": GUIDED keeps a position target for ever, with no stick input, so the last leg's
        waypoint (not the policy's last offset setpoint) is sent once more and the vehicle is left there. The
        ground station is told, since a hover in GUIDED looks like the companion still flying; `supervisor
        abort` then asks for BRAKE."""
        target = np.asarray(self.legs[-1].target_ned_m, float)
        self.vehicle.send_position_target(target, self._yaw_hold_rad, self.telemetry.position_boot_ms)
        self.vehicle.send_statustext(MAV_SEVERITY_INFO, "RL supervisor done: GUIDED holds the last waypoint")
        self._left_holding = True
        self._event("end_action", mode="GUIDED", hold_ned_m=target)

    async def _after_link_loss(self) -> None:
        """Wait for the link to come back, then ask for BRAKE/LOITER — unless the pilot already took over."""
        self._lost_at = time.monotonic()
        self._set_state(State.LINK_LOST, self.last_error)
        t = self.telemetry
        timeout_s = self.flight_cfg["telemetry_timeout_s"]
        hb_timeout = self.config.link["heartbeat_timeout_s"]
        # fresh heartbeat AND fresh position: the vehicle is talking to us again. A fresh heartbeat alone
        # (the position estimate still missing) is enough to see that the pilot or a failsafe took over.
        heartbeats_at_loss = t.counts["HEARTBEAT"]
        reboots_at_loss = t.reboots
        lost_since = time.monotonic() - timeout_s
        said_position = False

        def back() -> bool:  # heard again, and either a position or a reason to act without one
            return t.heartbeat_fresh(hb_timeout) and (t.state_fresh(timeout_s) or t.mode != GUIDED or not t.armed
                                                      or self._operator_waiting())

        while True:
            if not said_position and t.counts["HEARTBEAT"] - heartbeats_at_loss >= 2 and not t.state_fresh(timeout_s):
                # HEARTBEATs for a second and more, but no position: the link is up, the position estimate is not
                said_position = True
                text = ("position estimate lost: the autopilot's HEARTBEAT continues without LOCAL_POSITION_NED "
                        f"(GPS/EKF failure?){self._autopilot_says(lost_since)}")
                self._report(text)
                self.last_error += f"; {text}"
            if back():
                self._heartbeat_event.clear()
                try:  # a HEARTBEAT that arrived after the link came back: the mode as it is now
                    async with asyncio.timeout(hb_timeout):
                        await self._heartbeat_event.wait()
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
            self._report("the autopilot rebooted while the link was down (its clock started again)")
            self.last_error += "; the autopilot rebooted"
        if t.mode != GUIDED or not t.armed:
            what = mode_name(t.mode) + ("" if t.armed else ", disarmed")
            self._report(f"vehicle in {what}{self._autopilot_says(lost_since)}: left alone", logging.INFO)
            self.last_error += f"; vehicle in {what}: left alone"
            return
        foreign = "" if self._link_return_mode else await self._foreign_target_since(back_at)
        if foreign:  # a GCS's fly-to (or another supervisor) flies the vehicle in GUIDED now: never fight it
            self._report(f"the autopilot's GUIDED target ({foreign}) is not the daemon's: another controller flies "
                         "the vehicle; left alone", logging.INFO)
            self.last_error += "; another controller's GUIDED target: left alone"
            return
        mode = self._link_return_mode or self.flight_cfg["on_link_return"].upper()
        error = await self._set_mode_logged(mode, why="link back after loss")
        self.last_error += f"; link back, asked for {mode}" + (f", refused: {error}" if error else "")

    def _operator_waiting(self) -> bool:
        """An abort/land asked for during the loss, and the autopilot has been heard since: send it now, even
        without a position (a position estimate that never returns must not hold it back)."""
        return bool(self._link_return_mode) and self.telemetry.heartbeat_rx > self._link_return_asked_at

    async def _set_mode_checked(self, mode: str) -> None:
        """DO_SET_MODE with its ACK checked, then wait for a HEARTBEAT that shows the new mode (the ACK
        comes first; until the heartbeat agrees, the old mode would read as a pilot's override)."""
        number = COPTER_MODES[mode]
        self._expected_modes.add(number)
        try:
            try:
                await self.vehicle.set_mode(mode)
            except CommandError as exc:  # the ACK names the command, not the mode asked for
                raise CommandError(f"asking for {mode}: {exc}; the vehicle is in {mode_name(self.telemetry.mode)}") \
                    from None
            deadline = time.monotonic() + self.config.link["heartbeat_timeout_s"]
            while self.telemetry.mode != number:
                if time.monotonic() > deadline:
                    raise FlightStop(f"{mode} acknowledged but the autopilot's HEARTBEAT still shows "
                                     f"{mode_name(self.telemetry.mode)}", kind="command_failed")
                await asyncio.sleep(0.01)
        finally:
            self._expected_modes.discard(number)
        self._event("mode_set", mode=mode)

    async def _set_mode_logged(self, mode: str, why: str) -> str:
        """DO_SET_MODE with its ACK checked, reported either way. Returns '' when accepted, else the error."""
        try:
            await self.vehicle.set_mode(mode)
        except CommandError as exc:
            self._report(f"{why}: asking for {mode} failed: {exc}", logging.ERROR)
            return str(exc)
        self._mode_set_at_end = True
        self._report(f"{why}: asked for {mode} (accepted)", logging.INFO)
        return ""


def contract_mismatch(contract: Contract, config: Config) -> str:
    """Differences between a policy's contract and what the configuration expects ('' when they agree)."""
    expected = config.policy
    diffs = []
    if not math.isclose(contract.bounding_box_m, expected["bounding_box_m"], rel_tol=1e-9):
        diffs.append(f"bounding_box_m {contract.bounding_box_m:g} (config {expected['bounding_box_m']:g})")
    if not math.isclose(contract.scaling_factor, expected["scaling_factor"], rel_tol=1e-9):
        diffs.append(f"scaling_factor {contract.scaling_factor:g} (config {expected['scaling_factor']:g})")
    if contract.steps_u != expected["steps_u"]:
        diffs.append(f"steps_u {contract.steps_u} (config {expected['steps_u']})")
    return "; ".join(diffs)


def load_policy(path: str | Path, config: Config) -> NumpyPolicy:
    """Load a policy file and check its contract against the configuration.

    :raises ContractError: unreadable/corrupt file, unknown contract, or a contract unlike the config's.
    """
    from supervisor.policy import ContractError

    policy = NumpyPolicy.load(path)
    mismatch = contract_mismatch(policy.contract, config)
    if mismatch:
        raise ContractError(f"{path}: policy contract does not match the configuration: {mismatch}")
    return policy
