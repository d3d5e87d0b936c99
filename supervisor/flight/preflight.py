"""Preflight: the checks before anything is armed or commanded, giving a typed ``PreflightResult``.

Link and failsafe, position and home, the mission (downloaded, planned as legs), the policy's file, contract
and gains, the sticks LOITER would need, and whether the GUIDED target can be watched.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission.legs import Leg
from mission.model import Mission, Origin
from supervisor.authority import AuthorityLimits, AuthorityMonitor, angle_max_rad
from supervisor.config import Config, FlightSettings, Settings
from supervisor.flight.reports import Reports, log
from supervisor.flight.stops import FlightStop, PreflightError
from supervisor.flight.target_watch import GUID_OPTION_WPNAV_FOR_POSITION
from supervisor.policy import Contract, NumpyPolicy
from supervisor.telemetry import Telemetry, mode_name
from supervisor.vehicle import CommandError, Vehicle

MAV_STATE_CRITICAL = 5  # HEARTBEAT system_status from here up: a failsafe, an emergency, termination
MAV_STATE_NAMES = {5: "CRITICAL", 6: "EMERGENCY", 7: "POWEROFF", 8: "FLIGHT_TERMINATION"}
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
RC_CHANNELS_WAIT_S = 3.0  # RC_CHANNELS is asked for at 2 Hz: this long without one is no RC input (wall s)


@dataclass(frozen=True)
class Home:
    """The frame the mission is planned in: home as the autopilot last reported it."""

    origin: Origin
    ned_m: np.ndarray


@dataclass
class MissionSeen:
    """The mission items the autopilot held when this flight downloaded its mission (MISSION_COUNT, home
    excluded, as MISSION_CURRENT.total counts them), and when: ``total`` None = nothing to compare with.
    Filled as soon as the download ends, so a mission changed during the rest of preflight is seen too."""

    total: int | None = None
    at_s: float = 0.0


@dataclass(frozen=True)
class PreflightResult:
    """What preflight found: the mission, its legs as planned from where the vehicle is, home, and whether
    POSITION_TARGET_LOCAL_NED can tell another controller's target (GUID_OPTIONS)."""

    mission: Mission
    legs: list[Leg]
    home: Home
    target_check: bool
    authority: AuthorityMonitor | None  # the beyond-authority watch for the autopilot's ANGLE_MAX; None = unwatched


