"""What a failed upload tells the operator about the vehicle's mission (tiny in-memory vehicle, no sockets).

ArduPilot truncates its stored mission to the new count when it accepts MISSION_COUNT
(MissionItemProtocol_Waypoints::truncate) and stores items as they arrive, so an upload that fails after
that leaves a half-written mission; one refused at MISSION_COUNT leaves the old mission alone.
"""

from __future__ import annotations

import pytest

from mission.model import ItemKind, Mission, MissionItem, Origin
from mission.transfer import MissionClient, MissionTransferError, UploadInterrupted
from tests.unit.inmemory_vehicle import InMemoryVehicle

HOME = Origin(-35.3632621, 149.1652374, 584.09)
MISSION = Mission(items=[MissionItem(ItemKind.WAYPOINT, ned_m=(10.0 * i, 0.0, -10.0)) for i in range(5)],
                  origin=HOME)


class FakeVehicle(InMemoryVehicle):
    """Answers MISSION_COUNT and items with MISSION_REQUEST up to ``silent_after`` items, or refuses the count
    with ``refuse``; ``interrupt_after`` raises KeyboardInterrupt (Ctrl-C) once that many items came."""

    def __init__(self, silent_after: int | None = None, refuse: int | None = None,
                 interrupt_after: int | None = None) -> None:
        super().__init__()
        self.silent_after, self.refuse, self.interrupt_after = silent_after, refuse, interrupt_after
        self.items_received = 0
        self.count = 0

    def on_message(self, msg: object) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            self.count = msg.count
            if self.refuse is not None:
                self.vehicle.mission_ack_send(255, 190, self.refuse)
            else:
                self.vehicle.mission_request_send(255, 190, 0)
        elif kind == "MISSION_ITEM_INT":
            self.items_received += 1
            if self.interrupt_after is not None and self.items_received >= self.interrupt_after:
                raise KeyboardInterrupt
            if self.silent_after is not None and self.items_received >= self.silent_after:
                return
            if msg.seq == self.count - 1:
                self.vehicle.mission_ack_send(255, 190, 0)
            else:
                self.vehicle.mission_request_send(255, 190, msg.seq + 1)


def _client(vehicle: FakeVehicle) -> MissionClient:
    return MissionClient(vehicle, item_timeout_s=0.01, retries=1, deadline_s=2.0)


def test_an_upload_that_fails_midway_says_the_mission_is_now_incomplete_and_how_to_recover() -> None:
    vehicle = FakeVehicle(silent_after=3)
    with pytest.raises(MissionTransferError) as info:
        _client(vehicle).upload(MISSION)
    text = str(info.value)
    assert "no answer from the vehicle after item 2" in text
    assert "the vehicle's mission is now incomplete" in text and "3 of 6 asked for" in text
    assert "upload the mission again, or run `mission clear`" in text and "\n" not in text


def test_a_count_refused_by_the_vehicle_says_its_mission_is_unchanged() -> None:
    with pytest.raises(MissionTransferError, match="MAV_MISSION_NO_SPACE") as info:
        _client(FakeVehicle(refuse=4)).upload(MISSION)
    assert "keeps its stored mission unchanged" in str(info.value) and info.value.result == 4


def test_a_silent_vehicle_may_have_truncated_its_mission() -> None:
    class Silent(FakeVehicle):
        def write(self, data: bytes) -> None:
            pass

    with pytest.raises(MissionTransferError, match="no answer from the vehicle after MISSION_COUNT") as info:
        _client(Silent()).upload(MISSION)
    assert "may now be incomplete" in str(info.value) and "`mission clear`" in str(info.value)


def test_ctrl_c_during_an_upload_is_still_a_keyboard_interrupt_that_says_what_is_left() -> None:
    with pytest.raises(KeyboardInterrupt) as info:
        _client(FakeVehicle(interrupt_after=2)).upload(MISSION)
    assert isinstance(info.value, UploadInterrupted) and isinstance(info.value, MissionTransferError)
    assert "upload interrupted after 2/6 items" in str(info.value)
    assert "the vehicle's mission is now incomplete" in str(info.value)


def test_a_complete_upload_still_succeeds() -> None:
    vehicle = FakeVehicle()
    _client(vehicle).upload(MISSION)
    assert vehicle.items_received == 6
