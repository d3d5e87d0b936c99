"""One mission-item record (WireItem, float x/y as MISSION_ITEM and the files carry them): MISSION_ITEM_INT's int32
degE7 goes through it exactly, so an upload, a download and the simulator's storage lose nothing to the record."""

from __future__ import annotations

import ast
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.mavlink_items import WireItem
from mission.mavlink_vocab import XY_NOT_LAT_LON

INT32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
ITEM_FIELDS = {"seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x",
               "y", "z"}
MISSION = Path(__file__).resolve().parents[2] / "mission"


@given(x_e7=INT32, y_e7=INT32, command=st.sampled_from([16, 201, *sorted(XY_NOT_LAT_LON)]))
def test_int32_x_y_go_through_the_record_exactly(x_e7: int, y_e7: int, command: int) -> None:
    # |x| < 2^31: the division and the product each err by <= 2^-53 * 2^31 ~ 2.4e-7 degE7 units, far below the
    # 0.5 that would round to a neighbour
    item = WireItem.from_int(1, 6, command, 0, 1, 0.0, 0.0, 0.0, 0.0, x_e7, y_e7, 10.0)
    assert item.xy_int() == (x_e7, y_e7)
    msg = item.to_message(mavlink.MAVLink(None), 1, 1)
    assert (msg.x, msg.y) == (x_e7, y_e7)
    assert WireItem.from_message(msg) == item
    if command not in XY_NOT_LAT_LON:
        assert (item.x, item.y) == (x_e7 / 1e7, y_e7 / 1e7)  # degrees, as MISSION_ITEM and the files hold them


def test_a_mission_item_message_reads_to_the_same_record_on_the_degE7_grid() -> None:
    as_float = mavlink.MAVLink_mission_item_message(1, 1, 2, 6, 16, 0, 1, 0, 0, 0, 0, -35.36316201, 149.1652374, 10)
    as_int = mavlink.MAVLink_mission_item_int_message(1, 1, 2, 6, 16, 0, 1, 0, 0, 0, 0, -353631620, 1491652374, 10)
    assert WireItem.from_message(as_float) == WireItem.from_message(as_int)


def _item_records(path: Path) -> list[str]:
    """The classes in a module that hold a mission item's fields (a dataclass, a NamedTuple, ...)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ClassDef):
            fields = {s.target.id for s in node.body if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}
            if ITEM_FIELDS <= fields:
                found.append(f"{path.name}:{node.name}")
    return found


def test_mission_defines_exactly_one_mission_item_record() -> None:
    records = [r for path in sorted(MISSION.rglob("*.py")) for r in _item_records(path)]
    assert records == ["mavlink_items.py:WireItem"]
