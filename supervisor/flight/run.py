"""One flight, from preflight to its end: take-off, the leg loop paced by the autopilot's clock, the stops.

``FlightRun.fly`` is the flight task; ``_fly_legs`` loops over the legs and their position samples.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from mission.legs import Leg
from mission.model import Mission
from supervisor.authority import AuthorityMonitor
from supervisor.flight import endings, takeoff
from supervisor.flight.preflight import Home, MissionSeen, Preflight, plan_legs, take_home
from supervisor.flight.reports import flight_summary, log, write_start
from supervisor.flight.setpoint import guard_limits, step, yaw_to_hold
from supervisor.flight.stops import (
    GUIDED,
    AuthorityLost,
    CorridorBreach,
    FlightStop,
    LinkLost,
    MissionChanged,
    PilotOverride,
    PreflightError,
    State,
)
from supervisor.flight.target_watch import TargetWatch
from supervisor.flightlog import FlightLog, prune
from supervisor.guard import GuardLimits
from supervisor.policy import ACTION_SIZE
from supervisor.report_format import summary_inline
from supervisor.telemetry import mode_name
from supervisor.vehicle import CommandError

if TYPE_CHECKING:
    from supervisor.flight.machine import Executor

# LOCAL_POSITION_NED up to this much older than the last one used is a late duplicate; further back is a reboot
REORDER_TOLERANCE_MS = 1000


class FlightRun:
    """One flight's state and task. The executor (``ex``) owns what outlives it: the state, whether commands
    go out (``ex.commanding``, cleared by a pilot's override at once), the reports and the mode requests."""

    def __init__(self, ex: Executor) -> None:
        self.ex = ex
        self.settings = ex.settings
        self.telemetry = ex.telemetry
        self.vehicle = ex.vehicle
        self.reports = ex.reports
        self.policy = ex.policy if ex.use_policy else None  # None: the plain legs fly
        self.legs: list[Leg] = []
        self.leg_index = -1
        self.mission: Mission | None = None
        self.home: Home | None = None
        self.mission_seen = MissionSeen()
        self.watch = TargetWatch(self.telemetry, self.vehicle, setpoints_at_start=self.vehicle.setpoints_sent)
        self.armed_seen = False  # the HEARTBEAT showed the vehicle armed while we were commanding
        self.commanded = False  # this flight commanded the vehicle (take-off or setpoints)
        self.armed_at = 0.0
        self.yaw_hold_rad: float | None = None
        self.authority: AuthorityMonitor | None = None  # from the ANGLE_MAX read at preflight; None = unwatched
        self.previous_action = np.zeros(ACTION_SIZE)  # the policy's last action this flight (contract v2 sees it)
        self.latencies_us: list[float] = []
        self.inference_us: list[float] = []
        self._position_seen = False

    async def fly(self) -> None:
        ex, flight, t, logs = self.ex, self.settings.flight, self.telemetry, self.settings.log
        try:
            if logs.keep_flights > 0:  # room for this flight's log (a directory not made yet holds none)
                prune(logs.flight_dir, logs.keep_flights - 1)
            self.reports.flight_log = FlightLog(logs.flight_dir)
        except OSError as exc:
            ex.last_error = f"cannot write flight log in {logs.flight_dir}: {exc}"
            log.error("%s", ex.last_error)
            self.reports.flight_log = None
            return
        log.info("flight %d: log %s", ex.flights, self.reports.flight_log.path)
        outcome = "completed"
        try:
            ex.set_state(State.PREFLIGHT)
            preflight = Preflight(ex.config, self.settings, self.vehicle, self.policy, ex.contract,
                                  ex.mission_loader, self.reports, self.mission_seen)
            self.legs = preflight.legs  # filled as preflight plans them
            found = await preflight.run()
            self.mission = found.mission
            self.watch.usable = found.target_check
            self.authority = found.authority
            if t.landed:
                if not flight.takeoff:
                    raise PreflightError("vehicle is on the ground and flight.takeoff is false")
                ex.set_state(State.TAKEOFF, f"{flight.takeoff_alt_m:.1f} m")
                await takeoff.take_off(self)
                await takeoff.home_since(self, self.armed_at)
            else:
                # asked for even when the last HEARTBEAT said GUIDED: that may be older than a mode change just
                # made (our own BRAKE after an abort; ArduPilot sends HEARTBEAT at 1 Hz), and ArduCopter's
                # set_mode returns at once, without re-initialising the mode, when it is in GUIDED already
                await ex.modes.checked("GUIDED")
            # the first leg starts where the vehicle is now: after a take-off that is up at the take-off
            # altitude, not on the ground where preflight planned (and checked) the mission
            # (and from the latest home: ArduPilot sets home again when it arms)
            self.home = take_home(t)
            try:
                self.legs = plan_legs(self.mission, ex.contract, flight, self.home, t.position_ned_m)
            except PreflightError as exc:
                raise FlightStop(exc.reason.replace("preflight: ", "", 1), kind="plan_failed") from None
            self.yaw_hold_rad = None
            if flight.hold_yaw:
                self.yaw_hold_rad, said = yaw_to_hold(t, self.legs)
                if said:
                    ex.report(said)
            if self.reports.flight_log is not None:
                write_start(self.reports.flight_log, t, self.policy, ex.contract, ex.config, self.legs, self.home.ned_m)
            ex.set_state(State.FLYING, f"{len(self.legs)} legs, policy {'on' if self.policy is not None else 'off'}")
            await self._fly_legs()
            ex.commanding = False
            self.mission_seen.total = None  # flown: a mission uploaded from now on is for the next flight
            ex.set_state(State.ENDING)
            await endings.end_action(self)
        except asyncio.CancelledError:
            ex.commanding = False
            stop = ex.stop_reason or FlightStop("flight cancelled", kind="abort")
            outcome = stop.kind
            ex.last_error = stop.reason
            ex.report(stop.reason)
            if isinstance(stop, MissionChanged) and self.commanded:
                if t.mode == GUIDED:
                    mode = flight.abort_mode.upper()
                    error = await ex.modes.logged(mode, why="mission changed")
                    ex.last_error += f"; asked for {mode}" + (f", refused: {error}" if error else "")
                else:  # a pilot or a failsafe has it already: say so rather than nothing
                    ex.last_error += f"; the vehicle is in {mode_name(t.mode)}: no mode asked for"
        except LinkLost as exc:
            ex.commanding = False
            outcome = exc.kind  # link_lost, or position_lost (HEARTBEATs on, no usable position)
            ex.last_error = exc.reason
            ex.report(exc.reason)
            await endings.after_link_loss(self)
        except FlightStop as exc:
            ex.commanding = False
            outcome = exc.kind if exc.kind != "error" else "failed"  # words for the operator, not class names
            ex.last_error = exc.reason
            ex.report(exc.reason)
            if isinstance(exc, CorridorBreach) and t.mode == GUIDED:
                await ex.modes.logged(flight.on_corridor_breach.upper(), why="corridor breach")
            elif isinstance(exc, AuthorityLost) and t.mode == GUIDED:
                await endings.on_authority_lost(self)
        except CommandError as exc:
            ex.commanding = False
            outcome = "command_failed"
            ex.last_error = str(exc)
            ex.report(str(exc))
        except Exception as exc:  # a bug must not leave the vehicle commanded: stop and report
            ex.commanding = False
            outcome = "internal_error"
            ex.last_error = f"internal error: {type(exc).__name__}: {exc}"
            log.exception("flight failed")
            ex.report(ex.last_error, logging.ERROR)
        finally:
            ex.commanding = False
            self.reports.flush_repeats()
            ex.last_outcome = outcome
            endings.tell_the_pilot(self, outcome)
            summary = self.summary()
            ex.set_state(State.IDLE, f"last flight {outcome}" + (f": {ex.last_error}" if ex.last_error else ""))
            flight_log = self.reports.flight_log
            if flight_log is not None:
                flight_log.write("end", t.boot_ms / 1000.0, outcome=outcome, error=ex.last_error, summary=summary)
                flight_log.close()
            log.info("flight %d ended: %s; %s", ex.flights, outcome, summary_inline(summary))

    def summary(self) -> dict[str, object]:
        return flight_summary(self.reports.flight_log, self.ex.flights, self.ex.last_outcome, len(self.legs),
                              self.leg_index, self.latencies_us)

    async def next_position(self) -> None:
        """Wait for a fresh LOCAL_POSITION_NED; stale telemetry (wall clock) is a lost link."""
        ex = self.ex
        if self._position_seen:
            self.reports.log_telemetry(self.leg_index, self.settings.log.telemetry_every)
        self._position_seen = True
        timeout_s = self.settings.flight.telemetry_timeout_s
        ex.position_event.clear()
        try:
            async with asyncio.timeout(timeout_s):
                await ex.position_event.wait()
        except TimeoutError:
            t = self.telemetry
            if t.age_s(t.position_unusable_rx) <= timeout_s:  # they come, but say no position: as good as lost
                raise LinkLost(f"position lost: LOCAL_POSITION_NED with a non-finite position "
                               f"({', '.join(t.position_unusable_fields)}) and no usable one for {timeout_s:.2f} s "
                               f"during {ex.where()}; commanding stopped", kind="position_lost") from None
            raise LinkLost(f"link lost: no LOCAL_POSITION_NED for {timeout_s:.2f} s during {ex.where()}; "
                           "commanding stopped", kind="link_lost") from None
        t = self.telemetry
        if not t.state_fresh(timeout_s):
            raise LinkLost(f"link lost: ATTITUDE older than {timeout_s:.2f} s; commanding stopped", kind="link_lost")
        if not t.heartbeat_fresh(self.settings.link.heartbeat_timeout_s):
            raise LinkLost("link lost: no autopilot HEARTBEAT; commanding stopped", kind="link_lost")
        if ex.commanding and t.mode != GUIDED:
            raise PilotOverride(f"pilot override: mode is {mode_name(t.mode)}", kind="override")

    async def _fly_legs(self) -> None:
        """The leg loop: each leg, each fresh position sample; a setpoint when one is due."""
        ex, t = self.ex, self.telemetry
        leg_timeout_s = self.settings.flight.leg_timeout_s
        period_ms = ex.contract.action_period_s * 1000.0
        ex.commanding = self.commanded = True
        self.previous_action = np.zeros(ACTION_SIZE)
        ex.left_holding = ex.orphan_guided = False  # commanded by this flight now (a flight that stops
        # before this, in preflight, leaves the vehicle as it found it: still for `abort` to brake)
        for leg in self.legs:
            self.leg_index = leg.index
            self.reports.event("leg", leg=leg.index, target_ned_m=leg.target_ned_m)
            limits = guard_limits(ex.contract, self.settings.flight, leg)
            prev_offset: np.ndarray | None = None
            last_sp_boot: int | None = None
            next_due_ms = -math.inf
            leg_start_boot = t.position_boot_ms
            reached_boot: int | None = None
            first = True
            while True:
                if not first:
                    await self.next_position()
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
                    self.reports.event("leg_reached", leg=leg.index, position_ned_m=pos)
                if reached_boot is not None and boot - reached_boot >= leg.hold_s * 1000.0:
                    break
                why = self.authority.update(boot / 1000.0, *t.euler_rad[:2], t.velocity_ned_mps, pos,
                                            leg.target_ned_m) if self.authority is not None else None
                if why:
                    raise AuthorityLost(f"{why}, during {ex.where()}: legs stopped", kind="authority_lost")
                if boot - leg_start_boot > leg_timeout_s * 1000.0:
                    raise FlightStop(f"leg {leg.index + 1}/{len(self.legs)} not reached within "
                                     f"{leg_timeout_s:.0f} s (autopilot time)", kind="leg_timeout")
                if boot < next_due_ms:
                    continue
                # f_RL on the autopilot's clock: the next action is due one period after this one was due
                # (not after it was taken), so telemetry jitter does not slow the average rate
                next_due_ms = max(next_due_ms + period_ms, boot + period_ms * 0.5) \
                    if math.isfinite(next_due_ms) else boot + period_ms
                dt_s = 0.0 if last_sp_boot is None else (boot - last_sp_boot) / 1000.0
                prev_offset = self._command(leg, limits, prev_offset, dt_s, boot)
                last_sp_boot = boot

    def _command(self, leg: Leg, limits: GuardLimits, prev_offset: np.ndarray | None, dt_s: float,
                 boot: int) -> np.ndarray | None:
        """One setpoint: observation → policy → guard (setpoint.step) → SET_POSITION_TARGET_LOCAL_NED, logged.
        Returns the offset sent (the previous one when nothing went out)."""
        t_start = time.perf_counter()
        t = self.telemetry
        s = step(self.ex.contract, self.policy, t, self.legs, leg, limits, prev_offset, dt_s, self.yaw_hold_rad,
                 self.previous_action)
        self.previous_action = s.previous_action
        if s.inference_us is not None:
            self.inference_us.append(s.inference_us)
        if s.breach:  # reported once, as the flight's end
            raise CorridorBreach(s.breach, kind="corridor_breach")
        for text in s.events:
            self.reports.report_repeating(text)
        if s.setpoint_ned_m is None or not (self.ex.commanding and t.mode == GUIDED):
            return prev_offset
        self.vehicle.send_position_target(s.setpoint_ned_m, s.yaw_rad, boot)
        compute_us = (time.perf_counter() - t_start) * 1e6
        latency_us = (time.monotonic() - t.position_rx) * 1e6
        self.latencies_us.append(latency_us)
        if self.reports.flight_log is not None:
            self.reports.flight_log.write("setpoint", boot / 1000.0, leg=leg.index, observation=s.observation,
                                          action=s.action, offset_ned_m=s.offset_ned_m,
                                          setpoint_ned_m=s.setpoint_ned_m, target_ned_m=leg.target_ned_m,
                                          position_ned_m=t.position_ned_m,
                                          cross_track_m=leg.cross_track_m(t.position_ned_m),
                                          guarded=s.guarded, latency_us=round(latency_us, 1),
                                          compute_us=round(compute_us, 1))
        return s.offset_ned_m
