"""RTL (mode_rtl.cpp): climb to RTL_ALT, return, loiter RTL_LOIT_TIME above home, land and disarm.

One ``RtlState`` per RTL entry (AUTO's NAV_RETURN_TO_LAUNCH runs one too).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from sim_bridge.endpoint import arming
from sim_bridge.endpoint.modes import land

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")

RTL_CLIMB_TOLERANCE_M = 0.3
RTL_HOME_STOPPED_MPS = 0.3


def enter(vehicle: Vehicle) -> None:
    vehicle.rtl = RtlState(vehicle)


def update(vehicle: Vehicle) -> None:
    if vehicle.rtl is not None:
        vehicle.rtl.update()


class RtlState:
    """ModeRTL's phases: climb to RTL_ALT, return, loiter RTL_LOIT_TIME above home, land."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.phase = "climb"
        self.phase_started_s = v.time_s
        self.return_down_m = 0.0
        if not v.flying():
            self.phase = "land"
            return
        rtl_alt_m = v.params.get("RTL_ALT") * 0.01
        return_alt_m = max(rtl_alt_m, v.altitude_above_home_m())
        self.return_down_m = float(v.home_ned_m[2] - return_alt_m)
        pos = v.position_ned_m
        self._target(np.array([pos[0], pos[1], self.return_down_m]))

    def _target(self, ned: np.ndarray) -> None:
        self.v.wp_target_ned_m = ned.copy()
        self.v.sim.set_target(0, position_ned_m=ned)

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self.phase_started_s = self.v.time_s
        log.info("RTL: %s", phase)

    def update(self) -> None:
        v = self.v
        pos = v.position_ned_m
        if self.phase == "climb":
            if abs(pos[2] - self.return_down_m) < RTL_CLIMB_TOLERANCE_M:
                self._enter("return")
                self._target(np.array([v.home_ned_m[0], v.home_ned_m[1], self.return_down_m]))
        elif self.phase == "return":
            dist = float(np.hypot(*(pos[:2] - v.home_ned_m[:2])))
            speed = float(np.hypot(*v.velocity_ned_mps[:2]))
            if dist < v.params.get("WPNAV_RADIUS") * 0.01 and speed < RTL_HOME_STOPPED_MPS:
                self._enter("loiter")
        elif self.phase == "loiter":
            if v.time_s - self.phase_started_s >= v.params.get("RTL_LOIT_TIME") * 0.001:
                self._enter("land")
                v.wp_target_ned_m = None
        elif self.phase == "land":
            if v.landed:
                log.info("landed")
                arming.do_disarm(v, "landed in RTL")
                return
            v.sim.set_target(0, position_ned_m=np.array([v.home_ned_m[0], v.home_ned_m[1], np.nan]),
                             velocity_ned_mps=np.array([0.0, 0.0, land.land_speed_mps(v)]))
