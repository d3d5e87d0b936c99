"""Runtime speed limits (DO_CHANGE_SPEED, the throttle-following modes' vertical limits), m/s inside.

The cascade takes ArduPilot's parameter names in cm/s: the conversion happens here and nowhere else.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

CMS_PER_MPS = 100.0


def override(vehicle: Vehicle, limits_mps: dict[str, float]) -> None:
    """Run the cascade with these limits (parameter name → m/s) until cleared; the parameters keep their
    values. What the cascade clamped is kept as clamped, the rest exactly as asked."""
    asked_cms = {name: value * CMS_PER_MPS for name, value in limits_mps.items()}
    applied_cms = vehicle.sim.override_speeds(asked_cms)
    vehicle.speed_overrides_mps = {name: limits_mps[name] if applied_cms[name] == asked_cms.get(name)
                                   else applied_cms[name] / CMS_PER_MPS for name in applied_cms}


def clear(vehicle: Vehicle) -> None:
    """Back to the parameters' limits (a mode's init loads the defaults again)."""
    if vehicle.speed_overrides_mps:
        vehicle.speed_overrides_mps = {}
        vehicle.sim.override_speeds({})


def limit_mps(vehicle: Vehicle, name: str) -> float:
    """The speed limit in force (an override, else the parameter), m/s."""
    override_mps = vehicle.speed_overrides_mps.get(name)
    return override_mps if override_mps is not None else vehicle.params.get(name) * 0.01
