"""ArduCopter's flight modes as small units beside one table: what each does on entry and on each tick.

A new mode is a module with ``enter(vehicle)`` and ``update(vehicle)`` plus a line in ``MODE_TABLE``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_bridge.endpoint.copter import Mode
from sim_bridge.endpoint.modes import auto, guided, hold, land, rtl

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle


def _nothing(vehicle: Vehicle) -> None:
    return None


@dataclass(frozen=True)
class ModeUnit:
    """One mode: ``enter`` runs after the common reset of a mode change, ``update`` each tick while armed."""

    enter: Callable[[Vehicle], None]
    update: Callable[[Vehicle], None] = _nothing


MODE_TABLE: dict[Mode, ModeUnit] = {
    Mode.STABILIZE: ModeUnit(land.enter_stabilize),
    Mode.AUTO: ModeUnit(auto.enter, auto.update),
    Mode.GUIDED: ModeUnit(guided.enter, guided.update),
    Mode.LOITER: ModeUnit(hold.enter, hold.update),
    Mode.RTL: ModeUnit(rtl.enter, rtl.update),
    Mode.LAND: ModeUnit(land.enter, land.update),
    Mode.BRAKE: ModeUnit(hold.enter_brake),
    Mode.POSHOLD: ModeUnit(hold.enter, hold.update),
}
SIMULATED_MODES = frozenset(MODE_TABLE)
