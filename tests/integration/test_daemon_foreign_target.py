"""Another controller takes the vehicle over without leaving GUIDED, end to end: a real `sim-bridge`, the
real `supervisor run`, a ground station on the simulator's TCP port and a loopback UDP relay.

A GCS's "fly to here" in GUIDED (DO_REPOSITION, a GUIDED MISSION_ITEM, its own SET_POSITION_TARGET) or a
second supervisor's setpoints keep the mode GUIDED, so no HEARTBEAT shows a takeover. The daemon used to
overwrite the pilot's target at its next setpoint, three times a second, and fly its leg on as if nothing
had happened; a second supervisor started with `fly` streamed its own legs beside the first.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from pathlib import Path

from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, mission_upload, start_flight
from tests.simproc import SimBridge, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
LANGLEY = REPO / "mission" / "examples" / "langley.yaml"
GUIDED = 4
MAV_FRAME_LOCAL_NED, TYPE_MASK_POSITION = 1, 0x0DF8


def _config(url: str) -> dict:
    return {"link": {"url": url}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}


def _wait_synced(relay: UdpRelay) -> None:
    """Until the autopilot's reported target has shown one of the daemon's latest setpoints (which is when the
    daemon starts telling its own target from someone else's)."""
    def shown() -> bool:
        return any(relay.first_to_daemon(
            lambda r, m=m: r.get_type() == "POSITION_TARGET_LOCAL_NED"
            and max(abs(r.x - m.x), abs(r.y - m.y), abs(r.z - m.z)) < 0.01, after=ts) is not None
            for ts, m in relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED")[-3:])

    wait_for(shown, 5, "the autopilot's target showing the daemon's setpoint")


def test_a_gcs_fly_to_in_guided_stops_commanding_and_is_left_alone(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=23) as sim:
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            gcs = sim.connect(1)
            _wait_synced(relay)
            sent = time.monotonic()

            def fly_to() -> float | None:
                # the pilot's own GUIDED target: 5 m south-west of home at 12 m, nowhere on the square. Sent
                # again until the autopilot has reported it: a setpoint of the daemon's that follows it within
                # one report (0.05 s) erases it unseen, as it would a single real click
                gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV_FRAME_LOCAL_NED, TYPE_MASK_POSITION,
                                                           -5.0, -5.0, -12.0, 0, 0, 0, 0, 0, 0, 0, 0)
                return relay.first_to_daemon(lambda m: m.get_type() == "POSITION_TARGET_LOCAL_NED"
                                             and abs(m.x + 5.0) < 0.01, after=sent)

            seen = wait_for(fly_to, 5, "the pilot's target reported to the daemon", poll_s=0.1)
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "the daemon to stand down")
            assert st["last_outcome"] == "override", st
            assert "the autopilot's GUIDED target (position [-5.0, -5.0, -12.0] m) is not the daemon's setpoint" \
                in st["last_error"], st
            assert "during leg " in st["last_error"] and "commanding stopped" in st["last_error"], st
            # two autopilot seconds later the pilot's target still stands: no setpoint of ours replaced it
            wait_for(lambda: relay.autopilot_s_to_daemon(seen) >= 2.0, 5, "2 s of telemetry after the fly-to")
            late = relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=seen + 0.3)
            assert late == [], f"{len(late)} setpoints over the pilot's fly-to"
            modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
            assert modes == [GUIDED], modes  # nothing asked of the autopilot: the pilot flies it now
            st = d.status()
            assert st["mode"] == "GUIDED", st
            last = [m for _, m in relay.to_daemon if m.get_type() == "POSITION_TARGET_LOCAL_NED"][-1]
            assert (last.x, last.y, last.z) == (-5.0, -5.0, -12.0), last


