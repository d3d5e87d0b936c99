"""The parameter table the endpoint serves over MAVLink's parameter protocol.

Two sources, one table: the autopilot parameters the simulator core owns (``sim_bridge.params``: gains,
limits, DISARM_DELAY, LAND_SPEED ..., read from and written to ``BatchSim``) and the endpoint's own ArduPilot
parameters (GUID_TIMEOUT, FS_GCS_*, SYSID_*, RTL_*, RC3_*, PILOT_SPEED_*) plus the SITL-style wind parameters
(SIM_WIND_*), which live here. Names are sorted, so indices are stable for a given build; PARAM_VALUE carries them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from sim_bridge import params as core_params

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class EndpointParam:
    """A parameter owned by the endpoint (ArduPilot units).

    :param name: ArduPilot's name (<= 16 characters)
    :param default: ArduPilot's default
    :param param_type: MAV_PARAM_TYPE_* as ArduPilot declares it
    :param units: ArduPilot's units
    :param description: what it does here
    :param low: smallest accepted value
    :param high: largest accepted value
    """

    name: str
    default: float
    param_type: int
    units: str
    description: str
    low: float
    high: float


ENDPOINT_PARAMS: tuple[EndpointParam, ...] = (
    EndpointParam("SYSID_THISMAV", 1, MAV_PARAM_TYPE_INT16, "", "our MAVLink system id", 1, 255),
    EndpointParam("SYSID_MYGCS", 255, MAV_PARAM_TYPE_INT16, "", "system id whose HEARTBEATs the GCS failsafe "
                  "watches", 1, 255),
    EndpointParam("FS_GCS_ENABLE", 0, MAV_PARAM_TYPE_INT8, "", "GCS failsafe: 0 off, 1 RTL, 2 RTL, 3 SmartRTL->RTL, "
                  "4 SmartRTL->LAND, 5 LAND, 6 DO_LAND_START->RTL, 7 BRAKE->LAND (SmartRTL and DO_LAND_START are "
                  "not simulated and fall back as ArduPilot falls back)", 0, 7),
    EndpointParam("FS_GCS_TIMEOUT", 5.0, MAV_PARAM_TYPE_REAL32, "s", "GCS heartbeat loss time before the failsafe",
                  2.0, 120.0),
    EndpointParam("GUID_TIMEOUT", 3.0, MAV_PARAM_TYPE_REAL32, "s", "GUIDED velocity/acceleration target lifetime",
                  0.1, 5.0),
    EndpointParam("GUID_OPTIONS", 0, MAV_PARAM_TYPE_INT32, "", "GUIDED options bitmask; bit 6 (64) "
                  "WPNavUsedForPosControl: position targets via WPNav, which POSITION_TARGET_LOCAL_NED does not "
                  "report (the rest are accepted and ignored)", 0, 8191),
    EndpointParam("RTL_ALT", 1500, MAV_PARAM_TYPE_INT32, "cm", "RTL return altitude above home", 200, 300000),
    EndpointParam("RTL_LOIT_TIME", 5000, MAV_PARAM_TYPE_INT32, "ms", "RTL hover time above home before descent",
                  0, 60000),
    EndpointParam("LAND_ALT_LOW", 1000, MAV_PARAM_TYPE_INT16, "cm", "below this LAND descends at LAND_SPEED, above "
                  "at WPNAV_SPEED_DN", 100, 10000),
    EndpointParam("WPNAV_RADIUS", 200, MAV_PARAM_TYPE_REAL32, "cm", "AUTO waypoint acceptance radius", 5, 1000),
    EndpointParam("RC3_MIN", 1000, MAV_PARAM_TYPE_INT16, "PWM", "throttle channel's minimum", 800, 2200),
    EndpointParam("RC3_MAX", 2000, MAV_PARAM_TYPE_INT16, "PWM", "throttle channel's maximum", 800, 2200),
    EndpointParam("RC3_TRIM", 1500, MAV_PARAM_TYPE_INT16, "PWM", "throttle channel's trim (not used for the "
                  "throttle's range)", 800, 2200),
    EndpointParam("RC3_DZ", 30, MAV_PARAM_TYPE_INT16, "PWM", "throttle dead zone above RC3_MIN", 0, 200),
    EndpointParam("THR_DZ", 100, MAV_PARAM_TYPE_INT16, "PWM", "deadzone around mid-stick in which LOITER and "
                  "POSHOLD hold altitude", 0, 300),
    EndpointParam("PILOT_SPEED_UP", 250, MAV_PARAM_TYPE_INT16, "cm/s", "climb rate at full throttle stick in "
                  "LOITER/POSHOLD", 50, 500),
    EndpointParam("PILOT_SPEED_DN", 0, MAV_PARAM_TYPE_INT16, "cm/s", "descent rate at the bottom of the stick in "
                  "LOITER/POSHOLD; 0 = PILOT_SPEED_UP", 0, 500),
    EndpointParam("RC_OVERRIDE_TIME", 3.0, MAV_PARAM_TYPE_REAL32, "s", "RC_CHANNELS_OVERRIDE lifetime after its "
                  "last message; -1 for ever, 0 disables overrides", -1.0, 120.0),
    EndpointParam("RC_OPTIONS", 32, MAV_PARAM_TYPE_INT32, "", "RC options bitmask; bit 5 (32) ARMING_CHECK_THROTTLE "
                  "(the rest are accepted and ignored)", 0, 2**31 - 1),
    EndpointParam("SIM_WIND_SPD", 0.0, MAV_PARAM_TYPE_REAL32, "m/s", "wind air speed (drag model), used when "
                  "SIM_WIND_FORCE is 0", 0.0, 40.0),
    EndpointParam("SIM_WIND_DIR", 180.0, MAV_PARAM_TYPE_REAL32, "deg", "direction the wind comes FROM, clockwise "
                  "from north", -360.0, 360.0),
    EndpointParam("SIM_WIND_TURB", 0.0, MAV_PARAM_TYPE_REAL32, "N or m/s", "gust rms: N with SIM_WIND_FORCE, m/s "
                  "with SIM_WIND_SPD", 0.0, 20.0),
    EndpointParam("SIM_WIND_FORCE", 0.0, MAV_PARAM_TYPE_REAL32, "N", "constant wind force (the paper's model); "
                  "takes precedence over SIM_WIND_SPD when non-zero", 0.0, 50.0),
)
_ENDPOINT_SPECS = {p.name: p for p in ENDPOINT_PARAMS}

# ArduPilot's declared types for core parameters that are not floats there
_CORE_TYPES = {"ANGLE_MAX": MAV_PARAM_TYPE_INT16, "DISARM_DELAY": MAV_PARAM_TYPE_INT8,
               "LAND_SPEED": MAV_PARAM_TYPE_INT16, "ATC_RATE_FF_ENAB": MAV_PARAM_TYPE_INT8}

WIND_PARAMS = frozenset({"SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB", "SIM_WIND_FORCE"})


class ParamError(ValueError):
    """A parameter name or value the table refuses (message names both)."""


class ParamTable:
    """All parameters, in one index order.

    :param sim: the ``BatchSim`` whose parameters are served (``params`` / ``set_params``)
    :param on_change: called with (name, value) after an endpoint-owned parameter changed
    """

    def __init__(self, sim: Any, on_change: Callable[[str, float], None] | None = None) -> None:
        self.sim = sim
        self.on_change = on_change
        self._core_names = set(sim.params)
        overlap = self._core_names & set(_ENDPOINT_SPECS)
        if overlap:
            raise RuntimeError(f"parameters defined twice (core and endpoint): {sorted(overlap)}")
        self._own: dict[str, float] = {p.name: float(p.default) for p in ENDPOINT_PARAMS}
        self.names: list[str] = sorted(self._core_names | set(self._own))
        self.index: dict[str, int] = {n: i for i, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self.index

    def param_type(self, name: str) -> int:
        spec = _ENDPOINT_SPECS.get(name)
        if spec is not None:
            return spec.param_type
        return _CORE_TYPES.get(name, MAV_PARAM_TYPE_REAL32)

    def get(self, name: str) -> float:
        """:raises KeyError: unknown name"""
        if name in self._own:
            return self._own[name]
        if name in self._core_names:
            return float(self.sim.params[name])
        raise KeyError(name)

    def values(self) -> dict[str, float]:
        """Every parameter's current value."""
        core = self.sim.params
        return {n: (self._own[n] if n in self._own else float(core[n])) for n in self.names}

    def set(self, name: str, value: float) -> float:
        """Set one parameter; returns the value stored (integers rounded as ArduPilot stores them).

        :raises ParamError: unknown name, non-finite or out-of-range value
        """
        self.set_many({name: value})
        return self.get(name)

    def set_many(self, updates: Mapping[str, float]) -> None:
        """Set several at once (all or none).

        :raises ParamError: naming every unknown name and bad value
        """
        problems: list[str] = []
        own: dict[str, float] = {}
        core: dict[str, float] = {}
        for name, raw in updates.items():
            v, problem = core_params.check_value(name, raw, -math.inf, math.inf)  # a finite number; ranges below
            if v is None:
                problems.append(problem)
                continue
            if name in _ENDPOINT_SPECS:
                spec = _ENDPOINT_SPECS[name]
                if spec.param_type != MAV_PARAM_TYPE_REAL32:
                    v = float(round(v))
                checked, problem = core_params.check_value(name, v, spec.low, spec.high, spec.units)
                if checked is None:
                    problems.append(problem)
                    continue
                own[name] = checked
            elif name in self._core_names:
                if self.param_type(name) != MAV_PARAM_TYPE_REAL32:
                    v = float(round(v))
                core[name] = v
            else:
                problems.append(f"unknown parameter {name!r}")
        if core and not problems:
            try:
                core_params.validate(core)
            except ValueError as exc:
                problems.append(str(exc))
        if problems:
            raise ParamError("; ".join(problems))
        if core:
            try:
                self.sim.set_params(core)
            except ValueError as exc:
                raise ParamError(str(exc)) from None
        for name, v in own.items():
            self._own[name] = v
            if self.on_change is not None:
                self.on_change(name, v)
