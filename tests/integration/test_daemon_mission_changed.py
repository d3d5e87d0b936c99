"""The mission on the autopilot cleared or replaced while the daemon flies it, end to end: a real `sim-bridge`,
the real `supervisor run`, a ground station on the simulator's TCP port and a loopback UDP relay.

The daemon flies the copy it downloaded at preflight. It used to fly that copy to the end and report the
flight `completed` after the operator had cleared the mission (or uploaded another path) on the vehicle:
the aircraft kept flying legs nobody wanted any more, and nothing said so.
"""

from __future__ import annotations

import time

import pytest

from supervisor.flightlog import read_log
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, mission_upload, start_flight
from tests.simproc import SimBridge, recv_match_deadline, wait_for

# the paper's square (five items) with 30 m sides: legs 2-4 last ~4 wall seconds at 10x, time enough for the
# change (a `mission upload` process, slow on a loaded machine) to land mid-flight rather than after its end
SQUARE_30M = """version: 1
settings: {bounding_box_m: 60.0, speed_mps: 3.0}
items:
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: 30, east_m: 0, alt_m: 10}
  - {type: waypoint, north_m: 30, east_m: 30, alt_m: 10}
  - {type: waypoint, north_m: 0, east_m: 30, alt_m: 10}
  - {type: waypoint, north_m: 0, east_m: 0, alt_m: 10}
"""
GUIDED, BRAKE = 4, 17
MAV_CMD_DO_SET_MODE = 176

OTHER = """version: 1
items:
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: -10, east_m: 0, alt_m: 10}
  - {type: land}
"""


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _mode_requests(relay: UdpRelay, after: float = 0.0) -> list[int]:
    return [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG", after=after)
            if m.command == MAV_CMD_DO_SET_MODE]


@pytest.mark.parametrize("change", ["clear", "replace"])
def test_a_mission_cleared_or_replaced_mid_leg_stops_commanding_and_brakes(tmp_path, change):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=21) as sim:
        cfg = {"link": {"url": ""}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}
        with UdpRelay(_port(sim.client_url(0))) as relay:
            cfg["link"]["url"] = relay.url_for_daemon
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                square = tmp_path / "square_30m.yaml"
                square.write_text(SQUARE_30M)
                start_flight(sim, square, d, until_leg=2)
                changed = time.monotonic()
                if change == "clear":
                    gcs = sim.connect(1)
                    gcs.mav.mission_clear_all_send(1, 1, 0)
                    ack = recv_match_deadline(gcs, "MISSION_ACK", 5)
                    assert ack.type == 0, ack
                    now = 0
                else:
                    other = tmp_path / "other.yaml"
                    other.write_text(OTHER)
                    res = mission_upload(other, sim.client_url(1))
                    assert res.returncode == 0, res.stderr
                    now = 3
                seen = wait_for(lambda: relay.first_to_daemon(
                    lambda m: m.get_type() == "MISSION_CURRENT" and m.total == now, after=changed), 5,
                    "MISSION_CURRENT with the new total at the daemon")
                st = d.wait_status(lambda s: s["state"] == "idle", 10, "the daemon to stand down")
                assert st["last_outcome"] == "mission_changed", st
                assert "mission changed on the autopilot during leg " in st["last_error"], st
                assert ("(5 items when downloaded, cleared)" if change == "clear"
                        else "(5 items when downloaded, 3 now)") in st["last_error"], st
                modes_heard = [int(m.custom_mode) for _, m in relay.to_daemon
                               if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
                assert "asked for BRAKE" in st["last_error"], (st, f"HEARTBEAT modes to the daemon: {modes_heard}",
                                                               sim.log_tail())
                # commanding stopped as the new total arrived: two autopilot seconds later, no setpoint since
                wait_for(lambda: relay.autopilot_s_to_daemon(seen) >= 2.0, 5, "2 s of telemetry after the change")
                late = relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=seen + 0.05)
                assert late == [], f"{len(late)} setpoints after the mission changed"
                assert _mode_requests(relay) == [GUIDED, BRAKE]
                assert d.status()["mode"] == "BRAKE"
                records = read_log(d.flight_logs()[-1])
    assert records[-1]["kind"] == "end" and records[-1]["outcome"] == "mission_changed"