def test_a_second_supervisor_flying_the_same_vehicle_stands_one_of_them_down(tmp_path):
    """Two `supervisor run` with the same ids (sysid 1 / compid 191) on two links: ArduPilot's routing never
    copies a component's HEARTBEAT to a link where that id is heard, so neither sees the other. Each sees
    the GUIDED target turn into the other's: whichever sees it first stops, and they never fly together. When
    both decide on the same telemetry sample, one's setpoints can reach the autopilot just behind the other's
    every time (the first daemon's pass through the relay), so no report ever shows the earlier one's: that
    one stops as not followed ("another controller, or a link that drops them?"), the other flies on."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    # the long Langley path, and the second daemon up before the first flies: on a loaded machine the first
    # flew the whole square (19 autopilot seconds, 2 s at 10x) while the second was still starting or in
    # its preflight, and there was nothing left to stand down from
    with SimBridge(listen=["udpin", "tcp", "tcp"], speedup=10.0, seed=24) as sim:
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path / "a") as first:
            with DaemonProc(_config(sim.client_url(2)), args=["--no-policy"], workdir=tmp_path / "b") as second:
                second.wait_status(lambda s: s["position_age_s"] is not None, 20, "telemetry at the second daemon")
                # until the first flies Langley's second level leg (status legs count from 1), well past the first
                # waypoint, where the second's plan starts: started during the climb or at the waypoint, the
                # second's first target was the first's own, and two daemons commanding the same target cannot
                # tell each other apart (nor do they disagree): they flew the same plan to the end
                start_flight(sim, LANGLEY, first, until_leg=4)
                _wait_synced(relay)
                assert second.control("fly")["ok"]

                def stood_down() -> list[dict]:
                    return [st for st in (first.status(), second.status()) if st["state"] == "idle"
                            and st["last_outcome"] in ("override", "not_followed")]

                down = wait_for(stood_down, 30, "one of the two daemons to stand down")
                assert all("is not the daemon's setpoint" in st["last_error"] and "a second supervisor?"
                           in st["last_error"] if st["last_outcome"] == "override" else
                           "never showed the daemon's setpoints" in st["last_error"] and "another controller"
                           in st["last_error"] for st in down), down
                # from now on, two autopilot seconds: at most one of them streams setpoints
                settle = time.monotonic() + 0.5  # both may stand down, on the same report: let that happen
                wait_for(lambda: time.monotonic() >= settle, 2, "half a second")
                before = (first.status()["setpoints_sent"], second.status()["setpoints_sent"])
                now = time.monotonic()
                wait_for(lambda: relay.autopilot_s_to_daemon(now) >= 2.0, 5, "2 s of telemetry")
                after = (first.status()["setpoints_sent"], second.status()["setpoints_sent"])
                streaming = [a > b for a, b in zip(after, before, strict=True)]
                assert sum(streaming) <= 1, (before, after)


class SetpointEatingRelay(UdpRelay):
    """A relay that, once ``eat`` is set, passes everything but the daemon's SET_POSITION_TARGET_LOCAL_NED
    (a link or router that drops them, a wrong target id: the autopilot never takes the setpoints)."""

    eat = False

    def _rewrite(self, data, msgs, from_daemon):  # noqa: ANN001 - as UdpRelay._rewrite
        if from_daemon and self.eat and any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in msgs):
            return b""
        return data


def test_setpoints_the_autopilot_never_takes_stop_the_flight_and_the_ground_station_is_told(tmp_path):
    """The daemon used to stream setpoints nobody took for `flight.leg_timeout_s` (120 s), reporting `flying`."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=25) as sim:
        with SetpointEatingRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            res = mission_upload(SQUARE, sim.client_url(1))
            assert res.returncode == 0, res.stderr
            d.wait_status(lambda s: s["position_age_s"] is not None, 20, "telemetry at the daemon")
            relay.eat = True  # the take-off is commanded, no setpoint reaches the autopilot
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 40, "the flight to stop")
            assert st["last_outcome"] == "not_followed", st
            # (a GUIDED take-off reports zeros as its target, as ArduCopter does)
            m = re.search(r"the autopilot's GUIDED target \(position \[0\.0, 0\.0, 0\.0\] m\) never showed the "
                          r"daemon's setpoints \((\d+) sent over (\d+\.\d) s\) during leg ", st["last_error"])
            assert m, st
            # 1.5 autopilot seconds of setpoints at f_RL (0.31 s), give or take one
            assert 5 <= int(m[1]) <= 7 and 1.5 <= float(m[2]) < 2.2 and int(m[1]) == st["setpoints_sent"], st
            told = wait_for(lambda: [m.text for _, m in relay.sent_to_sim("STATUSTEXT")], 3, "the STATUSTEXT")
            assert told == ["RL supervisor off (not_followed): GUIDED holds"], told


