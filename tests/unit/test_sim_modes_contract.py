"""Contract of the simulated flight modes (sim_bridge/endpoint/modes): one table, one interface.

Every mode unit has ``enter(vehicle)`` and ``update(vehicle)``; the table names exactly the simulated modes.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

from sim_bridge.endpoint import modes
from sim_bridge.endpoint.copter import Mode
from sim_bridge.endpoint.modes import MODE_TABLE, SIMULATED_MODES


def _takes_only_the_vehicle(fn: object) -> bool:
    params = list(inspect.signature(fn).parameters.values())  # type: ignore[arg-type]
    return len(params) == 1 and params[0].name == "vehicle"


def test_the_table_names_the_simulated_modes() -> None:
    assert SIMULATED_MODES == frozenset(MODE_TABLE)
    assert {Mode.STABILIZE, Mode.GUIDED, Mode.AUTO, Mode.LOITER, Mode.POSHOLD, Mode.BRAKE, Mode.RTL,
            Mode.LAND} == set(MODE_TABLE)


def test_every_table_entry_enters_and_updates_with_the_vehicle_only() -> None:
    for mode, unit in MODE_TABLE.items():
        assert _takes_only_the_vehicle(unit.enter), mode
        assert _takes_only_the_vehicle(unit.update), mode


def test_every_mode_module_has_enter_and_update() -> None:
    names = [m.name for m in pkgutil.iter_modules(modes.__path__)]
    assert names, "no mode modules found"
    for name in names:
        module = importlib.import_module(f"sim_bridge.endpoint.modes.{name}")
        for fn in ("enter", "update"):
            assert callable(getattr(module, fn, None)), f"modes/{name}.py has no {fn}(vehicle)"
            assert _takes_only_the_vehicle(getattr(module, fn)), f"modes/{name}.py: {fn} takes (vehicle)"
