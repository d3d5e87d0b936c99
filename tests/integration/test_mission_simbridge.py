"""Mission upload/download/clear against a real `sim-bridge` process over loopback: the client, the CLI,
and the client through a UDP relay that drops 20 % of the datagrams.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mission.formats import load_mission
from mission.link import VehicleLink, open_link
from mission.mavlink_items import mission_to_wire
from mission.transfer import MissionClient, compare_uploaded
from tests.integration.test_mission_transfer import LossyRelay
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "mission" / "examples"


def _run_cli(*args: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess[str]:
    link = ("--heartbeat-timeout", "30", "--retries", "10") if "--connect" in args else ()
    return subprocess.run([sys.executable, "-m", "mission.cli", *args, *link], capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO)


def test_client_round_trip_against_sim_bridge() -> None:
    with SimBridge(speedup=5.0, seed=3) as sim:
        conn = sim.connect(timeout_s=30.0)
        link = VehicleLink(conn, 1, 1)
        home = link.home(timeout_s=30.0)  # generous: a loaded CI machine may be compiling the kernels
        assert home is not None, "sim-bridge sent no HOME_POSITION"
        client = MissionClient(conn, item_timeout_s=1.0, retries=10, deadline_s=60)
        mission = load_mission(EXAMPLES / "langley.yaml")
        progress: list[tuple[str, int, int]] = []
        client.upload(mission, home=home, progress=lambda *p: progress.append(p))
        sent = mission_to_wire(mission, home=home)
        assert progress[-1] == ("upload", len(sent), len(sent))
        got = client.download_items()
        assert compare_uploaded(sent, got) is None
        assert got[0].frame == 0 and got[0].command == 16  # home, AMSL
        back = client.download().to_local_ned()
        for a, b in zip(mission.items, back.items, strict=True):
            assert a.kind == b.kind
            if a.ned_m is not None:
                assert b.ned_m == pytest.approx(a.ned_m, abs=0.02)  # degE7 quantisation
        client.clear()
        assert len(client.download_items()) == 1


def test_cli_upload_download_clear_against_sim_bridge(tmp_path: Path) -> None:
    with SimBridge(speedup=5.0, seed=4) as sim:
        url = sim.client_url(0)
        up = _run_cli("--json", "upload", str(EXAMPLES / "square.yaml"), "--connect", url)
        assert up.returncode == 0, up.stderr
        result = json.loads(up.stdout)
        assert result["ok"] and result["items_sent"] == 6 and result["anchor"] == "vehicle home"

        out = tmp_path / "down.yaml"
        down = _run_cli("download", "--connect", url, "-o", str(out), "--local")
        assert down.returncode == 0, down.stderr
        assert "downloaded 5 items" in down.stdout
        back = load_mission(out)
        square = load_mission(EXAMPLES / "square.yaml")
        assert back.origin is not None
        for a, b in zip(square.items, back.items, strict=True):
            assert a.kind == b.kind
            if a.ned_m is not None:
                assert b.ned_m == pytest.approx(a.ned_m, abs=0.02)

        wpl = tmp_path / "down.waypoints"
        assert _run_cli("download", "--connect", url, "-o", str(wpl), "--quiet").returncode == 0
        assert wpl.read_text().startswith("QGC WPL 110\n")

        clear = _run_cli("clear", "--connect", url)
        assert clear.returncode == 0, clear.stderr
        empty = tmp_path / "empty.yaml"
        failed = _run_cli("download", "--connect", url, "-o", str(empty))
        assert failed.returncode == 1
        errors = [line for line in failed.stderr.splitlines() if line.startswith("mission: error:")]
        assert errors == ["mission: error: system 1 has no mission (only home); nothing written"]
        assert "Traceback" not in failed.stderr
        assert not empty.exists()  # nothing half-written


def test_round_trip_through_lossy_relay_against_sim_bridge() -> None:
    with SimBridge(listen="udpin", seed=5) as sim:
        port = int(sim.endpoints[0].rsplit(":", 1)[1])
        relay = LossyRelay(port, drop=0.2, seed=11)
        relay.start()
        try:
            link = open_link(f"udpout:127.0.0.1:{relay.port}", heartbeat_timeout_s=30.0)
            try:
                home = link.home(timeout_s=30.0)
                assert home is not None
                client = MissionClient(link.conn, link.target_system, link.target_component, item_timeout_s=0.3,
                                       retries=10, deadline_s=60)
                mission = load_mission(EXAMPLES / "square.yaml")  # 6 items: the loss, not the length, is the test
                client.upload(mission, home=home)
                sent = mission_to_wire(mission, home=home)
                assert compare_uploaded(sent, client.download_items()) is None
                client.clear()
                assert len(client.download_items()) == 1
            finally:
                link.close()
            assert relay.dropped > 0
            print(f"relay: forwarded {relay.forwarded}, dropped {relay.dropped}")
        finally:
            relay.close()
