"""Telemetry state: only the autopilot's messages count; freshness on the wall clock."""

from __future__ import annotations

import math

import numpy as np

from supervisor.link import mavlink2
from supervisor.telemetry import Telemetry, mode_name


def _from(msg, sysid: int, compid: int):
    codec = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(codec))[0]


def test_only_the_autopilots_heartbeat_sets_mode_and_armed():
    t = Telemetry()
    assert t.update(_from(mavlink2.MAVLink_heartbeat_message(2, 3, 0xD9, 4, 4, 3), 1, 1), 10.0)
    assert t.mode == 4 and t.armed and mode_name(t.mode) == "GUIDED"
    # a GCS (sysid 255), another component of the vehicle, and a GCS-typed heartbeat from sysid 1 are ignored
    assert not t.update(_from(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 5, 4, 3), 255, 190), 11.0)
    assert not t.update(_from(mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 5, 4, 3), 1, 191), 11.0)
    assert not t.update(_from(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 5, 4, 3), 1, 1), 11.0)
    assert t.mode == 4 and t.heartbeat_rx == 10.0


def test_position_attitude_home_and_freshness():
    t = Telemetry()
    assert not t.state_fresh(0.5, now=0.0)
    t.update(_from(mavlink2.MAVLink_local_position_ned_message(1500, 1, 2, -10, 0.5, 0, 0), 1, 1), 100.0)
    t.update(_from(mavlink2.MAVLink_attitude_message(1510, 0.1, -0.1, 3.0, 0.01, 0.02, 0.03), 1, 1), 100.1)
    np.testing.assert_allclose(t.position_ned_m, [1, 2, -10])
    np.testing.assert_allclose(t.euler_rad, [0.1, -0.1, 3.0], rtol=1e-6)
    assert t.position_boot_ms == 1500 and t.boot_ms == 1510
    assert t.state_fresh(0.5, now=100.4) and not t.state_fresh(0.5, now=100.7)
    assert math.isinf(Telemetry.age_s(0.0))
    home = mavlink2.MAVLink_home_position_message(473977420, 85455940, 488000, 0.5, -0.5, 0.0, [1, 0, 0, 0], 0, 0, 0)
    t.update(_from(home, 1, 1), 101.0)
    assert t.home_lat_lon_alt == (47.397742, 8.545594, 488.0)
    np.testing.assert_allclose(t.home_ned_m, [0.5, -0.5, 0.0])


def test_landed_state_and_statustext():
    t = Telemetry()
    assert t.landed  # disarmed, nothing else known
    t.update(_from(mavlink2.MAVLink_heartbeat_message(2, 3, 0xD9, 4, 4, 3), 1, 1), 1.0)
    assert not t.landed
    t.update(_from(mavlink2.MAVLink_extended_sys_state_message(0, 1), 1, 1), 1.0)
    assert t.landed  # armed but on the ground
    t.update(_from(mavlink2.MAVLink_statustext_message(4, b"Arm: Need Position Estimate"), 1, 1), 2.0)
    assert t.statustexts[-1].text == "Arm: Need Position Estimate"


def test_an_autopilot_reboot_voids_home_but_a_late_sample_does_not():
    t = Telemetry()
    home = mavlink2.MAVLink_home_position_message(473977420, 85455940, 488000, 1.0, 2.0, 0.0, [1, 0, 0, 0], 0, 0, 0)
    assert t.update(_from(home, 1, 1), 1.0)
    assert t.update(_from(mavlink2.MAVLink_local_position_ned_message(60_000, 1, 2, -10, 0, 0, 0), 1, 1), 2.0)
    # a sample 2.5 s late (a second route): not a reboot
    assert t.update(_from(mavlink2.MAVLink_attitude_message(57_500, 0, 0, 0, 0, 0, 0), 1, 1), 2.1)
    assert t.reboots == 0 and t.home_ned_m is not None and t.boot_ms == 60_000
    # the clock starts again: the old home (and its EKF origin) belong to the previous boot
    assert t.update(_from(mavlink2.MAVLink_attitude_message(4_000, 0, 0, 0, 0, 0, 0), 1, 1), 3.0)
    assert t.reboots == 1 and t.boot_ms == 4_000
    assert t.home_ned_m is None and t.home_lat_lon_alt is None and t.home_rx == 0.0
    assert t.update(_from(home, 1, 1), 4.0) and np.allclose(t.home_ned_m, [1.0, 2.0, 0.0])


def test_a_non_finite_position_is_no_position_and_the_last_finite_yaw_is_kept():
    """Issue 17.7: NaN positions used to count as fresh telemetry, so a lost estimate never became a lost link."""
    t = Telemetry()
    assert t.update(_from(mavlink2.MAVLink_local_position_ned_message(1000, 1, 2, -10, 0, 0, 0), 1, 1), 100.0)
    for n, bad in enumerate(((math.nan, 2, -10), (1, math.inf, -10), (1, 2, math.nan)), start=1):
        assert not t.update(_from(mavlink2.MAVLink_local_position_ned_message(1000 + n * 100, *bad, 0, 0, 0), 1, 1),
                            100.0 + n * 0.3)
    np.testing.assert_allclose(t.position_ned_m, [1, 2, -10])  # the last usable one, ageing
    assert t.position_rx == 100.0 and t.position_boot_ms == 1000 and t.boot_ms == 1300
    assert t.position_unusable_rx == 100.9 and t.position_unusable_fields == ("z",)
    assert t.counts["LOCAL_POSITION_NED unusable"] == 3 and t.counts["LOCAL_POSITION_NED"] == 1
    t.update(_from(mavlink2.MAVLink_attitude_message(1310, 0, 0, 0.0, 0, 0, 0), 1, 1), 100.95)
    assert not t.state_fresh(0.5, now=101.0)
    # a NaN velocity with a finite position is a position (the velocity is the policy's input, guarded there)
    assert t.update(_from(mavlink2.MAVLink_local_position_ned_message(1400, 1, 2, -9, math.nan, 0, 0), 1, 1), 101.0)
    assert t.state_fresh(0.5, now=101.0)
    # yaw: the latest finite one is remembered through NaN ATTITUDEs
    assert t.last_finite_yaw_rx == 100.95 and t.last_finite_yaw_rad == 0.0
    t.update(_from(mavlink2.MAVLink_attitude_message(1500, 0, 0, 1.5, 0, 0, 0), 1, 1), 101.1)
    t.update(_from(mavlink2.MAVLink_attitude_message(1600, 0, 0, math.nan, 0, 0, 0), 1, 1), 101.2)
    assert math.isnan(t.euler_rad[2]) and t.last_finite_yaw_rad == 1.5 and t.last_finite_yaw_rx == 101.1
