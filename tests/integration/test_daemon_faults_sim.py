"""Faults mid-flight, end to end: a real `sim-bridge`, the real `supervisor run` process, a ground station
(pymavlink, system 255, on the simulator's TCP port) and a loopback UDP relay between daemon and simulator.

What the daemon does to the aircraft when the autopilot disarms in GUIDED, a failsafe switches to LAND, the
position estimate goes while HEARTBEATs continue, or the operator aborts twice at once.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from tests.daemonproc import DaemonProc, UdpRelay, start_flight
from tests.simproc import SimBridge, SimBridgeError, command_long, free_port, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
GUIDED, LOITER, LAND, BRAKE = 4, 5, 9, 17
MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM = 176, 400


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _config(url: str, **flight: float) -> dict:
    return {"link": {"url": url}, "flight": {"takeoff": True, "telemetry_timeout_s": 1.0, **flight}}


def _mode_requests(relay: UdpRelay, after: float = 0.0) -> list[int]:
    return [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG", after=after)
            if m.command == MAV_CMD_DO_SET_MODE]


def _quiet_for(relay: UdpRelay, kind: str, after: float, seconds: float) -> list:
    """What the daemon sent of ``kind`` after ``after``, collected until ``seconds`` past now."""
    end = time.monotonic() + seconds
    wait_for(lambda: time.monotonic() >= end, seconds + 1.0, f"{seconds} s of watching")
    return relay.sent_to_sim(kind, after=after)


def test_a_disarm_in_guided_stops_commanding_at_once(tmp_path):
    """A disarm switch or forced disarm leaves the mode GUIDED: no mode change to see, but nothing to fly
    either. The daemon used to stream targets (and report `flying`) until the leg timed out, 120 s later."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=11) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            gcs = sim.connect(1)
            sent = time.monotonic()
            ack = command_long(gcs, MAV_CMD_COMPONENT_ARM_DISARM, [0, 21196])  # forced disarm, in the air
            assert ack.result == 0, ack
            disarmed = wait_for(lambda: relay.first_to_daemon(
                lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and not m.base_mode & 0x80,
                after=sent), 3, "a disarmed HEARTBEAT")
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "the daemon to stand down")
            assert st["last_outcome"] == "disarmed", st
            assert "autopilot disarmed during leg " in st["last_error"], st
            assert "commanding stopped" in st["last_error"], st
            late = _quiet_for(relay, "SET_POSITION_TARGET_LOCAL_NED", disarmed + 0.05, 1.0)
            assert late == [], f"{len(late)} setpoints to a disarmed vehicle"
            assert _mode_requests(relay) == [GUIDED]  # nothing asked of the autopilot after the disarm


def test_a_failsafe_land_is_reported_with_the_autopilots_reason(tmp_path):
    """A GCS failsafe (FS_GCS_ENABLE 5: LAND) mid-leg: commanding stops, the report names the failsafe the
    autopilot announced, and the daemon never switches back."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=12) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            gcs = sim.connect(1)  # heard as SYSID_MYGCS: from now on its silence is a GCS failsafe
            gcs.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 5, 2)  # then it goes quiet
            st = d.wait_status(lambda s: s["state"] == "idle", 10, "the daemon to stand down")
            assert st["mode"] == "LAND" and st["last_outcome"] == "override", st
            assert "mode changed to LAND during leg" in st["last_error"], st
            assert "(autopilot: GCS Failsafe" in st["last_error"], st
            assert _mode_requests(relay) == [GUIDED]


def test_position_lost_while_heartbeats_continue_is_named_and_a_failsafe_land_is_left_alone(tmp_path):
    """GPS/EKF loss: LOCAL_POSITION_NED stops, HEARTBEATs continue, and ArduPilot's EKF failsafe lands. The
    daemon used to report a lost link and wait in link_lost for a position that never came back, refusing
    `supervisor fly`, though the HEARTBEAT showed the failsafe's LAND."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=13) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(_config(relay.url_for_daemon, preflight_timeout_s=3.0), args=["--no-policy"],
                           workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            lost = time.monotonic()
            relay.drop_to_daemon = {"LOCAL_POSITION_NED"}
            st = d.wait_status(lambda s: "position estimate lost" in s["last_error"], 6, "position loss named")
            assert st["state"] == "link_lost" and st["link_age_s"] < 1.5, st
            gcs = sim.connect(1)
            ack = command_long(gcs, MAV_CMD_DO_SET_MODE, [1, LAND])  # as FS_EKF_ACTION 1 does
            assert ack.result == 0, ack
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "the daemon to stand down")
            assert "vehicle in LAND: left alone" in st["last_error"], st
            assert st["last_outcome"] == "link_lost", st
            assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=lost + 1.1) == []
            assert _mode_requests(relay) == [GUIDED]  # no BRAKE over a failsafe's LAND
            again = d.control("fly")  # idle again: the operator may start another flight
            assert again["ok"], again
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 2, 10, "the second flight refused")
            assert "preflight: position estimate" in st["last_error"], st


def test_two_aborts_at_once_ask_for_brake_once(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=14) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            began = time.monotonic()
            replies: list[dict] = []
            threads = [threading.Thread(target=lambda: replies.append(d.control("abort"))) for _ in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(10)
            assert len(replies) == 2 and all(r["ok"] for r in replies), replies
            assert sorted(r["message"] for r in replies) == [
                "aborted (operator abort); BRAKE accepted", "aborted (operator abort); mode left as BRAKE"], replies
            brakes = _quiet_for(relay, "COMMAND_LONG", began, 0.5)
            assert [int(m.param2) for _, m in brakes if m.command == MAV_CMD_DO_SET_MODE] == [BRAKE]
            assert d.status()["mode"] == "BRAKE"


def test_an_autopilot_reboot_mid_leg_is_named_and_the_fresh_autopilot_left_alone(tmp_path):
    """sim-bridge killed mid-leg and started again on the same ports: its clock starts from 0, it boots
    disarmed on the ground and streams nothing until asked. The daemon stops commanding, asks for the
    message rates again, says the autopilot rebooted, commands nothing else, and can be asked to fly."""
    udp, tcp = free_port("udp"), free_port("tcp")
    listen = [f"udpin:127.0.0.1:{udp}", f"tcp:127.0.0.1:{tcp}"]
    with UdpRelay(udp) as relay, \
            DaemonProc(_config(relay.url_for_daemon, preflight_timeout_s=3.0), args=["--no-policy"],
                       workdir=tmp_path) as d:
        sim = SimBridge(listen=listen, speedup=10.0, seed=15).start()
        try:
            start_flight(sim, SQUARE, d, until_leg=2)
        finally:
            assert sim.proc is not None
            sim.proc.kill()  # no clean stop: a power cut or a watchdog reset
            sim.proc.wait(5)
            with pytest.raises(SimBridgeError, match="exited with code -9"):
                sim.stop()
        sim.discard_log()
        down = time.monotonic()
        d.wait_status(lambda s: s["state"] == "link_lost", 5, "link_lost")
        # the fresh autopilot in real time: its clock starts well behind the old one's, as after a real reboot
        with SimBridge(listen=listen, seed=16):
            st = d.wait_status(lambda s: s["state"] == "idle", 30, "the daemon to stand down")
            assert "the autopilot rebooted" in st["last_error"], st
            assert "vehicle in STABILIZE, disarmed: left alone" in st["last_error"], st
            # every rate asked again and answered (position comes once its own rate is, before the others)
            d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5
                          and s["link"]["streams_ok"], 20, "telemetry and every rate from the rebooted autopilot")
            assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=down) == []
            assert _mode_requests(relay, after=down) == []
