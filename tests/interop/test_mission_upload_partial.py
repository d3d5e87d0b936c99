"""An interrupted, refused or restarted mission upload leaves what ArduPilot Copter 4.6 would hold.

ArduPilot does not keep an upload aside until it completes: MissionItemProtocol::handle_mission_count
truncates the stored mission to the new count (MissionItemProtocol_Waypoints::truncate -> AP_Mission::truncate,
which only ever shortens), and MissionItemProtocol::handle_mission_item writes each accepted item at once
(replace_item below the stored count, append_item at it). MissionItemProtocol::update ends an upload after
8 s without an item ("Mission upload timeout", MISSION_ACK OPERATION_CANCELLED); a refused item ends it with
that item's error. Either way the new items stay, followed by the old ones beyond them.

pymavlink speaks to a real lock-step sim-bridge over loopback; every wait has a simulated and a wall deadline.
"""

from __future__ import annotations

from typing import Any

import pytest

from tests.interop.mavdriver import AUTO, GUIDED, MAV_RESULT_ACCEPTED, Driver, download_items, upload_items
from tests.simproc import SimBridge

MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR = 0, 1
MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_DENIED, MAV_MISSION_OPERATION_CANCELLED = 13, 14, 15
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED = 1, 2
FRAME_REL = 3
M_PER_DEG_LAT = 111_320.0
LAT0, LON0 = -353632621, 1491652374  # only the protocol matters on the ground: any valid position


Item = tuple[int, int, int, float, float]  # (command, lat_e7, lon_e7, alt, param1)


def wp(north_m: float, alt: float, command: int = 16, param1: float = 0.0, lat0: int = LAT0,
       lon0: int = LON0) -> Item:
    """An item ``north_m`` north of (lat0, lon0)."""
    return (command, lat0 + int(north_m / M_PER_DEG_LAT * 1e7), lon0, alt, param1)


def send_item(drv: Driver, seq: int, item: Item) -> None:
    command, lat, lon, alt, param1 = item
    conn = drv.conn
    frame = 0 if seq == 0 else FRAME_REL
    conn.mav.mission_item_int_send(1, 1, seq, frame, command, 0, 1, param1, 0, 0, 0, lat, lon, alt, 0)


def upload(drv: Driver, items: list[Item], answer: int | None = None, count: int | None = None) -> Any:
    """MISSION_COUNT (``count``, default len(items)), then answer requests for seq < ``answer`` (default all).

    :returns: the MISSION_ACK that ended the upload, or None once the vehicle asks for a seq we do not answer
    """
    return upload_items(drv, len(items) if count is None else count, lambda seq: send_item(drv, seq, items[seq]),
                        answer=answer)


def download(drv: Driver) -> list[tuple[int, int, float]]:
    """(command, lat, alt) of every stored item after seq 0 (home)."""
    got = download_items(drv)
    assert got and got[0].frame == 0, "seq 0 reads back as home"
    return [(m.command, m.x, m.z) for m in got[1:]]


def stored(items: list[Item]) -> list[tuple[int, int, float]]:
    return [(c, lat, alt) for c, lat, _lon, alt, _p1 in items[1:]]


def mission_current(drv: Driver) -> Any:
    cursor = drv.mark()
    assert drv.command(512, [42]).result == MAV_RESULT_ACCEPTED
    return drv.wait("MISSION_CURRENT", since=cursor, max_sim_s=1.0).msg


def mission(tag: float, n: int) -> list[Item]:
    """Home plus n - 1 waypoints whose altitude (tag + seq) tells the missions and seqs apart."""
    return [wp(0, 0.0)] + [wp(10.0 * i, tag + i) for i in range(1, n)]


def wait_ack(drv: Driver, since: int, max_sim_s: float, what: str) -> Any:
    return drv.wait("MISSION_ACK", since=since, max_sim_s=max_sim_s, what=what).msg


@pytest.fixture(scope="module")
def drv():
    with SimBridge(lockstep=True, seed=41) as sim:
        yield Driver(sim, sim.connect())


@pytest.fixture
def old(drv: Driver) -> list[Item]:
    """Each test starts from a complete 6-item mission (altitudes 101..105)."""
    items = mission(100.0, 6)
    assert upload(drv, items).type == MAV_MISSION_ACCEPTED
    assert download(drv) == stored(items)
    return items


