"""More places where sim-bridge must answer as ArduPilot Copter 4.6's source does: fence and rally transfers
(MissionItemProtocol_Fence / _Rally), guided "fly to here" mission items (GCS_MAVLINK::handle_mission_item),
DO_CHANGE_SPEED and DO_PAUSE_CONTINUE (GCS_MAVLINK_Copter), the take-off target report, PARAM_SET with NaN
(GCS_MAVLINK::handle_param_set) and the --home option.

pymavlink over real loopback sockets; sim-bridge runs in lock-step, every wait has a simulated and a wall deadline.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.interop.mavdriver import (
    Driver,
)
from tests.simproc import SimBridge

FENCE, RALLY = 1, 2
MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED_FRAME = 0, 1, 2
MAV_MISSION_UNSUPPORTED, MAV_MISSION_NO_SPACE, MAV_MISSION_INVALID_PARAM1 = 3, 4, 6
FENCE_RETURN, POLY_INCL, CIRCLE_EXCL, RALLY_POINT = 5000, 5001, 5004, 5100
M_PER_DEG_LAT = 111_320.0


@pytest.fixture(scope="module")
def ground():
    """A lock-step vehicle on the ground with its position estimate ready."""
    with SimBridge(lockstep=True, seed=41) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        drv.run_until(drv.position, 90.0, "LOCAL_POSITION_NED (the EKF position estimate)")
        yield drv


def offset(home: Any, north_m: float, east_m: float) -> tuple[int, int]:
    lat = home.latitude + int(north_m / M_PER_DEG_LAT * 1e7)
    lon = home.longitude + int(east_m / (M_PER_DEG_LAT * math.cos(math.radians(home.latitude / 1e7))) * 1e7)
    return lat, lon


def upload_typed(drv: Driver, mission_type: int, items: list[tuple[int, int, float, int, int, float]]) -> Any:
    """Upload (frame, command, param1, lat_e7, lon_e7, z) items of ``mission_type``; returns the MISSION_ACK."""
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        r = drv.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], since=cursor, max_sim_s=3.0,
                     what=f"type {mission_type} upload request or ACK")
        cursor = drv.log.index(r) + 1
        if r.type == "MISSION_ACK":
            return r.msg
        assert r.msg.mission_type == mission_type, r.msg
        frame, command, p1, lat, lon, z = items[r.msg.seq]
        drv.conn.mav.mission_item_int_send(1, 1, r.msg.seq, frame, command, 0, 1, p1, 0, 0, 0, lat, lon, z,
                                           mission_type)


def download_typed(drv: Driver, mission_type: int) -> list[Any]:
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, mission_type)
    count = drv.wait("MISSION_COUNT", lambda m: m.mission_type == mission_type, since=cursor, max_sim_s=2.0).msg.count
    got = []
    for seq in range(count):
        cursor = drv.mark()
        drv.conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        got.append(drv.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, since=cursor, max_sim_s=2.0).msg)
    drv.conn.mav.mission_ack_send(1, 1, 0, mission_type)
    return got


# --- 1. fence and rally points ------------------------------------------------------------------------------
@pytest.mark.parametrize("mission_type", [FENCE, RALLY])
def test_empty_fence_and_rally_upload_accepted(ground, mission_type):
    """MissionItemProtocol::handle_mission_count: COUNT 0 → transfer_is_complete → ACCEPTED of that type
    (QGC uploads both after the mission; UNSUPPORTED made a plan upload fail)."""
    ack = upload_typed(ground, mission_type, [])
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, mission_type), ack
    assert download_typed(ground, mission_type) == []


def test_fence_upload_download_validate_and_clear(ground):
    """MissionItemProtocol_Fence: frames 0/5/3/6/10/11, commands 5000-5004; stored only once complete and
    valid (AC_PolyFence_loader::validate_fence); read back in frame 0 with z 0 and param1 the vertex count."""
    drv = ground
    home = drv.last("HOME_POSITION")
    square = [(6, POLY_INCL, 4.0, *offset(home, n, e), 10.0) for n, e in ((50, 50), (50, -50), (-50, -50), (-50, 50))]
    items = square + [(5, FENCE_RETURN, 0.0, *offset(home, 0, 0), 0.0), (0, CIRCLE_EXCL, 7.5, *offset(home, 20, 0), 0)]
    assert upload_typed(drv, FENCE, items).type == MAV_MISSION_ACCEPTED
    got = download_typed(drv, FENCE)
    assert [(m.frame, m.command, m.param1, m.x, m.y, m.z, m.mission_type) for m in got] == \
        [(0, c, p1, lat, lon, 0.0, FENCE) for _, c, p1, lat, lon, _ in items]
    # a polygon whose vertex count does not match its items: the whole fence is refused, the old one kept
    cursor = drv.mark()
    bad = [(6, POLY_INCL, 4.0, *offset(home, n, e), 0.0) for n, e in ((50, 50), (50, -50), (-50, -50))]
    assert upload_typed(drv, FENCE, bad).type == MAV_MISSION_ERROR
    drv.pump(0.1)
    assert any("Fence validation failed" in t for _, _, t in drv.texts(since=cursor)), drv.texts(since=cursor)
    assert len(download_typed(drv, FENCE)) == len(items)
    # per item: an unsupported frame, command, or a non-finite param1 ends the upload with that result
    assert upload_typed(drv, FENCE, [(2, POLY_INCL, 3.0, 0, 0, 0)]).type == MAV_MISSION_UNSUPPORTED_FRAME
    assert upload_typed(drv, FENCE, [(0, 16, 0.0, *offset(home, 1, 1), 0)]).type == MAV_MISSION_UNSUPPORTED
    assert upload_typed(drv, FENCE, [(0, POLY_INCL, 300.0, *offset(home, 1, 1), 0)]).type == \
        MAV_MISSION_INVALID_PARAM1
    assert len(download_typed(drv, FENCE)) == len(items)
    # max_items: MIN(255, storage / 8) → NO_SPACE
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 71, FENCE)
    ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg
    assert (ack.type, ack.mission_type) == (MAV_MISSION_NO_SPACE, FENCE)
    cursor = drv.mark()
    drv.conn.mav.mission_clear_all_send(1, 1, FENCE)
    ack = drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, FENCE)
    assert download_typed(drv, FENCE) == []


def test_rally_upload_download_and_limits(ground):
    """MissionItemProtocol_Rally: only MAV_CMD_NAV_RALLY_POINT in frame 3/6, altitude an int16 of metres,
    "Rally points received"; read back in frame 3. The mission (type 0) is a separate list."""
    drv = ground
    home = drv.last("HOME_POSITION")
    cursor = drv.mark()
    items = [(6, RALLY_POINT, 0.0, *offset(home, 30, 0), 30.7), (3, RALLY_POINT, 0.0, *offset(home, 0, 30), 15.0)]
    assert upload_typed(drv, RALLY, items).type == MAV_MISSION_ACCEPTED
    drv.pump(0.1)
    assert any(t == "Rally points received" for _, _, t in drv.texts(since=cursor)), drv.texts(since=cursor)
    got = download_typed(drv, RALLY)
    assert [(m.frame, m.command, m.x, m.y, m.z) for m in got] == \
        [(3, RALLY_POINT, items[0][3], items[0][4], 30.0), (3, RALLY_POINT, items[1][3], items[1][4], 15.0)]
    assert upload_typed(drv, RALLY, [(0, RALLY_POINT, 0.0, *offset(home, 1, 1), 5)]).type == \
        MAV_MISSION_UNSUPPORTED_FRAME
    assert upload_typed(drv, RALLY, [(6, 16, 0.0, *offset(home, 1, 1), 5)]).type == MAV_MISSION_UNSUPPORTED
    # AP_Rally::truncate(count) at MISSION_COUNT: a refused first item leaves nothing beyond it
    assert len(download_typed(drv, RALLY)) == 1
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 47, RALLY)
    assert drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg.type == MAV_MISSION_NO_SPACE
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, 0)
    assert drv.wait("MISSION_COUNT", lambda m: m.mission_type == 0, since=cursor, max_sim_s=1.0).msg.count <= 1
    cursor = drv.mark()
    drv.conn.mav.mission_clear_all_send(1, 1, RALLY)
    assert drv.wait("MISSION_ACK", since=cursor, max_sim_s=1.0).msg.type == MAV_MISSION_ACCEPTED
    assert download_typed(drv, RALLY) == []
