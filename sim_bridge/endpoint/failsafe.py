"""The GCS failsafe (FS_GCS_*): watches SYSID_MYGCS's HEARTBEATs and reacts as ArduCopter's events.cpp does.

Called once per vehicle tick; the reaction is a mode change (RTL, LAND, BRAKE) or a disarm on the ground.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from sim_bridge.endpoint import arming
from sim_bridge.endpoint.copter import SEV_WARNING, Mode

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")


def update(vehicle: Vehicle) -> None:
    enable = int(vehicle.params.get("FS_GCS_ENABLE"))
    last_seen_s = vehicle.heartbeat_seen_s.get(int(vehicle.params.get("SYSID_MYGCS")))
    if enable == 0 or last_seen_s is None:
        if vehicle.failsafe_gcs:
            vehicle.failsafe_gcs = False
            log.info("GCS failsafe off (FS_GCS_ENABLE 0 or SYSID_MYGCS changed)")
        return
    silent_s = vehicle.time_s - last_seen_s
    timeout_s = vehicle.params.get("FS_GCS_TIMEOUT")
    if silent_s < timeout_s and vehicle.failsafe_gcs:
        vehicle.failsafe_gcs = False
        vehicle.say(SEV_WARNING, "GCS Failsafe Cleared")
        log.info("GCS failsafe cleared")
    elif silent_s > timeout_s and not vehicle.failsafe_gcs:
        vehicle.failsafe_gcs = True
        gcs_failsafe_on(vehicle, enable, silent_s)


def gcs_failsafe_on(vehicle: Vehicle, enable: int, silent_s: float) -> None:
    log.warning("GCS failsafe: no HEARTBEAT from sysid %d for %.1f s (FS_GCS_ENABLE=%d)",
                int(vehicle.params.get("SYSID_MYGCS")), silent_s, enable)
    if not vehicle.armed:
        vehicle.say(SEV_WARNING, "GCS Failsafe")
        return
    if vehicle.landed:
        vehicle.say(SEV_WARNING, "GCS Failsafe - Disarming")
        arming.do_disarm(vehicle, "GCS failsafe on the ground")
        return
    vehicle.say(SEV_WARNING, "GCS Failsafe")
    if enable in (1, 2, 3, 6):
        if enable == 3:
            vehicle.say(SEV_WARNING, "SmartRTL Unavailable, Trying RTL Mode")
        if enable == 6:
            vehicle.say(SEV_WARNING, "Trying RTL Mode")
        if not vehicle.set_mode(Mode.RTL, "GCS failsafe"):
            vehicle.set_mode(Mode.LAND, "GCS failsafe")
    elif enable == 4:
        vehicle.say(SEV_WARNING, "SmartRTL Unavailable, Using Land Mode")
        vehicle.set_mode(Mode.LAND, "GCS failsafe")
    elif enable == 5:
        vehicle.set_mode(Mode.LAND, "GCS failsafe")
    elif enable == 7:
        if not vehicle.set_mode(Mode.BRAKE, "GCS failsafe"):
            vehicle.set_mode(Mode.LAND, "GCS failsafe")