class Preflight:
    """One flight's preflight; ``await Preflight(...).run()`` raises ``PreflightError`` naming the first problem."""

    def __init__(self, config: Config, settings: Settings, vehicle: Vehicle, policy: NumpyPolicy | None,
                 contract: Contract, mission_loader: Callable[[float], Awaitable[Mission | None]] | None,
                 reports: Reports, mission_seen: MissionSeen) -> None:
        self.config = config
        self.settings = settings
        self.vehicle = vehicle
        self.telemetry: Telemetry = vehicle.telemetry
        self.policy = policy  # None: the plain legs fly, nothing of a policy is checked
        self.contract = contract
        self.mission_loader = mission_loader
        self.reports = reports
        self.mission_seen = mission_seen
        self.deadline = time.monotonic() + settings.flight.preflight_timeout_s
        # the legs as planned, filled in place once planned: the run holds this list from the start, so status
        # shows them at once, and a flight that fails later in preflight still reports them
        self.legs: list[Leg] = []

    async def run(self) -> PreflightResult:
        from mission.mavlink_items import mavlink_seqs, unexecuted_report

        flight, t = self.settings.flight, self.telemetry
        hb_timeout = self.settings.link.heartbeat_timeout_s
        await self._wait_until(lambda: t.heartbeat_fresh(hb_timeout), "link (autopilot HEARTBEAT)")
        if t.system_status >= MAV_STATE_CRITICAL:
            # a failsafe is active (ArduCopter's HEARTBEAT says CRITICAL while any failsafe has triggered): its
            # RTL/LAND must not be undone by our GUIDED, nor a flight begun under a lost GCS or a low battery
            said = [s.text for s in t.statustexts if "failsafe" in s.text.lower()]
            raise PreflightError(f"preflight: the autopilot reports a failsafe (HEARTBEAT system_status "
                                 f"{MAV_STATE_NAMES.get(t.system_status, t.system_status)}"
                                 + (f", latest: {said[-1]!r}" if said else "")
                                 + f"); not taking the vehicle out of {mode_name(t.mode)}: clear the failsafe first")
        try:
            await self._wait_until(lambda: t.state_fresh(flight.telemetry_timeout_s),
                                   "position estimate (LOCAL_POSITION_NED and ATTITUDE)",
                                   ("LOCAL_POSITION_NED", "ATTITUDE"))
        except PreflightError as exc:
            if t.age_s(t.position_unusable_rx) > flight.telemetry_timeout_s:
                raise
            raise PreflightError(f"{exc.reason}: LOCAL_POSITION_NED comes with a non-finite position "
                                 f"({', '.join(t.position_unusable_fields)})") from None
        if t.home_ned_m is None:
            try:
                await self.vehicle.request_message("HOME_POSITION")
            except CommandError as exc:
                log.warning("HOME_POSITION request: %s", exc)
            await self._wait_until(lambda: t.home_ned_m is not None,
                                   "HOME_POSITION (the autopilot sets home once it has a position fix)",
                                   ("HOME_POSITION",))
        mission = await self._download()
        home = take_home(t)
        # refuses an unusable mission before anything is armed
        legs = plan_legs(mission, self.contract, flight, home, t.position_ned_m)
        self.legs.extend(legs)
        seqs = mavlink_seqs(mission)
        with_speed = [seqs[n] for n, item in enumerate(mission.items) if item.speed_mps is not None]
        if with_speed:
            where = f"item{'s' if len(with_speed) > 1 else ''} {', '.join(map(str, with_speed))}"
            self.reports.report(f"preflight: the mission's speed changes (before {where}) are "
                                "not flown: the legs fly at the autopilot's WPNAV_SPEED, the speed a policy is "
                                "trained and checked at")
        unexecuted = unexecuted_report(mission)  # camera, servo, ROI ... items: AUTO would run them, GUIDED won't
        if unexecuted:
            self.reports.report(f"preflight: {unexecuted}")
        if self.policy is not None:  # the policy's contract and gains
            self._check_policy_file()
            mismatch = contract_mismatch(self.policy.contract, self.config)
            if mismatch:
                raise PreflightError(f"preflight: policy contract does not match the configuration: {mismatch}")
            await self._check_gains()
        if loiter_keys(flight) and not t.rc_rx:
            # RC_CHANNELS is asked for at 2 Hz as the link comes up: a flight started at once must not read
            # "no RC_CHANNELS" into a receiver that simply has not been heard yet
            now = time.monotonic()
            until = now + min(RC_CHANNELS_WAIT_S, max(self.deadline - now, 0.0) / 3)  # time left for the rest
            while not t.rc_rx and time.monotonic() < until:
                await asyncio.sleep(0.02)
        warning = check_sticks(flight, t)
        if warning:
            self.reports.report(warning)
        authority = await self._authority_monitor()
        return PreflightResult(mission=mission, legs=legs, home=home, target_check=await self._target_check_usable(),
                               authority=authority)

    async def _authority_monitor(self) -> AuthorityMonitor | None:
        """The beyond-authority watch (supervisor.authority) for the autopilot's own ANGLE_MAX (cdeg; ATC_ANGLE_MAX,
        deg, where that is its name), read within the preflight deadline; unread or out of range, the flight goes
        unwatched, said so. (PSC_ANGLE_MAX, 0 by default, is not read: set, it caps GUIDED's lean below ANGLE_MAX.)"""
        flight = self.settings.flight
        off = "the beyond-authority check (wind needing more lean than ANGLE_MAX) is off"
        try:
            remaining_s = self.deadline - time.monotonic()
            if remaining_s <= 0.05:
                raise CommandError("no time left within flight.preflight_timeout_s")
            timeout_s = min(self.vehicle.command_timeout_s, remaining_s / 5)
            try:
                cdeg = await self.vehicle.read_param("ANGLE_MAX", timeout_s=timeout_s, retries=1)
            except CommandError:  # ArduPilot after 4.6 (master) names it ATC_ANGLE_MAX, in degrees
                cdeg = 100.0 * await self.vehicle.read_param("ATC_ANGLE_MAX", timeout_s=timeout_s, retries=1)
            limits = AuthorityLimits(angle_max_rad(cdeg), lean_fraction=flight.authority_lean_fraction,
                                     window_s=flight.authority_window_s,
                                     min_progress_mps=flight.authority_min_progress_mps,
                                     recover_s=flight.authority_recover_s)
        except (CommandError, ValueError) as exc:
            self.reports.report(f"preflight warning: ANGLE_MAX not usable ({exc}): {off}")
            return None
        return AuthorityMonitor(limits)

    async def _wait_until(self, predicate: Callable[[], bool], what: str, messages: tuple[str, ...] = ()) -> None:
        """Wait for ``predicate``; at the deadline, say what was missing and why the autopilot refused to
        stream any of ``messages``."""
        while not predicate():
            if time.monotonic() >= self.deadline:
                refused = [self.vehicle.interval_errors[m] for m in messages if m in self.vehicle.interval_errors]
                raise PreflightError(f"preflight: {what} not available within "
                                     f"{self.settings.flight.preflight_timeout_s:.1f} s"
                                     + (f" ({'; '.join(refused)})" if refused else ""))
            await asyncio.sleep(0.02)

    async def _download(self) -> Mission:
        """The mission, from the autopilot, within what is left of the deadline (the transfer itself gives up)."""
        t = self.telemetry
        if self.mission_loader is None:
            raise PreflightError("preflight: no mission source configured")
        budget_s = max(self.deadline - time.monotonic(), 1.0)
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
        if t.mission_count_rx > count_rx and t.mission_count is not None:  # the MISSION_COUNT of this download
            self.mission_seen.total, self.mission_seen.at_s = max(t.mission_count - 1, 0), time.monotonic()
        if "MISSION_CURRENT" in self.vehicle.interval_errors:
            self.reports.report(f"preflight warning: a mission cleared or replaced on the autopilot during the "
                                f"flight will not be noticed ({self.vehicle.interval_errors['MISSION_CURRENT']})")
        return mission

    async def _target_check_usable(self) -> bool:
        """Whether POSITION_TARGET_LOCAL_NED shows our setpoints, so that it can tell another controller's
        target or setpoints not followed: not with GUID_OPTIONS bit 6 (WPNavUsedForPosControl), whose position
        targets ArduCopter hands to WPNav without storing the target it reports. Read last, within what is left
        of the preflight deadline; unread, the check is off (a wrong "not followed" would end a good flight)."""
        remaining_s = self.deadline - time.monotonic()
        off = "the GUIDED target check (another controller's target, setpoints not followed) is off"
        try:
            if remaining_s <= 0.05:
                raise CommandError("no time left within flight.preflight_timeout_s")
            value = await self.vehicle.read_param("GUID_OPTIONS", timeout_s=min(self.vehicle.command_timeout_s,
                                                                                 remaining_s / 2), retries=1)
        except CommandError as exc:
            self.reports.report(f"preflight: GUID_OPTIONS not read ({exc}): {off}", logging.INFO)
            return False
        if int(value) & GUID_OPTION_WPNAV_FOR_POSITION:
            self.reports.report(f"preflight: GUID_OPTIONS {int(value)} has bit 6 (WPNav for position control), so "
                                f"the autopilot does not report the setpoints as its target: {off}")
            return False
        return True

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
            self.reports.report(f"preflight warning: policy file {path} changed on disk since the daemon started "
                                f"({now}, loaded {self.policy.sha256[:12]}): flying the policy loaded at start; "
                                "restart the service on the ground to load the new file")

    async def _check_gains(self) -> None:
        """Compare the autopilot's live gains with the policy's trained ones, within the preflight deadline.

        Simulator-only settings (``SIM_*``) that the autopilot does not have are noted, not counted: a real
        ArduPilot has no SIM_ATT_RATE_HZ, and its absence says nothing about the gains. Parameters the autopilot
        learns in flight (``LEARNED_PARAMS``) are not compared at all."""
        assert self.policy is not None
        trained = {k: v for k, v in self.policy.metadata.gains.items() if k not in LEARNED_PARAMS}
        if not trained:
            self.reports.report("preflight: the policy file records no trained gains; cannot compare", logging.INFO)
            return
        tol = self.settings.policy.gain_tolerance
        tries = min(self.vehicle.command_retries, 2) + 1
        diffs, absent, unchecked = [], [], []
        for name, value in sorted(trained.items()):
            remaining_s = self.deadline - time.monotonic()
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
            self.reports.report(f"preflight: simulator-only settings not on this autopilot (not compared): "
                                f"{', '.join(absent)}", logging.INFO)
        if unchecked:
            diffs.append(f"{len(unchecked)} not read within flight.preflight_timeout_s "
                         f"({self.settings.flight.preflight_timeout_s:g} s): {', '.join(unchecked)}")
        if diffs:
            text = "autopilot gains differ from the policy's trained gains: " + ", ".join(diffs)
            if self.settings.policy.gain_mismatch == "refuse":
                raise PreflightError("preflight: " + text)
            self.reports.report("preflight warning: " + text)


