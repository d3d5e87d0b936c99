"""Mission transfer against what ArduPilot 4.6 really answers (a tiny in-memory vehicle)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mission.transfer import MissionClient
from tests.unit.inmemory_vehicle import InMemoryVehicle


class EmptyArduPilot46(InMemoryVehicle):
    """ArduPilot 4.6 with no mission: MissionItemProtocol_Waypoints::item_count() is AP_Mission::num_commands(),
    0 after MISSION_CLEAR_ALL or on a fresh board, so MISSION_REQUEST_LIST is answered with MISSION_COUNT 0
    (not even home; tests/interop/DISCREPANCIES.md: 4.7 answers 1, as sim-bridge does)."""

    def __init__(self) -> None:
        super().__init__()
        self.acks: list[int] = []

    def on_message(self, msg: object) -> None:
        if msg.get_type() == "MISSION_REQUEST_LIST":
            self.vehicle.mission_count_send(255, 190, 0)
        elif msg.get_type() == "MISSION_ACK":
            self.acks.append(msg.type)


def test_a_vehicle_without_a_mission_downloads_as_an_empty_mission() -> None:
    """The daemon then says 'the autopilot holds no mission (upload one with `mission upload`)'; it said
    'mission download failed: no mission items (not even home)'."""
    vehicle = EmptyArduPilot46()
    mission = MissionClient(vehicle, item_timeout_s=0.05, retries=1, deadline_s=2.0).download()
    assert mission.items == [] and mission.origin is None
    assert vehicle.acks == [0]  # the download is still closed with our ACK


def test_cli_download_from_a_vehicle_without_a_mission_says_so_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import mission.cli as cli
    import mission.cli_commands as cli_commands
    from mission.link import VehicleLink

    vehicle = EmptyArduPilot46()
    monkeypatch.setattr(cli_commands, "_client", lambda args: (VehicleLink(vehicle, 1, 1),
                                                      MissionClient(vehicle, item_timeout_s=0.05, retries=1)))
    out = tmp_path / "vehicle.waypoints"
    code = cli.main(["--json", "download", "--connect", "tcp:127.0.0.1:9", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 1 and not out.exists()
    assert json.loads(captured.out) == {"ok": False, "error": "system 1 has no mission; nothing written"}
