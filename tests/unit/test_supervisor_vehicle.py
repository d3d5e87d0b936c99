"""The vehicle API against the scripted peer over real loopback UDP: ACK handling, retries, parameters."""

from __future__ import annotations

import asyncio

import pytest

from supervisor.link import MavLink
from supervisor.telemetry import Telemetry
from supervisor.vehicle import CommandError, Vehicle
from tests.unit.supervisor_peer import AutopilotPeer


def run_with_vehicle(peer: AutopilotPeer, body, timeout_s: float = 0.2, retries: int = 2):
    async def main():
        loop = asyncio.get_running_loop()
        link = MavLink(peer.url_for_daemon)
        vehicle = Vehicle(link, Telemetry(), command_timeout_s=timeout_s, command_retries=retries)
        link.start(vehicle.dispatch, loop)
        vehicle.send_heartbeat()  # the peer answers whoever spoke last
        try:
            for _ in range(300):
                if vehicle.telemetry.heartbeat_rx:
                    break
                await asyncio.sleep(0.01)
            else:
                raise AssertionError("no HEARTBEAT from the peer within 3 s")
            return await body(vehicle)
        finally:
            link.close()

    return asyncio.run(main())


def test_accepted_in_progress_then_accepted_and_refused_with_reason():
    with AutopilotPeer(command_results={400: [5, 0], 22: 4}, refusal_texts={22: "Takeoff: not landed"}) as peer:
        async def body(v):
            assert await v.command_long(400, 1) == 0
            with pytest.raises(CommandError, match=r"NAV_TAKEOFF refused: FAILED \(Takeoff: not landed\)"):
                await v.takeoff(10.0)
            await v.set_mode("LOITER")
        run_with_vehicle(peer, body)
        arms = [r for r in peer.of_type("COMMAND_LONG") if r.msg.command == 400]
        assert len(arms) == 1  # IN_PROGRESS is waited out, not resent
        assert peer.mode == 5


def test_no_ack_is_retried_with_confirmation_counting_up():
    with AutopilotPeer(command_results={176: None}) as peer:
        async def body(v):
            with pytest.raises(CommandError, match="DO_SET_MODE: no COMMAND_ACK within 0.20 s after 3 tries"):
                await v.set_mode("BRAKE")
        run_with_vehicle(peer, body)
        sent = [r.msg for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176]
        assert [m.confirmation for m in sent] == [0, 1, 2]


def test_an_ack_addressed_to_another_requester_is_not_ours():
    """A GCS asking for the same mode at the same moment gets its own ACK; it must not answer our command."""
    from supervisor.link import mavlink2

    with AutopilotPeer(command_results={176: None}) as peer:
        async def body(v):
            task = asyncio.ensure_future(v.set_mode("BRAKE"))
            for _ in range(100):  # the foreign ACK comes once our command is out, inside its 0.2 s ACK window
                if any(r.msg.command == 176 for r in peer.of_type("COMMAND_LONG")):
                    break
                await asyncio.sleep(0.005)
            else:
                raise AssertionError("the DO_SET_MODE never reached the peer")
            foreign = mavlink2.MAVLink_command_ack_message(176, 0, 0, 0, 255, 190)  # to the GCS at 255/190
            peer.send_unsigned(foreign)
            with pytest.raises(CommandError, match="no COMMAND_ACK"):
                await task
            peer.command_results.pop(176)  # now the peer answers (unaddressed, target 0/0): ours, accepted
            await v.set_mode("BRAKE")
        run_with_vehicle(peer, body)


def test_takeoff_is_sent_once():
    with AutopilotPeer(command_results={22: None}) as peer:
        async def body(v):
            with pytest.raises(CommandError, match="no COMMAND_ACK"):
                await v.takeoff(10.0)
        run_with_vehicle(peer, body)
        assert len([r for r in peer.of_type("COMMAND_LONG") if r.msg.command == 22]) == 1


def test_read_param_and_unknown_param():
    with AutopilotPeer(params={"PSC_POSXY_P": 1.25}) as peer:
        async def body(v):
            assert await v.read_param("PSC_POSXY_P") == pytest.approx(1.25)
            with pytest.raises(CommandError, match="parameter NOPE: no PARAM_VALUE"):
                await v.read_param("NOPE")
        run_with_vehicle(peer, body)


