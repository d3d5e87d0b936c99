"""Issue 19, point 6: a wind beyond the autopilot's authority.

A real sim-bridge blows a steady wind that needs all of ANGLE_MAX (15°, the paper's) to hold against, so the T-18
leans at the limit and cannot fly upwind or across; the real daemon flies the square through a UDP relay that
records what it sends. The flight must end as ``authority_lost`` (not a leg timeout, not a corridor breach), with
LAND asked for and acknowledged, a STATUSTEXT saying why, and the vehicle inside its corridor until then. At 90 %
of ANGLE_MAX the vehicle still has authority, and the watch must not stop the flight.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.airframe import TAROT_T18
from sim_bridge.params import default_params
from supervisor.flightlog import read_log
from supervisor.guard import distance_to_segment_m
from tests.daemonproc import DaemonProc, UdpRelay, start_flight
from tests.simproc import SimBridge, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
ANGLE_MAX_RAD = math.radians(default_params()["ANGLE_MAX"] / 100.0)  # the simulator's default: 15°, the paper's
LAND = 9


def wind_force_n(fraction_of_angle_max: float) -> float:
    """The steady wind force (N) a hovering T-18 holds against by leaning ``fraction`` of ANGLE_MAX."""
    weight_n = float(TAROT_T18["mass_kg"]) * float(TAROT_T18["gravity_mpss"])
    return weight_n * math.tan(fraction_of_angle_max * ANGLE_MAX_RAD)


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _fly_square(tmp_path: Path, fraction: float, from_deg: float, seed: int) -> tuple[dict, list, UdpRelay, list]:
    wind = f"{wind_force_n(fraction):.3f}@{from_deg:g}"
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, wind=wind, seed=seed) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay:
            cfg = {"link": {"url": relay.url_for_daemon},
                   "flight": {"takeoff": True, "telemetry_timeout_s": 1.0, "leg_timeout_s": 60.0}}
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 120, "the flight to end")
                if st["last_outcome"] == "authority_lost":
                    wait_for(lambda: d.status()["mode"] == "LAND", 10, "the autopilot's HEARTBEAT to show LAND")
                lines = list(d.lines)
            records = read_log(d.flight_logs()[-1])
    return st, records, relay, lines


def _distances_to_legs_m(records: list) -> list[float]:
    legs = {lg["index"]: lg for r in records if r["kind"] == "start" for lg in r["legs"]}
    return [distance_to_segment_m(np.array(r["position_ned_m"]), np.array(legs[r["leg"]]["start_ned_m"]),
                                  np.array(legs[r["leg"]]["target_ned_m"]))
            for r in records if r["kind"] == "telemetry" and r["leg"] >= 0]


@pytest.mark.parametrize("from_deg", [0.0, 90.0, 225.0])
def test_wind_at_100_percent_of_angle_max_stops_the_legs_and_lands(tmp_path, from_deg):
    st, records, relay, lines = _fly_square(tmp_path, 1.0, from_deg, seed=int(from_deg))
    assert st["last_outcome"] == "authority_lost", st
    assert "beyond authority: lean" in st["last_error"] and "of ANGLE_MAX 15.0°" in st["last_error"], st
    assert "asked for LAND (accepted)" in st["last_error"], st
    # LAND asked for once commanding stopped, acknowledged ACCEPTED, and no setpoint after it
    asks = [(t, m) for t, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176 and int(m.param2) == LAND]
    assert len(asks) == 1, asks
    asked_at = asks[0][0]
    assert relay.first_to_daemon(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176 and m.result == 0,
                                 after=asked_at) is not None
    assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=asked_at) == []
    told = [m.text for _, m in relay.sent_to_sim("STATUSTEXT") if m.get_srcComponent() == 191]
    assert told == ["RL sup: wind beyond ANGLE_MAX, LAND"], told
    assert st["mode"] == "LAND" or any("asked for LAND (accepted)" in line for line in lines), st
    # inside the corridor (10 m, half the box) until the stop (measured over 8 headings: 0.9-7.7 m at the stop)
    dist = _distances_to_legs_m(records)
    assert dist and max(dist) < 10.0, max(dist)
    end = next(r for r in records if r["kind"] == "end")
    assert end["outcome"] == "authority_lost"
    assert any(r["kind"] == "event" and r.get("event") == "authority_lost" and r["mode"] == "LAND" for r in records)


def test_wind_at_90_percent_of_angle_max_is_not_beyond_authority(tmp_path):
    """At 90 % the vehicle can still hold and (slowly) fly upwind: the watch must not stop the flight. (PID-only
    cannot stop at a waypoint downwind with 10 % left, so it may overshoot: see the report in issue 19.)"""
    st, records, _relay, _lines = _fly_square(tmp_path, 0.9, 90.0, seed=3)
    assert st["last_outcome"] != "authority_lost", st
    assert not any(r["kind"] == "event" and r.get("event") == "authority_lost" for r in records)