def test_upload_timed_out_after_three_items_keeps_the_old_tail(drv: Driver, old: list[Item]) -> None:
    """6 items announced, 3 answered, then silence: MissionItemProtocol::update cancels after 8 s with
    "Mission upload timeout" + OPERATION_CANCELLED; seq 0-2 are the new items, 3-5 still the old ones."""
    new = mission(200.0, 6)
    cursor = drv.mark()
    assert upload(drv, new, answer=3) is None
    # while receiving: MISSION_REQUEST_LIST and MISSION_REQUEST_INT are DENIED (handle_mission_request_list /
    # _int check `receiving`), the deprecated MISSION_REQUEST is not checked and reads storage as it is now
    probe = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, 0)
    assert wait_ack(drv, probe, 1.0, "ACK to MISSION_REQUEST_LIST during an upload").type == MAV_MISSION_DENIED
    probe = drv.mark()
    drv.conn.mav.mission_request_int_send(1, 1, 2, 0)
    assert wait_ack(drv, probe, 1.0, "ACK to MISSION_REQUEST_INT during an upload").type == MAV_MISSION_DENIED
    drv.conn.mav.mission_request_send(1, 1, 2, 0)
    item = drv.wait("MISSION_ITEM", lambda m: m.seq == 2, since=probe, max_sim_s=1.0).msg
    assert item.z == pytest.approx(202.0), "seq 2 is already the new item while the upload runs"
    drv.conn.mav.mission_request_send(1, 1, 4, 0)
    item = drv.wait("MISSION_ITEM", lambda m: m.seq == 4, since=probe, max_sim_s=1.0).msg
    assert item.z == pytest.approx(104.0), "seq 4 is still the old item"
    ack = wait_ack(drv, drv.mark(), 9.0, "the upload's cancellation after 8 s without an item")
    assert ack.type == MAV_MISSION_OPERATION_CANCELLED
    texts = [t for _, _, t in drv.texts(since=cursor)]
    assert "Mission upload timeout" in texts and "Flight plan received" not in texts, texts
    repeats = drv.find("MISSION_REQUEST", lambda m: m.seq == 3, since=cursor)
    assert len(repeats) >= 5, "the awaited seq is asked for again every second"
    assert download(drv) == stored(new)[:2] + stored(old)[2:]
    mc = mission_current(drv)
    assert (mc.total, mc.mission_state) == (5, MISSION_STATE_NOT_STARTED), mc
    # after the upload ended, a late item is answered with ERROR (GCS_MAVLINK::handle_mission_item: !receiving)
    probe = drv.mark()
    send_item(drv, 3, new[3])
    assert wait_ack(drv, probe, 1.0, "ACK to an item outside an upload").type == MAV_MISSION_ERROR
    assert download(drv) == stored(new)[:2] + stored(old)[2:]


def test_refused_item_ends_the_upload_with_what_was_written(drv: Driver, old: list[Item]) -> None:
    """replace_item refuses a DO_JUMP to seq 0 with MAV_MISSION_ERROR: handle_mission_item sends that ACK,
    stops receiving, and keeps the items already written."""
    new = mission(300.0, 6)
    new[3] = (177, 0, 0, 0.0, 0.0)  # DO_JUMP, param1 (target) 0
    cursor = drv.mark()
    ack = upload(drv, new)
    assert ack is not None and ack.type == MAV_MISSION_ERROR, ack
    assert "Flight plan received" not in [t for _, _, t in drv.texts(since=cursor)]
    assert download(drv) == stored(new)[:2] + stored(old)[2:]


def test_count_truncates_and_a_larger_count_keeps_everything(drv: Driver, old: list[Item]) -> None:
    """AP_Mission::truncate(count) only shortens: COUNT 3 drops seq 3-5 at once, COUNT 9 drops nothing; the
    same client's second MISSION_COUNT restarts the upload (truncating again), another client's is DENIED."""
    new = mission(400.0, 9)
    assert upload(drv, new, answer=2, count=9) is None  # seq 0, 1 written, larger count: the old tail stays
    other = drv.sim.connect(0, source_system=254, source_component=190)
    try:
        cursor = drv.mark()
        other.mav.mission_count_send(1, 1, 2, 0)
        ack = other.recv_match(type="MISSION_ACK", blocking=True, timeout=5.0)
        assert ack is not None and ack.type == MAV_MISSION_DENIED, ack
    finally:
        other.close()
    cursor = drv.mark()
    assert upload(drv, new, answer=1, count=3) is None  # restart: truncated to 3 before seq 0 is asked for
    drv.conn.mav.mission_request_send(1, 1, 1, 0)
    item = drv.wait("MISSION_ITEM", lambda m: m.seq == 1, since=cursor, max_sim_s=1.0).msg
    assert item.z == pytest.approx(401.0), "the first upload's seq 1 survives the restart"
    drv.conn.mav.mission_request_send(1, 1, 3, 0)
    drv.wait("MISSION_COUNT", lambda m: m.count == 3, since=cursor, max_sim_s=1.0,
             what="MISSION_COUNT 3 answering a request beyond the truncated mission")
    assert wait_ack(drv, cursor, 1.0, "ACK to the request beyond it").type == MAV_MISSION_ERROR
    ack = wait_ack(drv, drv.mark(), 9.0, "the restarted upload's cancellation")
    assert ack.type == MAV_MISSION_OPERATION_CANCELLED
    assert download(drv) == [stored(new)[0], stored(old)[1]]
    assert mission_current(drv).total == 2