def loiter_keys(settings: FlightSettings) -> list[str]:
    """The flight settings that ask for LOITER (which follows the pilot's throttle stick)."""
    return [k for k in LOITER_KEYS if getattr(settings, k) == "loiter"]


def check_sticks(settings: FlightSettings, t: Telemetry) -> str:
    """The preflight warning ('' for none) when the configuration may ask for LOITER and RC_CHANNELS does not
    show a throttle held in the deadband: LOITER follows the pilot's throttle stick, and with no RC input, or
    the stick below its deadband, ArduPilot descends at PILOT_SPEED_DN until it hits the ground."""
    keys = loiter_keys(settings)
    if not keys:
        return ""
    if not t.rc_rx:
        seen = "no RC_CHANNELS from the autopilot"
    elif t.rc_chancount == 0:
        seen = "RC_CHANNELS shows no RC receiver (chancount 0)"
    elif t.rc_throttle_pwm < THROTTLE_HOLD_MIN_PWM:
        seen = f"RC3 (throttle) reads {t.rc_throttle_pwm} µs, below the mid-stick deadband"
    else:
        return ""
    return (f"preflight warning: flight.{' and flight.'.join(keys)} {'asks' if len(keys) == 1 else 'ask'} "
            f"for LOITER, but {seen}: "
            "LOITER follows the throttle stick and without a pilot holding it mid it descends at "
            "PILOT_SPEED_DN until it hits the ground; use hold or brake unless a pilot is at the sticks")


