"""LOITER and POSHOLD (hold position, climb at the throttle stick's rate) and BRAKE (stop and hold).

The throttle-following modes fly PILOT_SPEED_UP/DN as their vertical limits (m/s inside, see ``speeds``).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from mission.mavlink_vocab import mode_name
from sim_bridge.endpoint import speeds

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")


def enter(vehicle: Vehicle) -> None:
    """LOITER/POSHOLD init: the stick's rate starts at zero, the vertical limits become the pilot's."""
    vehicle.pilot_climb_mps = 0.0
    speeds.override(vehicle, pilot_speed_limits(vehicle))
    if vehicle.flying():
        vehicle.sim.brake(0)


def enter_brake(vehicle: Vehicle) -> None:
    if vehicle.flying():
        vehicle.sim.brake(0)


def pilot_speed_limits(vehicle: Vehicle) -> dict[str, float]:
    """The vertical limits of the throttle-following modes (pos_control's max speed z), m/s."""
    up_cms = vehicle.params.get("PILOT_SPEED_UP")
    return {"WPNAV_SPEED_UP": up_cms * 0.01, "WPNAV_SPEED_DN": (vehicle.params.get("PILOT_SPEED_DN") or up_cms) * 0.01}


def update(vehicle: Vehicle) -> None:
    """LOITER/POSHOLD: hold the horizontal position, climb or descend at the throttle stick's rate (zero in
    the deadband), within PILOT_SPEED_UP/DN. With the stick low the vehicle descends to the ground, where the
    land detector sees it landed and auto-disarm follows (mode_loiter.cpp; no slow-down near the ground)."""
    if vehicle.takeoff_target_ned_m is not None:  # a user take-off (NAV_TAKEOFF) runs first, then the stick
        if not vehicle.target_is_reached_z(vehicle.takeoff_target_ned_m):
            return
        vehicle.takeoff_target_ned_m = None
        vehicle.pilot_climb_mps = math.nan  # whatever the stick says now takes over
    limits = pilot_speed_limits(vehicle)
    if vehicle.speed_overrides_mps != limits:
        speeds.override(vehicle, limits)
    rate = vehicle.pilot_climb_rate_mps()
    if vehicle.landed and rate <= 0.0:
        vehicle.pilot_climb_mps = 0.0
        return
    if rate == vehicle.pilot_climb_mps:
        return
    if rate == 0.0:
        vehicle.sim.brake(0)  # the altitude reached is held from here
        log.info("%s: throttle in the deadband, holding altitude", mode_name(vehicle.mode))
    else:
        vehicle.sim.set_target(0, velocity_ned_mps=np.array([0.0, 0.0, -rate]))
        log.info("%s: throttle stick %s at %.2f m/s", mode_name(vehicle.mode), "climbs" if rate > 0 else "descends",
                 abs(rate))
    vehicle.pilot_climb_mps = rate
