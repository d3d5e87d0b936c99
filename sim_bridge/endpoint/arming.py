"""Arming and disarming as AP_Arming_Copter does them: pre-arm checks, forced arming, auto-disarm on the ground.

Every path that stops the motors (command, termination, landing, failsafe) ends in ``do_disarm``.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from mission.mavlink_vocab import mode_name
from sim_bridge.endpoint import boot
from sim_bridge.endpoint.copter import (
    ACCEPTED,
    FAILED,
    GCS_ARM_THROTTLE_HIGH_MODES,
    MANUAL_THROTTLE_MODES,
    NOT_ARMABLE,
    REQUIRES_GPS,
    SEV_CRITICAL,
    SEV_INFO,
    Mode,
)
from sim_bridge.endpoint.modes.guided import GuidedTarget
from sim_bridge.endpoint.rc import RC_OPTIONS_ARMING_CHECK_THROTTLE, THROTTLE_CHANNEL

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")

FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0


def arm(vehicle: Vehicle, force: bool) -> int:
    """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1 (AP_Arming_Copter::arm)."""
    if vehicle.armed:
        return ACCEPTED
    mode = vehicle.mode
    if not force and vehicle.home is None:
        return arm_failed(vehicle, "AHRS: waiting for home")
    if not force and vehicle.failsafe_gcs:  # AP_Arming_Copter::gcs_failsafe_check, a pre-arm check
        return arm_failed(vehicle, "GCS failsafe on")
    if mode in REQUIRES_GPS and not vehicle.position_ok:
        # mandatory check: runs even when forced
        return arm_failed(vehicle, "Need Position Estimate")
    if not force and mode in NOT_ARMABLE:
        return arm_failed(vehicle, f"{mode_name(mode)} mode not armable")
    if not force:
        why = throttle_arm_check(vehicle, mode)
        if why is not None:
            return arm_failed(vehicle, why)
    if not vehicle.landed:
        return arm_failed(vehicle, "vehicle not landed")
    if vehicle.origin is not None:
        boot.set_home_here(vehicle)
        vehicle.events.broadcast("GPS_GLOBAL_ORIGIN")
    vehicle.sim.arm(0)
    vehicle.landed_since_s = vehicle.time_s
    vehicle.say(SEV_INFO, "Arming motors")
    log.info("armed in %s%s", mode_name(mode), " (forced)" if force else "")
    if mode == Mode.GUIDED:
        vehicle.guided = GuidedTarget(updated_s=vehicle.time_s, timed_out=True)
    return ACCEPTED


def throttle_arm_check(vehicle: Vehicle, mode: int) -> str | None:
    """AP_Arming_Copter::arm_checks' throttle checks (not for a GCS arming GUIDED/AUTO: "Throttle too high"
    above the deadband, or above zero in manual-throttle modes), then AP_Arming::rc_arm_checks' (every mode,
    with RC_OPTIONS ARMING_CHECK_THROTTLE): the throttle's control_in must be 0."""
    control_in = vehicle.throttle_control_in()
    if mode not in GCS_ARM_THROTTLE_HIGH_MODES:
        if vehicle.pilot_climb_rate_mps() > 0 or (mode in MANUAL_THROTTLE_MODES and control_in > 0):
            return "Throttle too high"
    if int(vehicle.params.get("RC_OPTIONS")) & RC_OPTIONS_ARMING_CHECK_THROTTLE and control_in != 0:
        return f"Throttle (RC{THROTTLE_CHANNEL}) is not neutral"
    return None


def arm_failed(vehicle: Vehicle, reason: str) -> int:
    vehicle.say(SEV_CRITICAL, f"Arm: {reason}")
    log.info("arming refused: %s", reason)
    return FAILED


def disarm(vehicle: Vehicle, force: bool, reason: str = "command") -> int:
    """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0: refused in flight unless forced (21196)."""
    if not vehicle.armed:
        return ACCEPTED
    if not force and not vehicle.landed:
        log.info("disarm refused: vehicle is flying (force with param2 = 21196)")
        return FAILED
    do_disarm(vehicle, reason if not force else "forced by command")
    return ACCEPTED


def terminate(vehicle: Vehicle) -> None:
    """MAV_CMD_DO_FLIGHTTERMINATION with param1 > 0.5 (GCS_MAVLINK_Copter::handle_flight_termination,
    no advanced failsafe): the motors stop at once, in flight too (AP_Arming::Method::TERMINATION)."""
    if vehicle.armed:
        do_disarm(vehicle, "flight termination")


def do_disarm(vehicle: Vehicle, reason: str) -> None:
    vehicle.sim.disarm(0)
    vehicle.takeoff_target_ned_m = None
    vehicle.rtl = None
    vehicle.say(SEV_INFO, "Disarming motors")
    log.info("disarmed (%s)", reason)


def auto_disarm_update(vehicle: Vehicle) -> None:
    """Copter::auto_disarm_check: armed, landed, throttle at zero and not taking off for DISARM_DELAY s ->
    disarm."""
    if not vehicle.armed or not vehicle.landed or vehicle.taking_off() or vehicle.throttle_control_in() > 0:
        vehicle.landed_since_s = None
        return
    delay = vehicle.params.get("DISARM_DELAY")
    if delay <= 0:
        return
    if vehicle.landed_since_s is None:
        vehicle.landed_since_s = vehicle.time_s
    elif vehicle.time_s - vehicle.landed_since_s >= delay:
        do_disarm(vehicle, f"landed for DISARM_DELAY {delay:.0f} s")
