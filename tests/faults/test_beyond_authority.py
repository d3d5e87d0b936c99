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
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, square_mission_items, start_flight
from tests.integration.test_daemon_peer import config as peer_config
from tests.integration.test_daemon_peer import fly as peer_fly
from tests.simproc import SimBridge, wait_for
from tests.unit.supervisor_peer import AutopilotPeer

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


def _fly_square(tmp_path: Path, fraction: float, from_deg: float, seed: int,
                **flight) -> tuple[dict, list, UdpRelay, list]:
    wind = f"{wind_force_n(fraction):.3f}@{from_deg:g}"
    mode = flight.get("on_authority_lost", "land").upper()
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, wind=wind, seed=seed) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay:
            cfg = {"link": {"url": relay.url_for_daemon},
                   "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S, "leg_timeout_s": 60.0, **flight}}
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 120, "the flight to end")
                if st["last_outcome"] == "authority_lost" and mode != "HOLD":
                    wait_for(lambda: d.status()["mode"] == mode, 10, f"the autopilot's HEARTBEAT to show {mode}")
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


@pytest.mark.parametrize("choice", ["rtl", "hold"])
def test_on_authority_lost_rtl_or_hold(tmp_path, choice):
    """The other choices of flight.on_authority_lost: RTL asked for (and acknowledged); hold asks for no mode,
    keeps GUIDED at where the vehicle is and says so."""
    st, records, relay, _lines = _fly_square(tmp_path, 1.0, 0.0, seed=5, on_authority_lost=choice)
    assert st["last_outcome"] == "authority_lost", st
    modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
    told = [m.text for _, m in relay.sent_to_sim("STATUSTEXT") if m.get_srcComponent() == 191]
    event = next(r for r in records if r["kind"] == "event" and r.get("event") == "authority_lost")
    if choice == "rtl":
        assert modes[-1] == 6 and "asked for RTL (accepted)" in st["last_error"], (modes, st)
        assert told == ["RL sup: wind beyond ANGLE_MAX, RTL"], told
        assert st["mode"] == "RTL", st
    else:
        assert modes == [4], modes  # GUIDED for the take-off only
        assert told == ["RL supervisor off (authority_lost): GUIDED holds"], told
        assert st["mode"] == "GUIDED" and "holding in GUIDED where it is" in st["last_error"], st
        last_sp = relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED")[-1][1]
        assert math.dist((last_sp.x, last_sp.y), event["hold_ned_m"][:2]) < 1e-3


def test_wind_at_90_percent_of_angle_max_is_not_beyond_authority(tmp_path):
    """At 90 % the vehicle can still hold and (slowly) fly upwind: the watch must not stop the flight. (PID-only
    cannot stop at a waypoint downwind with 10 % left, so it may overshoot: see the report in issue 19.)"""
    st, records, _relay, _lines = _fly_square(tmp_path, 0.9, 90.0, seed=3)
    assert st["last_outcome"] != "authority_lost", st
    assert not any(r["kind"] == "event" and r.get("event") == "authority_lost" for r in records)


@pytest.mark.parametrize(("params", "warning"), [
    ({}, "preflight warning: ANGLE_MAX not usable (parameter ATC_ANGLE_MAX: no PARAM_VALUE"),
    ({"ATC_ANGLE_MAX": 30.0}, None),  # the name (in degrees) after ArduPilot 4.6
    ({"ANGLE_MAX": 15.0}, "preflight warning: ANGLE_MAX not usable (ANGLE_MAX 15 cdeg is outside ArduPilot's range"),
])
def test_angle_max_read_at_preflight(tmp_path, params, warning):
    """ANGLE_MAX is read at preflight (ATC_ANGLE_MAX where it has that name); unreadable or absurd, the flight
    still flies, unwatched, and the operator is told."""
    without = "ANGLE_MAX" not in params
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0, params=dict(params)) as peer:
        if without:  # the peer gives every vehicle Copter 4.6's ANGLE_MAX
            del peer.params["ANGLE_MAX"]
        with DaemonProc(peer_config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            peer_fly(d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "flight end")
        assert st["last_outcome"] == "completed", st
        asked = [r.msg.param_id for r in peer.of_type("PARAM_REQUEST_READ")]
    assert "ANGLE_MAX" in asked, asked
    if warning is None:
        assert not d.has_line("ANGLE_MAX not usable"), d.log_tail()
    else:
        d.wait_line(warning)