def test_setpoints_that_stop_reaching_the_autopilot_mid_flight_stop_the_flight(tmp_path):
    """Setpoints lost from leg 2 on (a half-broken link: telemetry in, nothing out): the autopilot holds the last
    target it took, reports it, and the daemon used to stream into the void until the leg timed out."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=27) as sim:
        with SetpointEatingRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d, until_leg=2)
            relay.eat = True
            st = d.wait_status(lambda s: s["state"] == "idle", 30, "the flight to stop")
            assert st["last_outcome"] == "not_followed", st
            m = re.search(r"is still the daemon's setpoint of (\d+) setpoints ago during leg \d/5: it has not taken "
                          r"the newer ones for (\d+\.\d) s", st["last_error"])
            assert m and 5 <= int(m[1]) <= 7 and 1.5 <= float(m[2]) < 2.2, st
            told = wait_for(lambda: [m.text for _, m in relay.sent_to_sim("STATUSTEXT")], 3, "the STATUSTEXT")
            assert told == ["RL supervisor off (not_followed): GUIDED holds"], told


def test_a_gcs_fly_to_during_a_lost_link_is_left_alone_when_the_link_returns(tmp_path):
    """The companion's link drops; the pilot, on their own radio, sends the hovering vehicle elsewhere in
    GUIDED. The daemon used to ask for BRAKE when its link came back (the mode was still GUIDED, armed),
    stopping the pilot's fly-to halfway."""
    with SimBridge(listen=["udpin", "tcp"], speedup=4.0, seed=30) as sim:
        cfg = _config("")
        cfg["flight"]["telemetry_timeout_s"] = 0.5
        with UdpRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            cfg["link"]["url"] = relay.url_for_daemon
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d, until_leg=2)
                gcs = sim.connect(1)  # the pilot's ground station, on its own link
                _wait_synced(relay)
                ends = relay.blackout(4.0)
                d.wait_status(lambda s: s["state"] == "link_lost", 3, "link_lost")
                gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV_FRAME_LOCAL_NED, TYPE_MASK_POSITION,
                                                           -5.0, -5.0, -12.0, 0, 0, 0, 0, 0, 0, 0, 0)
                assert time.monotonic() < ends - 0.5, "the fly-to must come during the loss: the machine is too slow"
                st = d.wait_status(lambda s: s["state"] == "idle", 15, "the daemon to stand down")
                assert st["last_outcome"] == "link_lost", st
                assert ("the autopilot's GUIDED target (position [-5.0, -5.0, -12.0] m) is not the daemon's: "
                        "another controller flies the vehicle; left alone") in " ".join(st["events"]), st
                assert "another controller's GUIDED target: left alone" in st["last_error"], st
                wait_for(lambda: relay.autopilot_s_to_daemon(ends) >= 2.0, 5, "2 s of telemetry after the blackout")
                modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
                assert modes == [GUIDED], modes  # no BRAKE over the pilot's fly-to
                assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=ends) == []
                last = [m for _, m in relay.to_daemon if m.get_type() == "POSITION_TARGET_LOCAL_NED"][-1]
                assert (last.x, last.y, last.z) == (-5.0, -5.0, -12.0), last


class LateTelemetryRelay(UdpRelay):
    """Hands the simulator's messages of ``kinds`` (None: all) to the daemon ``delay_s`` late, everything
    else at once: a busy router or radio link queueing telemetry, or a daemon that reads it late."""

    def __init__(self, upstream_port: int, delay_s: float, kinds: set[str] | None = None) -> None:
        super().__init__(upstream_port)
        self.delay_s, self.kinds = delay_s, kinds
        self._late: collections.deque[tuple[float, bytes, tuple[str, int]]] = collections.deque()
        self._late_ready = threading.Condition()
        self._threads.append(threading.Thread(target=self._send_late, daemon=True))

    def _rewrite(self, data, msgs, from_daemon):  # noqa: ANN001 - as UdpRelay._rewrite
        if from_daemon or self.daemon_addr is None:
            return data
        def is_late(m: object) -> bool:
            return self.kinds is None or m.get_type() in self.kinds

        late = [m for m in msgs if is_late(m)]
        if late:
            with self._late_ready:
                self._late.append((time.monotonic() + self.delay_s, b"".join(bytes(m.get_msgbuf()) for m in late),
                                   self.daemon_addr))
                self._late_ready.notify()
        return b"".join(bytes(m.get_msgbuf()) for m in msgs if not is_late(m))

    def _send_late(self) -> None:  # one thread, first in first out: the delay is the same for all
        while not self._stop.is_set():
            with self._late_ready:
                if not self._late:
                    self._late_ready.wait(0.05)
                    continue
                due, data, addr = self._late[0]
                if due > time.monotonic():
                    self._late_ready.wait(due - time.monotonic())
                    continue
                self._late.popleft()
            try:
                self.down.sendto(data, addr)
            except OSError:
                return  # the relay closed meanwhile


