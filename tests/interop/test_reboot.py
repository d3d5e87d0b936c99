"""MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (246) as ArduPilot 4.6 handles it (GCS_MAVLINK::handle_preflight_reboot
in libraries/GCS_MAVLink/GCS_Common.cpp; GCS_MAVLINK_Copter::handle_preflight_reboot only adds the
ESC-calibration refusal): armed → FAILED without a STATUSTEXT unless param6 / y is the force value 20190226;
param1 other than 1 (reboot) or 3 (reboot into the bootloader) → UNSUPPORTED; else ACK ACCEPTED to the
sender and the autopilot restarts: its links go silent, then it boots again with its clock from zero, in
STABILIZE, disarmed, with no home until the EKF origin is set again, no streams until asked; parameters and the
stored mission persist. sim-bridge's process and sockets stay up (a TCP client keeps its connection).

Lock-step sim-bridge and a pymavlink client for the protocol; MAVSDK's ``action.reboot()`` for a real client.
"""

from __future__ import annotations

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import Telemetry

from tests.interop.mavdriver import (
    GUIDED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    STABILIZE,
    Driver,
    download_items,
    upload_positions,
)
from tests.interop.test_mavsdk import within
from tests.simproc import SimBridge, wait_for

pytestmark = pytest.mark.timeout(240)

REBOOT = 246
FORCE_REBOOT = 20190226
GET_HOME_POSITION = 410


def _boot_ms(drv: Driver, since: int) -> int:
    return int(drv.wait("ATTITUDE", since=since, max_sim_s=2.0, what="an ATTITUDE").msg.time_boot_ms)


def test_reboot_when_disarmed_restarts_the_autopilot_and_keeps_parameters_and_mission():
    with SimBridge(lockstep=True, seed=51) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        home = drv.run_until(lambda: drv.last("HOME_POSITION"), 60.0, "HOME_POSITION")
        lat, lon = home.latitude, home.longitude
        assert drv.param_set("WPNAV_SPEED", 444.0).param_value == pytest.approx(444.0)
        items = [(0, 0, 16, lat, lon, 584.0), (1, 3, 16, lat + 1000, lon, 10.0),
                 (2, 3, 16, lat + 1000, lon + 1000, 10.0)]
        assert upload_positions(drv, items).type == 0
        drv.run_for(5.0)
        before_ms = _boot_ms(drv, drv.mark())
        assert before_ms > 5000

        ack = drv.command(REBOOT, [1])
        assert ack.result == MAV_RESULT_ACCEPTED
        assert (ack.target_system, ack.target_component) == (255, 190), "the ACK names its requester"
        silent_from = drv.mark()
        drv.run_for(0.9)
        heard = [r.type for r in drv.log[silent_from:]]
        assert heard == [], f"the rebooting vehicle was not silent: {heard}"
        hb = drv.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, since=silent_from, max_sim_s=1.0,
                      what="the first HEARTBEAT after the reboot").msg
        assert hb.custom_mode == STABILIZE and not hb.base_mode & 0x80
        # RAM is gone: no home until the EKF origin is set again, no streams until asked for
        assert drv.command(GET_HOME_POSITION).result == MAV_RESULT_FAILED, "home survived the reboot"
        assert not drv.find("ATTITUDE", since=silent_from), "a stream survived the reboot"
        cursor = drv.mark()
        assert drv.set_interval(30, 10.0).result == MAV_RESULT_ACCEPTED
        after_ms = _boot_ms(drv, cursor)
        assert 900 <= after_ms < 2500 < before_ms, f"boot clock {before_ms} ms before, {after_ms} ms after"
        cursor = drv.mark()
        drv.conn.mav.timesync_send(0, 424242)
        sync = drv.wait("TIMESYNC", lambda m: m.ts1 == 424242, since=cursor, max_sim_s=1.0).msg
        assert sync.tc1 / 1e6 < 2500, f"TIMESYNC answers on the old clock: tc1 {sync.tc1} ns"
        new_home = drv.wait("HOME_POSITION", since=silent_from, max_sim_s=5.0, what="home set again").msg
        assert (new_home.latitude, new_home.longitude) == (lat, lon)
        # what is stored persists: parameters and the mission
        assert drv.param_read("WPNAV_SPEED").param_value == pytest.approx(444.0)
        got = download_items(drv)
        assert [(m.seq, m.x, m.y) for m in got[1:]] == [(1, lat + 1000, lon), (2, lat + 1000, lon + 1000)]
        assert sim.alive() and "reboot commanded by sysid 255" in sim.log_text()


def test_reboot_is_refused_armed_unless_forced_and_needs_param1_1_or_3():
    with SimBridge(lockstep=True, seed=52) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        assert drv.command(REBOOT, [0]).result == MAV_RESULT_UNSUPPORTED  # param1 0: nothing to do
        assert drv.command(REBOOT, [2]).result == MAV_RESULT_UNSUPPORTED  # a shutdown: not done by 4.6
        assert drv.set_mode(GUIDED).result == MAV_RESULT_ACCEPTED
        drv.arm_when_ready()
        cursor = drv.mark()
        ack = drv.command(REBOOT, [1])
        assert ack.result == MAV_RESULT_FAILED, "an armed vehicle rebooted"
        assert drv.command(REBOOT, [0]).result == MAV_RESULT_FAILED  # armed is checked before param1
        drv.run_for(1.5)
        assert not drv.texts(since=cursor), f"ArduPilot refuses without a STATUSTEXT: {drv.texts(since=cursor)}"
        assert drv.armed() and drv.mode() == GUIDED
        ack = drv.command(REBOOT, [1, 0, 0, 0, 0, FORCE_REBOOT])  # param6: magic_force_reboot_value
        assert ack.result == MAV_RESULT_ACCEPTED
        forced = drv.mark()
        drv.run_for(1.2)
        assert drv.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, since=forced, max_sim_s=2.0).msg
        assert not drv.armed() and drv.mode() == STABILIZE, "a forced reboot left the motors running"


def test_mavsdk_action_reboot():
    """MAVSDK's action.reboot() (COMMAND_LONG 246, param1..4 = 1) returns once ACCEPTED; the autopilot comes
    back on the same TCP connection, disarmed, and MAVSDK keeps talking to it."""
    with SimBridge(speedup=5.0, seed=53) as sim:
        instance = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            instance.add_any_connection("tcpout://" + sim.client_url(0).split(":", 1)[1])
            system = within(lambda: instance.first_autopilot(20.0), 25.0, "first_autopilot")
            assert system is not None, sim.log_tail()
            action, tel = Action(system), Telemetry(system)
            within(action.reboot, 15.0, "action.reboot()")  # raises unless ACCEPTED
            wait_for(lambda: "reboot complete" in sim.log_text(), 20.0, "the vehicle coming back")
            within(lambda: tel.set_rate_in_air(2.0), 10.0, "a request after the reboot")  # ACCEPTED again
            assert system.is_connected() and tel.armed() is False
        finally:
            instance.destroy()
