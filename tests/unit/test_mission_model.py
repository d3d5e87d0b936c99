"""Mission model and geodesy: WGS-84 <-> local NED against known values, altitude frames, conversions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.geodesy import (
    WGS84_A_M,
    geodetic_to_ne_m,
    meridian_radius_m,
    ne_to_geodetic_deg,
    prime_vertical_radius_m,
)
from mission.model import AltFrame, ItemKind, Mission, MissionError, MissionItem, Origin

CANBERRA = Origin(-35.3632621, 149.1652374, 584.09)  # ArduPilot SITL's default home


def test_one_degree_of_longitude_at_the_equator_is_a_times_pi_over_180() -> None:
    # WGS-84 textbook value: 111 319.4908 m per degree of longitude on the equator
    n, e = geodetic_to_ne_m(0.0, 0.001, 0.0, 0.0)
    assert e == pytest.approx(111.3194908, abs=1e-6)
    assert n == pytest.approx(0.0, abs=1e-6)
    assert WGS84_A_M * math.pi / 180 == pytest.approx(111319.4908, abs=1e-4)


def test_small_offsets_match_the_radii_of_curvature() -> None:
    lat = math.radians(CANBERRA.lat_deg)
    n, _ = geodetic_to_ne_m(CANBERRA.lat_deg + 1e-4, CANBERRA.lon_deg, CANBERRA.lat_deg, CANBERRA.lon_deg)
    assert n == pytest.approx(meridian_radius_m(lat) * math.radians(1e-4), rel=1e-6)
    _, e = geodetic_to_ne_m(CANBERRA.lat_deg, CANBERRA.lon_deg + 1e-4, CANBERRA.lat_deg, CANBERRA.lon_deg)
    assert e == pytest.approx(prime_vertical_radius_m(lat) * math.cos(lat) * math.radians(1e-4), rel=1e-6)
    # 1e-4 deg of latitude near 35 deg S is ~11.09 m (meridian radius ~6 356 km there)
    assert n == pytest.approx(11.09, abs=0.01)


@settings(max_examples=200, deadline=None)
@given(st.floats(-80, 80), st.floats(-179, 179), st.floats(-2000, 2000), st.floats(-2000, 2000))
def test_ne_round_trip_is_exact_below_a_millimetre(lat: float, lon: float, north: float, east: float) -> None:
    plat, plon = ne_to_geodetic_deg(north, east, lat, lon, 100.0)
    n, e = geodetic_to_ne_m(plat, plon, lat, lon, 100.0)
    assert n == pytest.approx(north, abs=1e-6)
    assert e == pytest.approx(east, abs=1e-6)


def test_relative_and_amsl_heights_are_explicit() -> None:
    rel = MissionItem(ItemKind.WAYPOINT, lat_deg=CANBERRA.lat_deg, lon_deg=CANBERRA.lon_deg, alt_m=10.0)
    amsl = MissionItem(ItemKind.WAYPOINT, lat_deg=CANBERRA.lat_deg, lon_deg=CANBERRA.lon_deg, alt_m=594.09,
                       alt_frame=AltFrame.AMSL)
    assert rel.height_above_home_m(CANBERRA) == 10.0
    assert amsl.height_above_home_m(CANBERRA) == pytest.approx(10.0)
    np.testing.assert_allclose(rel.to_local_ned(CANBERRA), [0, 0, -10], atol=1e-9)
    np.testing.assert_allclose(amsl.to_local_ned(CANBERRA), [0, 0, -10], atol=1e-9)
    with pytest.raises(MissionError, match="AMSL altitude needs a mission origin"):
        amsl.height_above_home_m(None)


def test_local_global_local_round_trip_keeps_positions() -> None:
    points = [(164.015, -0.019, -30.0), (-187.282, 170.332, -45.0), (0.0, 0.0, -30.0)]
    mission = Mission(items=[MissionItem.from_local_ned(ItemKind.WAYPOINT, p, hold_s=2.0) for p in points],
                      origin=CANBERRA)
    global_mission = mission.from_local_ned()
    assert all(i.is_global and i.alt_frame is AltFrame.RELATIVE for i in global_mission.items)
    back = global_mission.to_local_ned()
    for a, b in zip(mission.items, back.items, strict=True):
        np.testing.assert_allclose(b.ned_m, a.ned_m, atol=1e-6)
        assert b.hold_s == a.hold_s
    amsl = mission.from_local_ned(alt_frame=AltFrame.AMSL)
    assert amsl.items[1].alt_m == pytest.approx(584.09 + 45.0)


def test_path_in_another_frame_origin_shifts_north_east_and_down() -> None:
    ekf_origin = Origin(CANBERRA.lat_deg - 1e-4, CANBERRA.lon_deg, CANBERRA.alt_amsl_m - 2.0)
    item = MissionItem.from_local_ned(ItemKind.WAYPOINT, (0.0, 0.0, -10.0))
    ned = item.to_local_ned(CANBERRA, frame_origin=ekf_origin)
    assert ned[0] == pytest.approx(11.09, abs=0.01)  # home is 1e-4 deg north of the EKF origin
    assert ned[1] == pytest.approx(0.0, abs=1e-6)
    assert ned[2] == pytest.approx(-12.0)  # 10 m above home, home 2 m above the EKF origin


def test_local_item_without_origin_cannot_become_global() -> None:
    mission = Mission(items=[MissionItem.from_local_ned(ItemKind.WAYPOINT, (1, 2, -3))])
    with pytest.raises(MissionError, match="needs an origin"):
        mission.from_local_ned()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lat_deg": 91.0, "lon_deg": 0.0, "alt_m": 1.0}, "outside \\[-90, 90\\]"),
        ({"lat_deg": 0.0, "lon_deg": 181.0, "alt_m": 1.0}, "outside \\[-180, 180\\]"),
        ({"lat_deg": math.nan, "lon_deg": 0.0, "alt_m": 1.0}, "must be finite"),
        ({"lat_deg": 1.0, "lon_deg": 1.0}, "needs alt_m"),
        ({"lat_deg": 1.0, "alt_m": 1.0}, "come together"),
        ({"ned_m": (1.0, 2.0)}, "needs 3 values"),
        ({"ned_m": (1.0, math.inf, 0.0)}, "must be finite"),
        ({"ned_m": (1.0, 2.0, 3.0), "lat_deg": 1.0, "lon_deg": 1.0}, "not both"),
        ({"ned_m": (1.0, 2.0, 3.0), "hold_s": -1.0}, "hold_s must be >= 0"),
        ({"ned_m": (1.0, 2.0, 3.0), "speed_mps": 0.0}, "speed_mps must be > 0"),
        ({"ned_m": (1.0, 2.0, 3.0), "acceptance_radius_m": "big"}, "must be a number"),
    ],
)
def test_item_checks_name_the_problem(kwargs: dict, message: str) -> None:
    with pytest.raises(MissionError, match=message):
        MissionItem(ItemKind.WAYPOINT, **kwargs)


def test_mission_validate() -> None:
    with pytest.raises(MissionError, match="no items"):
        Mission(items=[]).validate()
    with pytest.raises(MissionError, match="at most 10000"):
        Mission(items=[MissionItem(ItemKind.RTL)] * 10_001).validate()
    with pytest.raises(MissionError, match="needs turns"):
        Mission(items=[MissionItem(ItemKind.LOITER_TURNS)]).validate()
    with pytest.raises(MissionError, match="latitude"):
        Origin(100.0, 0.0, 0.0)


def test_path_takeoff_climbs_and_land_ends() -> None:
    mission = Mission(items=[
        MissionItem(ItemKind.TAKEOFF, alt_m=10.0),
        MissionItem.from_local_ned(ItemKind.WAYPOINT, (10, 0, -10)),
        MissionItem(ItemKind.LAND, ned_m=(10, 10, 0)),
        MissionItem.from_local_ned(ItemKind.WAYPOINT, (99, 99, -10)),
    ])
    path = mission.path_ned_m()
    assert [i for i, _ in path] == [0, 1, 2]
    np.testing.assert_allclose(path[0][1], [0, 0, -10])
    np.testing.assert_allclose(path[2][1], [10, 10, -10])  # land: fly over at the current height, then descend


def test_every_mission_result_has_its_name() -> None:
    from mission.transfer import MissionTransferError, mission_result_name

    names = [mission_result_name(r) for r in range(16)]
    assert names[0] == "MAV_MISSION_ACCEPTED" and names[4] == "MAV_MISSION_NO_SPACE"
    assert names[13] == "MAV_MISSION_INVALID_SEQUENCE" and names[15] == "MAV_MISSION_OPERATION_CANCELLED"
    assert all(n.startswith("MAV_MISSION_") for n in names) and len(set(names)) == 16
    assert mission_result_name(99) == "MAV_MISSION_RESULT 99"
    assert MissionTransferError("x", 14).result_name == "MAV_MISSION_DENIED"


def test_a_dead_link_is_a_transfer_error() -> None:
    """A socket that fails under the client (tiny inline fake: only the failure is simulated)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from mission.transfer import MissionClient, MissionTransferError

    class DeadLink:
        def __init__(self, fail_on_send: bool) -> None:
            self.fail_on_send = fail_on_send
            self.mav = mavlink.MAVLink(self, srcSystem=255, srcComponent=190)

        def write(self, data: bytes) -> None:
            if self.fail_on_send:
                raise BrokenPipeError(32, "Broken pipe")

        def recv_match(self, **kwargs: object) -> None:
            raise ConnectionResetError(104, "Connection reset by peer")

    with pytest.raises(MissionTransferError, match="link lost: Broken pipe"):
        MissionClient(DeadLink(True)).clear()
    with pytest.raises(MissionTransferError, match="link lost: Connection reset by peer"):
        MissionClient(DeadLink(False)).download()
