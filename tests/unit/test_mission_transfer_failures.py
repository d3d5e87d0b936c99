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


@pytest.mark.parametrize("scenario", ["midway", "refused", "silent", "interrupted", "complete", "download", "clear"])
def test_the_asyncio_driver_runs_the_same_transfer(scenario: str) -> None:
    """One protocol, two drivers (issue 18): on an asyncio connection (``await conn.recv``) every outcome, error
    text included, is the blocking driver's."""
    import asyncio

    class Silent(FakeVehicle):
        def write(self, data: bytes) -> None:
            pass

    class Downloads(FakeVehicle):
        def on_message(self, msg: object) -> None:
            from mission.mavlink_items import mission_to_wire

            items = mission_to_wire(MISSION)
            kind = msg.get_type()
            if kind == "MISSION_REQUEST_LIST":
                self.vehicle.mission_count_send(255, 190, len(items))
            elif kind == "MISSION_REQUEST_INT":
                self.vehicle.send(items[msg.seq].to_message(self.vehicle, 255, 190))
            elif kind == "MISSION_CLEAR_ALL":
                self.vehicle.mission_ack_send(255, 190, 0)

    def make() -> FakeVehicle:
        return {"midway": lambda: FakeVehicle(silent_after=3), "refused": lambda: FakeVehicle(refuse=4),
                "silent": Silent, "interrupted": lambda: FakeVehicle(interrupt_after=2), "complete": FakeVehicle,
                "download": Downloads, "clear": Downloads}[scenario]()

    def outcome(vehicle: FakeVehicle, run_async: bool) -> object:
        client = _client(vehicle)
        try:
            if scenario == "download":
                return client.download() if not run_async else asyncio.run(client.download_async())
            if scenario == "clear":
                return client.clear() if not run_async else asyncio.run(client.clear_async())
            from mission.mavlink_items import mission_to_wire

            items = mission_to_wire(MISSION)
            return client.upload_items(items) if not run_async else asyncio.run(client.upload_items_async(items))
        except (MissionTransferError, KeyboardInterrupt) as exc:
            return type(exc), str(exc), getattr(exc, "result", None)

    blocking, asynchronous = make(), make()
    assert outcome(blocking, False) == outcome(asynchronous, True)
    assert blocking.items_received == asynchronous.items_received