def test_wrong_seq_is_refused_and_the_upload_goes_on(drv: Driver, old: list[Item]) -> None:
    """An item that is not the requested seq gets INVALID_SEQUENCE and is not written; a repeat of the item
    just stored is such an item too; the upload then completes normally."""
    new = mission(500.0, 4)
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 4, 0)
    asked: list[int] = []
    wrong_sent = False
    while True:
        r = drv.wait(["MISSION_REQUEST", "MISSION_ACK"], since=cursor, max_sim_s=3.0)
        cursor = drv.log.index(r) + 1
        if r.type == "MISSION_ACK":
            if r.msg.type == MAV_MISSION_INVALID_SEQUENCE:
                continue
            break
        asked.append(r.msg.seq)
        if r.msg.seq == 2 and not wrong_sent:
            wrong_sent = True
            send_item(drv, 3, new[3])  # ahead of the request
            send_item(drv, 1, new[1])  # the one already stored, again
            drv.pump(0.1)
        send_item(drv, r.msg.seq, new[r.msg.seq])
    assert r.msg.type == MAV_MISSION_ACCEPTED
    refusals = drv.find("MISSION_ACK", lambda m: m.type == MAV_MISSION_INVALID_SEQUENCE)
    assert len(refusals) >= 2, "both out-of-sequence items are answered INVALID_SEQUENCE"
    # COUNT 4 truncated the old 6 items, the upload rewrote seq 0-3
    assert download(drv) == stored(new)


def test_count_zero_truncates_to_nothing_and_completes(drv: Driver, old: list[Item]) -> None:
    """handle_mission_count with count 0: truncate(0), then transfer_is_complete ("Flight plan received",
    ACCEPTED) without a request. sim-bridge reads an empty mission as home only (count 1)."""
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, 0, 0)
    assert wait_ack(drv, cursor, 1.0, "ACK to MISSION_COUNT 0").type == MAV_MISSION_ACCEPTED
    assert "Flight plan received" in [t for _, _, t in drv.texts(since=cursor)]
    assert not drv.find(["MISSION_REQUEST", "MISSION_REQUEST_INT"], since=cursor)
    assert download(drv) == []
    mc = mission_current(drv)
    assert (mc.total, mc.mission_state) == (0, MISSION_STATE_NO_MISSION), mc


def test_auto_flies_the_half_written_mission(drv: Driver, old: list[Item]) -> None:
    """In AUTO, a running waypoint whose stored item is overwritten is restarted from storage
    (ModeAuto::run: AP_Mission_ChangeDetector::check_for_mission_change, AP_Mission::restart_current_nav_cmd);
    after the upload dies, the old tail is flown after the new head."""
    drv.request_standard_streams()
    assert drv.set_interval(42, 5.0).result == MAV_RESULT_ACCEPTED  # MISSION_CURRENT
    drv.run_until(lambda: drv.last("HOME_POSITION") and drv.position(), 90.0, "home and the position estimate")
    home = drv.last("HOME_POSITION")

    def at(north_m: float) -> Item:
        return wp(north_m, 5.0, lat0=home.latitude, lon0=home.longitude)

    first = [at(0.0), (22, 0, 0, 5.0, 0.0), at(15.0), at(30.0), at(45.0)]
    assert upload(drv, first).type == MAV_MISSION_ACCEPTED
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
    drv.arm_when_ready()
    assert drv.set_mode(AUTO).result == MAV_RESULT_ACCEPTED
    drv.run_until(lambda: (mc := drv.last("MISSION_CURRENT")) is not None and mc.seq == 2, 30.0,
                  "AUTO flying to seq 2")
    # the new mission moves seq 2 to 10 m south; the link dies after seq 2
    second = first[:2] + [at(-10.0), at(-20.0), at(-30.0)]
    cursor = drv.mark()
    assert upload(drv, second, answer=3) is None
    texts = [t for _, _, t in drv.texts(since=cursor)]
    assert "Auto mission changed, restarted command" in texts, texts
    drv.run_until(lambda: (mc := drv.last("MISSION_CURRENT")) is not None and mc.seq == 3, 30.0,
                  "the rewritten seq 2 reached")
    assert drv.position().x < -7.0, "seq 2 was flown as rewritten, 10 m south"
    # seq 3 is still the old one, 30 m north
    drv.run_until(lambda: (p := drv.position()) is not None and p.vx > 1.0, 10.0, "turning north to the old seq 3")
    ack = wait_ack(drv, cursor, 9.0, "the upload's cancellation")
    assert ack.type == MAV_MISSION_OPERATION_CANCELLED
    assert download(drv) == stored(second)[:2] + stored(first)[2:]
    assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
