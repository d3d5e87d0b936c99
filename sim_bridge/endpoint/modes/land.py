"""LAND (mode_land.cpp) and STABILIZE's stand-in descent: straight down at WPNAV_SPEED_DN, then LAND_SPEED.

The land detector is the physics' ``landed``; touching down disarms.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from sim_bridge.endpoint import arming

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")


def enter(vehicle: Vehicle) -> None:
    land_here(vehicle)


def enter_stabilize(vehicle: Vehicle) -> None:
    """No pilot sticks in the simulator: throttle at minimum with level attitude is approximated by a steady
    descent at LAND_SPEED (real ArduPilot would sink faster)."""
    if vehicle.flying():
        descend_here(vehicle, vehicle.params.get("LAND_SPEED") * 0.01)


def land_here(vehicle: Vehicle, xy_ned_m: np.ndarray | None = None) -> None:
    if not vehicle.flying():
        return
    xy = vehicle.position_ned_m[:2].copy() if xy_ned_m is None else xy_ned_m
    vehicle.landing_xy_ned_m = xy
    vehicle.sim.set_target(0, position_ned_m=np.array([xy[0], xy[1], np.nan]),
                           velocity_ned_mps=np.array([0.0, 0.0, land_speed_mps(vehicle)]), yaw_rad=vehicle.yaw_rad)


def descend_here(vehicle: Vehicle, speed_mps: float) -> None:
    pos = vehicle.position_ned_m
    vehicle.sim.set_target(0, position_ned_m=np.array([pos[0], pos[1], np.nan]),
                           velocity_ned_mps=np.array([0.0, 0.0, speed_mps]), yaw_rad=vehicle.yaw_rad)


def land_speed_mps(vehicle: Vehicle) -> float:
    if vehicle.altitude_above_home_m() > vehicle.params.get("LAND_ALT_LOW") * 0.01:
        return vehicle.params.get("WPNAV_SPEED_DN") * 0.01
    return vehicle.params.get("LAND_SPEED") * 0.01


def update(vehicle: Vehicle) -> None:
    if vehicle.landed:
        log.info("landed")
        arming.do_disarm(vehicle, "landed in LAND")
        return
    xy = vehicle.landing_xy_ned_m if vehicle.landing_xy_ned_m is not None else vehicle.position_ned_m[:2]
    vehicle.sim.set_target(0, position_ned_m=np.array([xy[0], xy[1], np.nan]),
                           velocity_ned_mps=np.array([0.0, 0.0, land_speed_mps(vehicle)]))
