"""The vehicle's start-up: SITL's boot milestones (GPS, EKF origin, home), reboot, and setting home.

What the autopilot keeps in RAM starts again here; parameters and the stored mission persist.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mission.mavlink_vocab import MAV_FRAME_GLOBAL
from sim_bridge.endpoint import speeds
from sim_bridge.endpoint.copter import ACCEPTED, FAILED, SEV_INFO
from sim_bridge.endpoint.geo import GeoOrigin, check_latlng

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")


@dataclass
class BootSchedule:
    """Simulated seconds after start at which SITL's start-up milestones happen (compressed, same order).

    :param gps_lock_s: GPS detected and 3D fix
    :param origin_s: EKF origin set (and home with it): LOCAL_POSITION_NED / HOME_POSITION start
    :param position_ok_s: EKF uses GPS: position estimate good, arming in GPS modes allowed
    """

    gps_lock_s: float = 0.5
    origin_s: float = 1.5
    position_ok_s: float = 2.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.gps_lock_s <= self.origin_s <= self.position_ok_s:
            raise ValueError(f"boot schedule must be ordered gps_lock <= origin <= position_ok, got {self}")


def reboot(vehicle: Vehicle) -> None:
    """AP_Vehicle::reboot, as SITL does it (the process starts again): the clock restarts at 0, the physics
    starts again disarmed on the ground at the start location (motors stop first, as on a forced reboot in
    flight), and everything the autopilot kept in RAM is gone: mode STABILIZE, no EKF origin and no home
    until the boot milestones pass again, GUIDED targets, failsafe state and the GCS heartbeats seen.
    Parameters (the table) and the stored mission (the mission server's items) persist."""
    items = list(vehicle.mission.items)
    if vehicle.armed:
        vehicle.sim.disarm(0)
    speeds.clear(vehicle)
    vehicle.sim.reset(0, position_ned_m=np.zeros(3), yaw_rad=vehicle.start_yaw_rad)
    vehicle.boot_offset_s = float(vehicle.sim.time_s)
    vehicle.boot_state()
    vehicle.mission.items = items
    log.info("rebooted: autopilot clock 0, vehicle on the ground at the start location, home cleared")


def boot_messages(vehicle: Vehicle) -> None:
    """STATUSTEXTs of t = 0."""
    vehicle.say(SEV_INFO, "ArduPilot Ready")


def banner(airframe_name: str = "Tarot T-18") -> list[tuple[int, str]]:
    """GCS_MAVLINK::send_banner's (severity, text) lines, which ArduPilot sends when a GCS asks for the
    parameter list: on that GCS's link only (GCS_MAVLINK::send_text sends to ``1 << chan``). The frame line
    names the simulated airframe (sim-bridge --airframe) without its parenthesis, within STATUSTEXT's 50."""
    frame = f"Frame: OCTA ({airframe_name.split(' (')[0]}, simulated)"
    return [(SEV_INFO, "ArduCopter V4.6.0-dev (sim-bridge)"), (SEV_INFO, frame[:50])]


def update(vehicle: Vehicle) -> None:
    t = vehicle.time_s
    if not vehicle.gps_fix and t >= vehicle.boot.gps_lock_s:
        vehicle.gps_fix = True
        vehicle.say(SEV_INFO, "GPS 1: detected u-blox")
    if vehicle.origin is None and t >= vehicle.boot.origin_s:
        vehicle.origin = vehicle.start_location
        vehicle.say(SEV_INFO, "EKF3 IMU0 origin set")
        set_home_here(vehicle, announce=False)
        vehicle.say(SEV_INFO, f"Field Elevation Set: {vehicle.origin.alt_amsl_m:.0f}m")
        log.info("EKF origin set at %.7f, %.7f, %.1f m AMSL", vehicle.origin.lat_e7 * 1e-7,
                 vehicle.origin.lon_e7 * 1e-7, vehicle.origin.alt_amsl_m)
        vehicle.events.broadcast("GPS_GLOBAL_ORIGIN")
        vehicle.events.broadcast("HOME_POSITION")
    if not vehicle.position_ok and vehicle.origin is not None and t >= vehicle.boot.position_ok_s:
        vehicle.position_ok = True
        vehicle.say(SEV_INFO, "EKF3 IMU0 is using GPS")
        log.info("position estimate ready: arming allowed")


def set_home_here(vehicle: Vehicle, announce: bool = True) -> None:
    pos = vehicle.position_ned_m
    vehicle.home_ned_m = pos
    lat, lon, alt = vehicle.global_from_ned(pos)
    vehicle.home = GeoOrigin(lat, lon, alt)
    if announce:
        vehicle.events.broadcast("HOME_POSITION")


def set_home(vehicle: Vehicle, use_current: bool, lat_e7: float = 0, lon_e7: float = 0, alt_amsl_m: float = 0) -> int:
    """MAV_CMD_DO_SET_HOME."""
    if vehicle.origin is None:
        return FAILED
    if use_current:
        set_home_here(vehicle)
        return ACCEPTED
    if not check_latlng(lat_e7, lon_e7) or (lat_e7 == 0 and lon_e7 == 0):
        return FAILED
    ned = vehicle.ned_from_global(lat_e7, lon_e7, alt_amsl_m, MAV_FRAME_GLOBAL)
    assert ned is not None
    vehicle.home_ned_m = ned
    vehicle.home = GeoOrigin(int(lat_e7), int(lon_e7), float(alt_amsl_m))
    vehicle.events.broadcast("HOME_POSITION")
    log.info("home set by command to %.7f, %.7f, %.1f m AMSL", lat_e7 * 1e-7, lon_e7 * 1e-7, alt_amsl_m)
    return ACCEPTED