def test_setpoints_are_followed_by_a_timesync_and_only_its_answer_times_them():
    """The answer to the TIMESYNC sent behind a setpoint says by when the autopilot had it and every setpoint
    before it (its clock, ns). Setpoints less than 0.1 autopilot seconds apart get no probe of their own (the
    next one's answer times them); another client's answer or a request (tc1 0) times nothing."""
    import numpy as np

    from supervisor.link import mavlink2

    with AutopilotPeer() as peer:
        async def body(v):
            for k, boot_ms in enumerate((1000, 1100, 1150, 1200)):
                v.send_position_target(np.array([1.0 * k, 2.0, -10.0]), None, boot_ms=boot_ms)
            for _ in range(200):
                if len(peer.of_type("TIMESYNC")) == 3:
                    break
                await asyncio.sleep(0.005)
            probes = [r.msg for r in peer.of_type("TIMESYNC")]  # behind setpoints 1, 2 and 4
            assert [p.tc1 for p in probes] == [0, 0, 0] and len({p.ts1 for p in probes}) == 3
            # in order over one link: once the last is read, so were the others
            peer.send_unsigned(mavlink2.MAVLink_timesync_message(0, probes[1].ts1))  # a request, not an answer
            peer.send_unsigned(mavlink2.MAVLink_timesync_message(9_000_000_000, probes[2].ts1 + 1))  # not ours
            peer.send_unsigned(mavlink2.MAVLink_timesync_message(5_000_000_000, probes[0].ts1))
            for _ in range(200):
                if v.recent_setpoints[0].processed_ms is not None:
                    break
                await asyncio.sleep(0.005)
            assert [s.processed_ms for s in v.recent_setpoints] == [5000, None, None, None]
            peer.send_unsigned(mavlink2.MAVLink_timesync_message(7_250_000_000, probes[2].ts1))
            for _ in range(200):
                if v.recent_setpoints[3].processed_ms is not None:
                    break
                await asyncio.sleep(0.005)
            assert [s.processed_ms for s in v.recent_setpoints] == [5000, 7250, 7250, 7250]
            assert [(s.number, s.boot_ms) for s in v.recent_setpoints] == [(1, 1000), (2, 1100), (3, 1150),
                                                                           (4, 1200)]
        run_with_vehicle(peer, body)


def test_the_mission_downloads_on_the_event_loop_without_a_thread(monkeypatch: pytest.MonkeyPatch):
    """The download used to hop asyncio -> a worker thread -> the blocking client on a fake pymavlink connection
    (issue 18). The mission package's client now runs on the event loop itself: no thread is started, and the
    mission comes down whole (the UDP link is read by the loop, so nothing else starts one either)."""
    import threading

    from tests.daemonproc import square_mission_items

    def no_thread(self: threading.Thread) -> None:
        raise AssertionError(f"a thread was started for the mission download: {self.name}")

    items = square_mission_items(side_m=6.0)
    with AutopilotPeer(mission_items=items) as peer:
        async def body(v):
            monkeypatch.setattr(threading.Thread, "start", no_thread)
            mission = await v.download_mission(timeout_s=5.0)
            monkeypatch.undo()
            return mission
        mission = run_with_vehicle(peer, body)
    assert len(mission.items) == len(items) - 1 and mission.origin is not None
    assert len(peer.of_type("MISSION_REQUEST_INT")) == len(items)


def test_cancelling_a_mission_download_ends_it_at_once():
    """Cancelling the awaiting task (an abort, SIGTERM) ends the transfer where it waits: nothing more is sent,
    and the transfer's connection is no longer fed (a thread could not be cancelled and asked on until its own
    deadline)."""
    with AutopilotPeer(answers_mission=False) as peer:
        async def body(v):
            task = asyncio.ensure_future(v.download_mission(timeout_s=30.0, item_timeout_s=0.1, retries=50))
            for _ in range(200):
                if peer.of_type("MISSION_REQUEST_LIST"):
                    break
                await asyncio.sleep(0.005)
            else:
                raise AssertionError("the download never asked for the mission")
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            asked = len(peer.of_type("MISSION_REQUEST_LIST"))
            await asyncio.sleep(0.4)  # four item timeouts: a running transfer would have asked again
            assert len(peer.of_type("MISSION_REQUEST_LIST")) == asked and not v._mission_conns
        run_with_vehicle(peer, body)