def take_home(t: Telemetry) -> Home:
    """Home as the autopilot last reported it. :raises FlightStop: voided by a reboot since it was checked."""
    if t.home_lat_lon_alt is None or t.home_ned_m is None:
        raise FlightStop("home is unknown: the autopilot rebooted (or lost home) since preflight; not flying "
                         "the legs", kind="reboot")
    return Home(Origin(*t.home_lat_lon_alt), np.asarray(t.home_ned_m, float))


def plan_legs(mission: Mission, contract: Contract, settings: FlightSettings, home: Home,
              position_ned_m: np.ndarray) -> list[Leg]:
    """The mission as legs from ``position_ned_m`` (the autopilot's local NED frame).

    :raises PreflightError: the mission cannot be flown from there.
    """
    from mission.legs import mission_legs

    try:
        legs = mission_legs(mission, box_m=contract.bounding_box_m,
                            start_ned_m=np.asarray(position_ned_m, float) - home.ned_m,
                            frame_origin=home.origin, corridor_half_width_m=settings.corridor_half_width_m)
    except Exception as exc:
        raise PreflightError(f"preflight: mission not usable: {exc}") from None
    if not legs:
        raise PreflightError("preflight: the mission has no positions to fly")
    radius = settings.acceptance_radius_m
    legs = [dataclasses.replace(leg, start_ned_m=np.asarray(leg.start_ned_m, float) + home.ned_m,
                                target_ned_m=np.asarray(leg.target_ned_m, float) + home.ned_m,
                                acceptance_radius_m=leg.acceptance_radius_m if radius is None else radius)
            for leg in legs]
    for leg in legs:
        if not (np.all(np.isfinite(leg.start_ned_m)) and np.all(np.isfinite(leg.target_ned_m))):
            raise PreflightError(f"preflight: leg {leg.index} has non-finite coordinates")
    return legs


def contract_mismatch(contract: Contract, config: Config) -> str:
    """Differences between a policy's contract and the values the configuration pins ('' when they agree).

    Only keys the configuration sets are compared: the policy file carries its contract, and a default is no
    operator's decision (DESIGN.md section 2).
    """
    expected = config.settings.policy
    pinned = config.explicit.get("policy", frozenset())
    diffs = []
    if "bounding_box_m" in pinned and not math.isclose(contract.bounding_box_m, expected.bounding_box_m,
                                                       rel_tol=1e-9):
        diffs.append(f"bounding_box_m {contract.bounding_box_m:g} (config {expected.bounding_box_m:g})")
    if "scaling_factor" in pinned and not math.isclose(contract.scaling_factor, expected.scaling_factor,
                                                       rel_tol=1e-9):
        diffs.append(f"scaling_factor {contract.scaling_factor:g} (config {expected.scaling_factor:g})")
    if "steps_u" in pinned and contract.steps_u != expected.steps_u:
        diffs.append(f"steps_u {contract.steps_u} (config {expected.steps_u})")
    return "; ".join(diffs)


def load_policy(path: str | Path, config: Config) -> NumpyPolicy:
    """Load a policy file and check its contract against the values the configuration pins.

    :raises ContractError: unreadable/corrupt file, unknown contract, or a contract unlike a pinned value.
    """
    from supervisor.policy import ContractError

    policy = NumpyPolicy.load(path)
    mismatch = contract_mismatch(policy.contract, config)
    if mismatch:
        raise ContractError(f"{path}: policy contract does not match the configuration's pinned values: {mismatch}")
    return policy