def test_target_reports_that_lag_many_fast_setpoints_are_no_reason_to_stop(tmp_path):
    """One setpoint per 50 Hz sample (steps_u 1) and the autopilot's target reports 0.15 s late: the report
    shows a setpoint a dozen setpoints old, and that is still the autopilot following. Judged by setpoint
    count (5) and a memory of 16 setpoints, the daemon stopped such a flight as not followed."""
    with SimBridge(listen=["udpin", "tcp"], speedup=2.0, seed=31) as sim:
        with LateTelemetryRelay(int(sim.client_url(0).rsplit(":", 1)[1]), 0.15,
                                {"POSITION_TARGET_LOCAL_NED"}) as relay:
            cfg = _config(relay.url_for_daemon)
            cfg["link"]["telemetry_rate_hz"] = 50.0
            cfg["policy"] = {"steps_u": 1}
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 90, "the flight to end")
                assert st["last_outcome"] == "completed", st
                assert st["setpoints_sent"] > 300, st


def test_telemetry_read_late_at_a_speedup_is_no_reason_to_stop(tmp_path):
    """All telemetry reaches the daemon 0.2 s late at 10x: 2 autopilot seconds behind, so a setpoint sent
    0.15 s ago is not in any report the daemon has read. Judged from the setpoint's sending by the autopilot
    time the daemon knew then, the check stopped good flights as not followed (a loaded machine at 50x did);
    the autopilot's TIMESYNC answer behind each setpoint says when the autopilot had it."""
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=33) as sim:
        with LateTelemetryRelay(int(sim.client_url(0).rsplit(":", 1)[1]), 0.2) as relay, \
                DaemonProc(_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 60, "the flight to end")
            assert st["last_outcome"] == "completed", st
            # a TIMESYNC request behind each setpoint but those sent within PROBE_PERIOD_MS of autopilot time
            # after the one before, whose probe's answer bounds them too: at most a leg's first setpoint (sent at
            # once, whatever the last leg's phase) and the end's hold. Which ones depends on how the late samples
            # fall, so a loaded machine skips others than an idle one
            requests = len([m for _, m in relay.sent_to_sim("TIMESYNC") if m.tc1 == 0])
            assert requests >= st["setpoints_sent"] - st["legs"], (requests, st)

            def answers() -> int:
                return relay.count_to_daemon(lambda m: m.get_type() == "TIMESYNC" and m.tc1 != 0)

            # the last setpoints' answers may still be on their way when the flight's end is read (a loaded
            # machine): wait for them, with a deadline
            try:
                wait_for(lambda: answers() >= requests, 5, "the autopilot's answer to each TIMESYNC request")
            except TimeoutError:  # wait_for's: say how many answers came for how many requests
                raise AssertionError(f"{answers()} TIMESYNC answers for {requests} requests: {st}") from None


def test_with_guid_options_wpnav_the_target_check_is_off_and_the_mission_flown(tmp_path):
    """GUID_OPTIONS bit 6 (WPNavUsedForPosControl): ArduCopter flies GUIDED position targets with WPNav and its
    POSITION_TARGET_LOCAL_NED never shows them. The target check took that for setpoints not followed and
    stopped the flight 1.5 s into its first leg."""
    parm = tmp_path / "wpnav.parm"
    parm.write_text("GUID_OPTIONS,64\n")
    with SimBridge("--params", str(parm), listen=["udpin", "tcp"], speedup=10.0, seed=32) as sim:
        with DaemonProc(_config(sim.client_url(0)), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 60, "the flight to end")
            assert st["last_outcome"] == "completed", st
            d.wait_line("preflight: GUID_OPTIONS 64 has bit 6 (WPNav for position control), so the autopilot "
                        "does not report the setpoints as its target: the GUIDED target check")
