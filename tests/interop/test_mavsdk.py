"""MAVSDK (the native C++ library inside the `mavsdk` 4.x wheel) flies sim-bridge as it flies ArduPilot.

MAVSDK is a real third-party client with its own view of ArduPilot: it identifies the autopilot from
HEARTBEAT/AUTOPILOT_VERSION, derives health and "armable" from SYS_STATUS, reads GUIDED as OFFBOARD,
switches to GUIDED itself before NAV_TAKEOFF, flies `goto_location` with DO_REPOSITION, refuses missions
without the MISSION_INT capability, and expects COMMAND_ACKs within its retry window. Each step has a
wall-clock deadline; sim-bridge runs with --speedup so the flight takes seconds.
"""

from __future__ import annotations

import concurrent.futures
import json
import math
from collections.abc import Callable
from typing import Any

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk  # a dev dependency: missing = failure
from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry

from tests.simproc import SimBridge, wait_for

SPEEDUP = 5.0
M_PER_DEG_LAT = 111_320.0
pytestmark = pytest.mark.timeout(240)


def within(fn: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """Run a blocking MAVSDK call with a wall-clock deadline (MAVSDK has its own, this is the backstop)."""
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    future = pool.submit(fn)
    try:
        return future.result(timeout=timeout_s)
    except concurrent.futures.TimeoutError:
        raise AssertionError(f"MAVSDK {what} did not return within {timeout_s:.0f} s") from None
    finally:
        pool.shutdown(wait=False)


class Client:
    def __init__(self, sim: SimBridge, instance: Mavsdk, system: Any) -> None:
        self.sim = sim
        self.mavsdk = instance
        self.system = system
        self.action = Action(system)
        self.telemetry = Telemetry(system)
        self.mission_raw = MissionRaw(system)

    def wait(self, predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
        try:
            return wait_for(predicate, timeout_s, what, poll_s=0.05)
        except TimeoutError as err:
            raise AssertionError(f"{err}\n--- sim-bridge stderr (tail) ---\n{self.sim.log_tail()}") from None


@pytest.fixture(scope="module")
def client():
    with SimBridge(speedup=SPEEDUP, seed=11) as sim:
        instance = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            url = "tcpout://" + sim.client_url(0).split(":", 1)[1]
            instance.add_any_connection(url)
            system = within(lambda: instance.first_autopilot(20.0), 25.0, "first_autopilot")
            assert system is not None, f"MAVSDK found no autopilot on {url}\n{sim.log_tail()}"
            yield Client(sim, instance, system)
        finally:
            instance.destroy()


def test_connects_and_sees_an_ardupilot_multicopter(client):
    assert client.system.is_connected()
    assert client.system.autopilot_type() == Autopilot.ARDUPILOT
    assert client.system.has_autopilot()


def test_telemetry_rates_are_accepted(client):
    """MAVSDK's set_rate_* send SET_MESSAGE_INTERVAL and raise unless ACCEPTED. SYS_STATUS (which MAVSDK's
    health and is_armable come from) has no setter: ArduPilot's streams are off until asked, so ask for it
    with a raw COMMAND_LONG through MavlinkDirect, as a MAVSDK user of ArduPilot must."""
    tel = client.telemetry
    assert command_long_direct(client, 511, (1, 1e6)) == 0
    for name, setter in (("position", tel.set_rate_position), ("attitude", tel.set_rate_attitude_euler),
                         ("in_air", tel.set_rate_in_air), ("landed_state", tel.set_rate_landed_state),
                         ("home", tel.set_rate_home)):
        within(lambda s=setter: s(5.0), 10.0, f"telemetry.set_rate_{name}(5)")  # raises unless ACCEPTED


def command_long_direct(client: Client, command: int, params: tuple[float, ...]) -> int:
    """A raw COMMAND_LONG through MavlinkDirect (for what MAVSDK has no call for); returns the ACK's result."""
    fields = {"target_system": 1, "target_component": 1, "command": command, "confirmation": 0}
    fields.update({f"param{i}": float(p) for i, p in enumerate(tuple(params) + (0.0,) * (7 - len(params)), 1)})
    request = MavlinkMessage(message_name="COMMAND_LONG", system_id=245, component_id=190, target_system_id=1,
                             target_component_id=1, fields_json=json.dumps(fields))
    ack = within(lambda: MavlinkDirect(client.system).send_command(request), 10.0,
                 f"MavlinkDirect COMMAND_LONG {command}")
    assert ack.message_name == "COMMAND_ACK", ack
    return int(json.loads(ack.fields_json)["result"])


def test_param_plugin_reads_and_writes_typed_parameters(client):
    """MAVSDK's param plugin checks types: floats are REAL32, DISARM_DELAY an integer (INT8 in ArduPilot)."""
    param = Param(client.system)
    assert within(lambda: param.get_param_float("GUID_TIMEOUT"), 15.0, "get_param_float(GUID_TIMEOUT)") == 3.0
    assert within(lambda: param.get_param_int("DISARM_DELAY"), 15.0, "get_param_int(DISARM_DELAY)") == 10
    within(lambda: param.set_param_float("WPNAV_SPEED", 280.0), 15.0, "set_param_float(WPNAV_SPEED)")
    assert within(lambda: param.get_param_float("WPNAV_SPEED"), 15.0, "get_param_float(WPNAV_SPEED)") == 280.0
    everything = within(param.get_all_params, 60.0, "get_all_params()")
    names = {p.name for p in everything.float_params} | {p.name for p in everything.int_params}
    assert {"GUID_TIMEOUT", "DISARM_DELAY", "SYSID_MYGCS", "SIM_WIND_DIR"} <= names


def test_telemetry_position_attitude_armed_flight_mode(client):
    tel = client.telemetry
    client.wait(lambda: tel.health().is_global_position_ok and tel.health().is_home_position_ok, 30.0,
                "MAVSDK health: global position and home OK")
    home = tel.home()
    def near_home() -> Any:
        p = tel.position()
        return p if abs(p.latitude_deg - home.latitude_deg) < 1e-4 else None

    def finite_attitude() -> Any:
        a = tel.attitude_euler()
        return a if math.isfinite(a.roll_deg) else None

    pos = client.wait(near_home, 10.0, "a position near home")
    assert abs(pos.relative_altitude_m) < 0.5 and math.isfinite(pos.absolute_altitude_m)
    att = client.wait(finite_attitude, 10.0, "attitude")
    assert abs(att.roll_deg) < 5 and abs(att.pitch_deg) < 5 and math.isfinite(att.yaw_deg)
    assert tel.armed() is False
    assert tel.flight_mode() != FlightMode.UNKNOWN


def test_health_turns_armable(client):
    client.wait(lambda: client.telemetry.health().is_armable, 30.0, "MAVSDK health.is_armable (SYS_STATUS prearm bit)")


def test_arm_and_takeoff(client):
    tel, action = client.telemetry, client.action
    within(lambda: action.set_takeoff_altitude(5.0), 10.0, "action.set_takeoff_altitude(5)")
    within(action.arm, 15.0, "action.arm()")
    client.wait(tel.armed, 5.0, "telemetry.armed() after arming")
    within(action.takeoff, 15.0, "action.takeoff()")
    client.wait(lambda: tel.position().relative_altitude_m > 4.5, 30.0, "reaching 4.5 m after takeoff")
    assert tel.in_air()
    assert tel.flight_mode() == FlightMode.OFFBOARD, f"flight mode {tel.flight_mode()!r}: GUIDED is OFFBOARD"


def test_goto_location(client):
    tel, action = client.telemetry, client.action
    home = tel.home()
    target_lat = home.latitude_deg + 10 / M_PER_DEG_LAT
    target_alt = home.absolute_altitude_m + 6.0
    within(lambda: action.goto_location(target_lat, home.longitude_deg, target_alt, float("nan")), 15.0,
           "action.goto_location()")

    def arrived() -> bool:
        p = tel.position()
        north_m = (p.latitude_deg - target_lat) * M_PER_DEG_LAT
        east_m = (p.longitude_deg - home.longitude_deg) * M_PER_DEG_LAT * math.cos(math.radians(home.latitude_deg))
        return math.hypot(north_m, east_m) < 1.0 and abs(p.absolute_altitude_m - target_alt) < 0.7

    client.wait(arrived, 40.0, "arriving within 1 m of the goto target 10 m north, 6 m up")


def test_hold(client):
    """MAVSDK's hold() on ArduPilot selects a position-holding mode (LOITER/BRAKE), reported back as HOLD."""
    tel = client.telemetry
    within(client.action.hold, 15.0, "action.hold()")
    client.wait(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0, "flight mode HOLD")

    def still() -> bool:
        v = tel.velocity_ned()
        return math.sqrt(v.north_m_s**2 + v.east_m_s**2 + v.down_m_s**2) < 0.2

    client.wait(still, 10.0, "coming to rest in HOLD")  # it may have arrived from the goto still moving
    start = tel.position()

    def drift_m() -> float:
        p = tel.position()
        return math.hypot((p.latitude_deg - start.latitude_deg) * M_PER_DEG_LAT,
                          (p.longitude_deg - start.longitude_deg) * M_PER_DEG_LAT
                          * math.cos(math.radians(start.latitude_deg)))

    with pytest.raises(AssertionError, match="timed out"):  # it must stay put for 2 s wall (10 s simulated)
        client.wait(lambda: drift_m() > 1.0, 2.0, "drifting more than 1 m while holding")


def test_offboard_position_then_velocity_in_guided(client):
    """MAVSDK's offboard on ArduPilot: GUIDED with SET_POSITION_TARGET_LOCAL_NED (position, then velocity
    setpoints, NED from the EKF origin); stop() leaves offboard for a position-holding mode (HOLD)."""
    tel, offboard = client.telemetry, Offboard(client.system)
    within(lambda: tel.set_rate_position_velocity_ned(10.0), 10.0, "telemetry.set_rate_position_velocity_ned")
    within(lambda: offboard.set_position_ned(PositionNedYaw(0.0, 5.0, -6.0, 0.0)), 5.0, "offboard.set_position_ned")
    within(offboard.start, 15.0, "offboard.start()")
    client.wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "flight mode OFFBOARD")

    def near_target() -> bool:
        p = tel.position_velocity_ned().position
        return math.hypot(p.north_m - 0.0, p.east_m - 5.0) < 0.7 and abs(p.down_m + 6.0) < 0.7

    client.wait(near_target, 30.0, "reaching the offboard position setpoint (0 N, 5 E, 6 m up)")
    within(lambda: offboard.set_velocity_ned(VelocityNedYaw(0.0, -1.0, 0.0, 0.0)), 5.0, "offboard.set_velocity_ned")
    client.wait(lambda: abs(tel.velocity_ned().east_m_s + 1.0) < 0.15, 15.0, "flying west at 1 m/s")
    within(offboard.stop, 15.0, "offboard.stop()")
    client.wait(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0, "flight mode HOLD after offboard.stop()")
    client.wait(lambda: math.hypot(tel.velocity_ned().north_m_s, tel.velocity_ned().east_m_s) < 0.2, 15.0,
                "coming to rest after offboard.stop()")


def mission_items(home: Any) -> list[MissionItem]:
    lat0, lon0 = int(round(home.latitude_deg * 1e7)), int(round(home.longitude_deg * 1e7))
    items = [MissionItem(seq=0, frame=0, command=16, current=0, autocontinue=1, x=lat0, y=lon0, z=0.0)]
    for i, (north_m, east_m) in enumerate([(10, 0), (10, 10), (0, 10)], start=1):
        lat = lat0 + int(north_m / M_PER_DEG_LAT * 1e7)
        lon = lon0 + int(east_m / (M_PER_DEG_LAT * math.cos(math.radians(home.latitude_deg))) * 1e7)
        items.append(MissionItem(seq=i, frame=6, command=16, current=1 if i == 1 else 0, autocontinue=1,
                                 param4=float("nan"), x=lat, y=lon, z=8.0))
    return items


def test_mission_raw_upload_and_download(client):
    uploaded = mission_items(client.telemetry.home())
    within(lambda: client.mission_raw.upload_mission(uploaded), 30.0, "mission_raw.upload_mission()")
    downloaded = within(client.mission_raw.download_mission, 30.0, "mission_raw.download_mission()")
    assert [d.seq for d in downloaded] == [u.seq for u in uploaded], [str(d) for d in downloaded]
    for up, down in zip(uploaded[1:], downloaded[1:], strict=True):
        assert (down.command, down.x, down.y) == (up.command, up.x, up.y), str(down)
        assert down.z == pytest.approx(up.z)
        assert down.frame in (3, 6), f"frame {down.frame}: ArduPilot returns 3 for an uploaded 6"
    assert downloaded[0].frame == 0, "seq 0 is home in MAV_FRAME_GLOBAL"


def test_mission_raw_runs_pauses_resumes_and_reports_progress(client):
    """start_mission (AUTO), progress from MISSION_CURRENT, pause_mission (a position hold, reported HOLD) and
    start_mission again, until the progress reaches the total."""
    tel, mission = client.telemetry, client.mission_raw
    progress: list[tuple[int, int]] = []
    handle = mission.subscribe_mission_progress(lambda p, *_: progress.append((p.current, p.total)))
    try:
        within(mission.start_mission, 15.0, "mission_raw.start_mission()")
        client.wait(lambda: tel.flight_mode() == FlightMode.MISSION, 5.0, "flight mode MISSION")
        client.wait(lambda: progress and progress[-1][0] >= 2, 40.0, f"progress to item 2 ({progress})")
        within(mission.pause_mission, 15.0, "mission_raw.pause_mission()")
        client.wait(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0, "flight mode HOLD while paused")
        client.wait(lambda: math.hypot(tel.velocity_ned().north_m_s, tel.velocity_ned().east_m_s) < 0.3, 15.0,
                    "stopping while paused")
        within(mission.start_mission, 15.0, "mission_raw.start_mission() to resume")
        client.wait(lambda: progress and progress[-1][0] == progress[-1][1] == 4, 60.0,
                    f"the mission's progress to reach 4 of 4 ({progress})")
    finally:
        mission.unsubscribe_mission_progress(handle)
    seen = [c for c, _ in progress]
    assert seen == sorted(seen), f"progress went backwards: {progress}"


def test_land_and_disarm(client):
    tel, action = client.telemetry, client.action
    within(action.land, 15.0, "action.land()")
    client.wait(lambda: tel.flight_mode() == FlightMode.LAND, 5.0, "flight mode LAND")
    client.wait(lambda: not tel.armed(), 60.0, "touchdown and automatic disarm")
    client.wait(lambda: not tel.in_air(), 10.0, "in_air False after landing")
    assert tel.position().relative_altitude_m < 0.5


def test_terminate_stops_the_motors_in_flight(client):
    """action.terminate() sends MAV_CMD_DO_FLIGHTTERMINATION; Copter without advanced failsafe disarms at once,
    in flight too (GCS_MAVLINK_Copter::handle_flight_termination), and the vehicle falls."""
    tel, action = client.telemetry, client.action
    # MAVSDK has no mode setter; its hold() picks BRAKE on the ground, which ArduPilot will not arm in
    assert command_long_direct(client, 176, (1, 4)) == 0, "DO_SET_MODE GUIDED"
    within(action.arm, 15.0, "action.arm()")
    within(action.takeoff, 15.0, "action.takeoff()")
    client.wait(lambda: tel.position().relative_altitude_m > 3.0, 30.0, "climbing above 3 m")
    within(action.terminate, 15.0, "action.terminate()")  # raises unless ACCEPTED
    client.wait(lambda: not tel.armed(), 5.0, "disarmed by the flight termination")
    client.wait(lambda: tel.position().relative_altitude_m < 0.5, 20.0, "falling to the ground")
