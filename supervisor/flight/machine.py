"""The flight executor: the state machine, the operator's requests (fly, abort, land, shutdown, status) and
what the link tells between setpoints (a pilot's mode change, a disarm, a changed mission, a foreign target).

    IDLE → PREFLIGHT → [TAKEOFF, if configured and landed] → FLYING (legs) → ENDING (hold/BRAKE/LOITER/LAND/RTL) → IDLE
    any state → abort → IDLE;   FLYING with stale telemetry → LINK_LOST → (link back: BRAKE/LOITER) → IDLE

One flight runs in run.py. Setpoints are paced by the autopilot's clock (``time_boot_ms`` of
LOCAL_POSITION_NED), so a simulator at a speed-up is flown correctly, while staleness is judged on the wall
clock. Every setpoint passes ``guard.guard_setpoint``. The executor never fights the pilot: a mode change
away from GUIDED that it did not ask for stops all commanding at once, and nothing resumes on its own.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from mission.legs import Leg
from mission.model import Mission
from supervisor.config import Config
from supervisor.flight.modes import ModeRequests
from supervisor.flight.reports import Reports, log
from supervisor.flight.run import FlightRun
from supervisor.flight.stops import (
    GUIDED,
    MAV_SEVERITY_WARNING,
    Disarmed,
    FlightStop,
    MissionChanged,
    PilotOverride,
    State,
)
from supervisor.flightlog import FlightLog
from supervisor.policy import Contract, NumpyPolicy
from supervisor.telemetry import Telemetry, mode_name
from supervisor.vehicle import CommandError, Vehicle

# STATUSTEXT for a vehicle found armed in GUIDED that nobody here commands (50 characters at most)
ORPHAN_TEXT = "RL supervisor not commanding: GUIDED holds"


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
                 mission_loader: Callable[[float], Awaitable[Mission | None]] | None = None,
                 on_state: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.settings = config.settings
        self.vehicle = vehicle
        self.telemetry: Telemetry = vehicle.telemetry
        self.policy = policy
        self.contract = contract
        self.mission_loader = mission_loader
        self.on_state = on_state
        self.state = State.IDLE
        self.last_error = ""
        self.last_outcome = ""
        self.flights = 0
        self.reports = Reports(self.telemetry)
        self.modes = ModeRequests(vehicle, self.reports, self.settings.link.heartbeat_timeout_s)
        self.use_policy = policy is not None
        self.run: FlightRun | None = None  # the flight under way, else the last one
        # commands go out: cleared, by anything, the moment commanding must stop (checked before every send)
        self.commanding = False
        self.stop_reason: FlightStop | None = None  # why the flight task was cancelled
        self.position_event = asyncio.Event()  # a usable LOCAL_POSITION_NED arrived
        self.heartbeat_event = asyncio.Event()
        self.link_return_mode = ""  # set by an abort during a lost link: the mode to ask for when it returns
        self.link_return_asked_at = 0.0
        self.lost_at = 0.0  # when the current link loss was declared
        self.left_holding = False  # the last flight ended with "RL supervisor off (...): GUIDED holds"
        # the autopilot, when first heard (at start, or again after a silence) while idle, was armed in GUIDED:
        # a flight nobody here commands (this daemon restarted mid-flight?); until it leaves armed GUIDED
        self.orphan_guided = False
        self._task: asyncio.Task[None] | None = None
        self._mode_lock = asyncio.Lock()  # one abort/land at a time: exactly one mode request each
        self._heartbeat_prev_rx = 0.0
        vehicle.add_listener(self.on_message)

    @property
    def events(self) -> list[str]:
        """The latest reports (for `supervisor status`)."""
        return self.reports.events

    @property
    def flight_log(self) -> FlightLog | None:
        return self.reports.flight_log

    @property
    def legs(self) -> list[Leg]:
        return self.run.legs if self.run is not None else []

    @property
    def leg_index(self) -> int:
        return self.run.leg_index if self.run is not None else -1

    # -- inputs from the link --------------------------------------------------------------------------
    def on_message(self, msg: Any, t_rx: float) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            if self.telemetry.position_rx == t_rx:  # a usable position (a non-finite one is none)
                self.position_event.set()
        elif kind == "MISSION_CURRENT":
            self._check_mission(t_rx)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self._check_target()
        elif kind == "HEARTBEAT":
            self.heartbeat_event.set()
            if self.telemetry.heartbeat_rx != t_rx:  # not the vehicle's (a GCS-typed HEARTBEAT from its ids)
                return
            prev, self._heartbeat_prev_rx = self._heartbeat_prev_rx, t_rx
            if not self.commanding or self.run is None:
                heard_anew = not prev or t_rx - prev > self.settings.link.heartbeat_timeout_s
                self._check_orphan(heard_anew)
                return
            mode = self.telemetry.mode
            if mode != GUIDED and mode not in self.modes.expected:
                # never fight the pilot: stop before anything else runs on this loop
                self.commanding = False
                self.stop(PilotOverride(f"pilot override: mode changed to {mode_name(mode)} "
                                        f"during {self.where()}{self.autopilot_says()}", kind="override"))
            elif self.telemetry.armed:
                self.run.armed_seen = True
            elif self.run.armed_seen:
                # disarmed in GUIDED (a disarm switch, a forced disarm, a crash check): nothing to fly any more,
                # and a re-arm must not find us streaming targets
                self.commanding = False
                self.stop(Disarmed(f"autopilot disarmed during {self.where()}{self.autopilot_says()}: "
                                   "commanding stopped", kind="disarmed"))

    def _check_orphan(self, heard_anew: bool) -> None:
        """The autopilot heard for the first time (start-up, or the link back after a silence) while no flight
        runs here, armed in GUIDED: its flight is commanded by nobody (a daemon killed mid-flight, or one that
        restarted), and GUIDED hovers on its last target for ever. Say so (log, ground station, status) and
        let `supervisor abort` ask for the abort mode; never resume the flight."""
        t = self.telemetry
        armed_guided = t.armed and t.mode == GUIDED
        if self.orphan_guided:
            if not armed_guided:
                self.orphan_guided = False
                self.report(f"the vehicle left armed GUIDED (now {mode_name(t.mode)}"
                            f"{'' if t.armed else ', disarmed'}): no longer reported as not commanded", logging.INFO)
            return
        if (not heard_anew or not armed_guided or self.left_holding or self.state != State.IDLE
                or (self._task is not None and not self._task.done())):
            return
        self.orphan_guided = True
        text = (f"the vehicle is armed in GUIDED and this daemon is not commanding it (a daemon restarted "
                f"mid-flight?): GUIDED holds its last target; `supervisor abort` asks for "
                f"{self.settings.flight.abort_mode.upper()}; nothing resumes by itself")
        self.last_outcome, self.last_error = "orphan_guided", text
        self.report(text)
        self.vehicle.send_statustext(MAV_SEVERITY_WARNING, ORPHAN_TEXT)
        self.report(f"told the ground station: {ORPHAN_TEXT!r}", logging.INFO)

    def _check_mission(self, t_rx: float) -> None:
        """The mission on the autopilot cleared or replaced (MISSION_CURRENT.total changed) since this flight
        downloaded it: the legs being flown are not the operator's mission any more. Stop commanding at once;
        the flight's end asks for ``flight.abort_mode`` (the path it would fly is not the one on the vehicle)."""
        if self.run is None:
            return
        seen = self.run.mission_seen
        base, now = seen.total, self.telemetry.mission_total
        if base is None or now is None or now == base or t_rx <= seen.at_s:
            return
        if self.state not in (State.PREFLIGHT, State.TAKEOFF, State.FLYING):
            return
        self.commanding = False
        what = "cleared" if now == 0 else f"{now} now"
        self.stop(MissionChanged(f"mission changed on the autopilot during {self.where()} ({base} items when "
                                 f"downloaded, {what}): commanding stopped; `supervisor fly` flies the mission "
                                 "the autopilot holds now", kind="mission_changed"))

    def _check_target(self) -> None:
        """The autopilot's GUIDED target, reported while we fly the legs: another controller's target, or our
        setpoints not taken, stop commanding (no mode asked for: the vehicle is left to them)."""
        if not (self.commanding and self.state == State.FLYING and self.run is not None):
            return
        stop = self.run.watch.verdict(self.where())
        if stop is not None:
            self.commanding = False
            self.stop(stop)

    def where(self) -> str:
        """The flight's stage, for a report: preflight, the take-off, leg n/N."""
        if self.state == State.PREFLIGHT:
            return "preflight"
        if self.state == State.TAKEOFF or self.leg_index < 0:
            return "the take-off"
        return f"leg {self.leg_index + 1}/{len(self.legs)}"

    def autopilot_says(self, since: float | None = None) -> str:
        """The autopilot's latest STATUSTEXT since ``since`` (default: the last 2 s; a failsafe names itself
        there), as a suffix for a report."""
        since = time.monotonic() - 2.0 if since is None else since
        texts = [s.text for s in self.telemetry.statustexts if s.rx_wall >= since]
        return f" (autopilot: {texts[-1]})" if texts else ""

    def stop(self, reason: FlightStop) -> None:
        """End the flight task (the first reason given is the one reported)."""
        if self.stop_reason is None:
            self.stop_reason = reason
        if self._task is not None and not self._task.done():
            self._task.cancel()

    # -- operator requests -------------------------------------------------------------------------------
    def request_fly(self, no_policy: bool = False) -> str:
        """Start a flight. :raises RuntimeError: when one is already running (the message says which state)."""
        if self._task is not None and not self._task.done():
            raise RuntimeError(f"cannot fly: a flight is in progress (state {self.state})")
        self.stop_reason = None
        self.use_policy = self.policy is not None and not no_policy
        self._task = asyncio.get_running_loop().create_task(self._flight(), name="flight")
        return "flight started" + ("" if self.use_policy else " (plain legs, no policy)")

    async def _flight(self) -> None:
        self.flights += 1
        self.last_error, self.last_outcome = "", ""
        self.link_return_mode = ""
        self.modes.accepted = False
        self.run = FlightRun(self)
        await self.run.fly()

    async def request_abort(self, reason: str = "operator abort") -> str:
        """Stop commanding at once and ask for the configured abort mode (BRAKE by default).

        A second abort while one is under way waits for it and finds the flight over: one mode request only."""
        self.commanding = False
        async with self._mode_lock:
            return await self._abort(reason)

    async def _abort(self, reason: str) -> str:
        was = self.state
        mode = self.settings.flight.abort_mode.upper()
        if self._link_down():
            return f"aborted ({reason}); {self._ask_when_link_returns(mode, reason)}"
        await self._end_flight(FlightStop(reason, kind="abort"))
        # idle, but the last flight left the vehicle holding in GUIDED and told the ground station so: the
        # operator's abort is what that message invites, and it must not be a no-op
        if self.telemetry.mode == GUIDED and (was != State.IDLE or self.left_holding or self.orphan_guided):
            error = await self.modes.logged(mode, why=reason)
            if error:
                raise CommandError(f"aborted ({reason}): commanding stopped, but {mode} was refused: {error}; "
                                   f"the vehicle is in {mode_name(self.telemetry.mode)}")
            self.left_holding = self.orphan_guided = False
            return f"aborted ({reason}); {mode} accepted"
        return f"aborted ({reason}); mode left as {mode_name(self.telemetry.mode)}"

    def _link_down(self) -> bool:
        """Waiting for a lost link that has sent no HEARTBEAT since: a command now would go nowhere."""
        return self.state == State.LINK_LOST and self.telemetry.heartbeat_rx <= self.lost_at

    def _ask_when_link_returns(self, mode: str, reason: str) -> str:
        """An abort/land during a lost link: a mode request now would go nowhere, and cancelling the wait would
        lose the request the link's return brings, so keep waiting and ask for ``mode`` then. Returns the reply."""
        t = self.telemetry
        self.link_return_mode, self.link_return_asked_at = mode, time.monotonic()
        self.report(f"{reason} while the link is lost: {mode} will be asked for when it returns")
        return (f"commanding had already stopped (link lost); {mode} will be asked for when the link returns "
                f"(vehicle last seen in {mode_name(t.mode)} {t.age_s(t.heartbeat_rx):.1f} s ago)")

    async def request_land(self) -> str:
        """Stop commanding and switch to LAND. :raises CommandError: when the autopilot refuses LAND."""
        self.commanding = False
        async with self._mode_lock:
            if self._link_down():
                return self._ask_when_link_returns("LAND", "operator requested LAND")
            await self._end_flight(FlightStop("operator requested LAND", kind="abort"))
            error = await self.modes.logged("LAND", why="operator requested LAND")
        if error:
            raise CommandError(f"LAND refused: {error}; the vehicle is in {mode_name(self.telemetry.mode)}")
        return "LAND accepted"

    async def shutdown(self, reason: str = "SIGTERM") -> None:
        """Stop commanding (no mode change: the autopilot holds the last position target) and end the flight."""
        self.commanding = False
        await self._end_flight(FlightStop(f"daemon stopping ({reason}): commanding stopped", kind="shutdown"))

    async def _end_flight(self, reason: FlightStop, timeout_s: float = 5.0) -> None:
        """Cancel the flight task and wait for it (cancelling again if a cancel was absorbed)."""
        deadline = time.monotonic() + timeout_s
        while self._task is not None and not self._task.done() and time.monotonic() < deadline:
            self.stop(reason)
            await asyncio.wait([self._task], timeout=0.2)

    # -- status and reports ------------------------------------------------------------------------------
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
            "orphan_guided": self.orphan_guided,
            "flights": self.flights,
            "setpoints_sent": self.vehicle.setpoints_sent,
            "flight_log": str(self.flight_log.path) if self.flight_log is not None else None,
        }

    def set_state(self, state: State, detail: str = "") -> None:
        self.state = state
        line = f"{state}" + (f": {detail}" if detail else "")
        log.info("state %s", line)
        self.reports.event("state", state=str(state), detail=detail)
        if self.on_state is not None:
            self.on_state(line)

    def report(self, text: str, level: int = logging.WARNING) -> None:
        self.reports.report(text, level)
