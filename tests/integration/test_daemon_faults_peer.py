"""The real `supervisor run` process against the scripted autopilot peer (tests/unit/supervisor_peer.py) for
autopilot answers the simulator does not give: SET_MESSAGE_INTERVAL refused per message, no HOME_POSITION."""

from __future__ import annotations

import time

import numpy as np

from supervisor.flight.machine import ORPHAN_TEXT
from supervisor.flightlog import read_log
from tests.daemonproc import DaemonProc, square_mission_items
from tests.simproc import wait_for
from tests.unit.supervisor_peer import BRAKE, LAND, LOITER, AutopilotPeer

LOCAL_POSITION_NED, EXTENDED_SYS_STATE, HOME_POSITION = 32, 245, 242
DENIED = 2


def _config(peer: AutopilotPeer, **flight: object) -> dict:
    return {"link": {"url": peer.url_for_daemon},
            "flight": {"telemetry_timeout_s": 1.0, "preflight_timeout_s": 4.0, **flight}}


def _interval_requests(peer: AutopilotPeer, msg_id: int) -> list[float]:
    return [r.wall for r in peer.of_type("COMMAND_LONG") if r.msg.command == 511 and int(r.msg.param1) == msg_id]


def test_refused_message_rates_are_named_once_the_rest_still_asked_and_home_reread_after_arming(tmp_path):
    """EXTENDED_SYS_STATE and HOME_POSITION streams refused: the daemon used to stop at the first refusal
    (HOME_POSITION never asked), resend all four every 2 s with an unnamed warning each time, and plan the
    legs in the home from before arming, which ArduPilot had replaced."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=6.0), armed=False, mode=LOITER,
                       position_ned_m=np.zeros(3), speed_mps=8.0, home_ned_after_arming_m=(0.5, -0.5, 0.0),
                       interval_results={EXTENDED_SYS_STATE: DENIED, HOME_POSITION: DENIED}) as peer:
        with DaemonProc(_config(peer, takeoff=True), args=["--no-policy"], workdir=tmp_path) as d:
            st = d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            first = time.monotonic()
            reply = d.control("fly")
            assert reply["ok"], reply
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 30, "flight end")
            assert st["last_outcome"] == "completed", st
            watched_s = time.monotonic() - first
            refused = st["link"]["streams_refused"]
            assert set(refused) == {"EXTENDED_SYS_STATE", "HOME_POSITION"} and "DENIED" in refused["HOME_POSITION"]
            assert not st["link"]["streams_ok"]
            records = read_log(d.flight_logs()[0])
        warnings = [line for line in d.lines if "message rate refused" in line]
        assert len(warnings) == 2, warnings  # once per message, not at every retry
        assert any("EXTENDED_SYS_STATE at 2 Hz" in w and "DENIED" in w for w in warnings), warnings
        # accepted rates are asked once; refused ones again only every 10 s
        assert len(_interval_requests(peer, LOCAL_POSITION_NED)) == 1
        assert 1 <= len(_interval_requests(peer, HOME_POSITION)) <= 2 + watched_s / 10
    start = next(r for r in records if r["kind"] == "start")
    assert np.allclose(start["home_ned_m"], [0.5, -0.5, 0.0]), start["home_ned_m"]  # the home set at arming


def test_a_refused_position_stream_is_named_in_the_preflight_refusal(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=6.0),
                       interval_results={LOCAL_POSITION_NED: DENIED}) as peer:
        with DaemonProc(_config(peer, preflight_timeout_s=2.0), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link_age_s"] is not None, 10, "the link")
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "preflight refusal")
        assert "preflight: position estimate (LOCAL_POSITION_NED and ATTITUDE) not available" in st["last_error"]
        assert "LOCAL_POSITION_NED at 20 Hz: SET_MESSAGE_INTERVAL refused: DENIED" in st["last_error"], st
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_an_autopilot_without_home_is_refused_at_preflight_saying_why(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=6.0), sends_home=False) as peer:
        with DaemonProc(_config(peer, preflight_timeout_s=2.0), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "preflight refusal")
        assert "HOME_POSITION (the autopilot sets home once it has a position fix) not available" in st["last_error"]
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED") and not peer.of_type("MISSION_REQUEST_LIST")


def _mode_requests(peer: AutopilotPeer, after: float = 0.0) -> list[int]:
    return [int(r.msg.param2) for r in peer.of_type("COMMAND_LONG") if r.msg.command == 176 and r.wall > after]


def test_abort_or_land_during_a_lost_link_is_asked_for_once_the_link_returns(tmp_path):
    """`supervisor abort` (or `land`) while the link is down: the daemon used to cancel the wait for the link
    (losing the BRAKE its return brings), send its own request into the dead link four times, and report
    the vehicle "in GUIDED" from a HEARTBEAT seconds old; when the link came back nothing was asked for."""
    from tests.daemonproc import run_cli

    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        cfg = _config(peer, on_link_return="loiter")
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            for n, (cli, expected, name) in enumerate((("abort", BRAKE, "BRAKE"), ("land", LAND, "LAND")), start=1):
                d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 10,
                              "telemetry")
                assert d.control("fly")["ok"]
                d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
                peer.blackout(3.0)
                ends = peer.blackout_until
                d.wait_status(lambda s: s["state"] == "link_lost", 3, "link_lost")
                res = run_cli(cli, "--socket", d.socket)
                assert res.returncode == 0, res.stderr
                assert f"{name} will be asked for when the link returns" in res.stdout, res.stdout
                assert "vehicle last seen in GUIDED" in res.stdout, res.stdout
                st = d.wait_status(lambda s, n=n: s["state"] == "idle" and s["flights"] == n, 10, "idle after return")
                assert f"link back, asked for {name}" in st["last_error"], st
                assert _mode_requests(peer, after=ends - 3.0) == [expected], _mode_requests(peer)
                assert peer.mode == expected


def test_fly_right_after_an_abort_asks_for_guided_though_the_last_heartbeat_said_guided(tmp_path):
    """ArduPilot's HEARTBEAT comes at 1 Hz: just after the abort's BRAKE was accepted the daemon's last
    HEARTBEAT still says GUIDED. A `fly` then used to skip the GUIDED request and stream targets into BRAKE,
    then call its own BRAKE a pilot override."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), heartbeat_period_s=2.5) as peer:
        cfg = _config(peer)
        cfg["link"]["heartbeat_timeout_s"] = 6.0
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            assert d.control("fly")["ok"]
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            # just after a HEARTBEAT, so that the next one comes long after the abort
            beats = len(peer.heartbeats_sent)
            wait_for(lambda: len(peer.heartbeats_sent) > beats, 5, "a HEARTBEAT")
            reply = d.control("abort")
            assert reply["ok"] and "BRAKE accepted" in reply["message"], reply
            aborted = time.monotonic()
            assert d.status()["mode"] == "GUIDED"  # the HEARTBEAT showing BRAKE has not come yet
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "flying" and s["flights"] == 2, 10, "flying again")
            assert _mode_requests(peer, after=aborted) == [4], _mode_requests(peer)  # GUIDED
            beats = len(peer.heartbeats_sent)
            wait_for(lambda: len(peer.heartbeats_sent) >= beats + 2, 8, "two more HEARTBEATs")
            st = d.status()  # HEARTBEATs showing what the vehicle does now: still flying, no override
            assert st["state"] == "flying" and st["mode"] == "GUIDED" and not st["last_error"], st


def _flight_statustexts(peer: AutopilotPeer) -> list:
    return [r for r in peer.of_type("STATUSTEXT") if r.msg.text != ORPHAN_TEXT]


def test_a_flight_that_stops_and_leaves_guided_holding_tells_the_ground_station(tmp_path):
    """A leg that times out leaves the vehicle armed in GUIDED on its last target: the ground station hears
    it from the companion (STATUSTEXT). An operator's abort, which asks for BRAKE itself, is not announced."""
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), speed_mps=2.0) as peer:
        with DaemonProc(_config(peer, leg_timeout_s=1.0), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 10, "the leg timeout")
            assert "not reached within 1 s" in st["last_error"] and st["last_outcome"] == "leg_timeout", st
            # (the peer starts armed in GUIDED, which the daemon reports at start as a vehicle it does not command)
            told = wait_for(lambda: _flight_statustexts(peer), 3, "a STATUSTEXT from the daemon")
            # the outcome in words the pilot can read, not the daemon's exception class ("FlightStop")
            assert [r.msg.text for r in told] == ["RL supervisor off (leg_timeout): GUIDED holds"]
            assert told[0].msg.get_srcComponent() == 191 and told[0].msg.severity == 4
            assert d.control("fly")["ok"]
            d.wait_status(lambda s: s["state"] == "flying" and s["flights"] == 2, 10, "flying again")
            assert d.control("abort")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle", 5, "idle")
        assert len(_flight_statustexts(peer)) == 1


def test_a_second_daemon_on_the_same_control_socket_is_refused_and_the_first_keeps_flying(tmp_path):
    for sub in ("one", "two"):
        (tmp_path / sub).mkdir()
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        with DaemonProc(_config(peer), args=["--no-policy"], workdir=tmp_path / "one") as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            assert d.control("fly")["ok"]
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            second = DaemonProc({"link": {"url": peer.url_for_daemon}, "control": {"socket": d.socket}},
                                args=["--no-policy"], workdir=tmp_path / "two")
            second.start()  # returns when its output ends (it never gets ready)
            assert second.proc is not None and second.proc.wait(10) == 2
            refusal = [line for line in second.lines if line.startswith("supervisor: ")]
            assert refusal == [f"supervisor: control socket {d.socket}: another supervisor is already listening "
                               "there"], second.lines
            assert not second.has_line("supervisor ready")
            st = d.status()  # the first still owns the socket, and flies
            assert st["state"] == "flying" and st["flights"] == 1, st


def test_a_policy_file_replaced_on_disk_is_reported_and_the_loaded_one_flown(tmp_path):
    from tests.integration.test_daemon_peer import make_policy

    path = make_policy(tmp_path / "p.npz", seed=1)
    with AutopilotPeer(mission_items=square_mission_items(side_m=4.0), speed_mps=6.0) as peer:
        with DaemonProc({**_config(peer), "policy": {"path": str(path)}}, workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            loaded = __import__("hashlib").sha256(path.read_bytes()).hexdigest()
            make_policy(path, seed=2)  # replaced (atomically, by rename) while the daemon runs
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 30, "flight end")
            assert st["last_outcome"] == "completed", st
            d.wait_line(f"policy file {path} changed on disk since the daemon started")
            path.unlink()  # and gone: still flown from memory, still said
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 2, 30, "flight end")
            assert st["last_outcome"] == "completed", st
            d.wait_line("(now unreadable (No such file or directory), loaded")
            records = read_log(d.flight_logs()[0])
    start = next(r for r in records if r["kind"] == "start")
    assert start["policy"]["sha256"] == loaded  # the log names what flew, not what is on disk


class _RebootsOnGuided(AutopilotPeer):
    """Reboots (clock back to 0, no home yet) the moment the daemon asks for GUIDED to start its legs, and tells
    the daemon so with one position report before it answers the mode change."""

    def _handle(self, m: object) -> None:
        if m.get_type() == "COMMAND_LONG" and int(m.command) == 176 and int(m.param2) == 4:
            self._t0 = time.monotonic()
            self.sends_home = False
            self._send_stream(LOCAL_POSITION_NED, np.zeros(3))
        super()._handle(m)


def test_a_reboot_between_preflight_and_the_legs_stops_the_flight_with_the_reason(tmp_path):
    """A reboot voids the old boot's home; the legs must not be planned without one (it raised TypeError from
    Origin(*None) and the flight ended as an internal error)."""
    with _RebootsOnGuided(mission_items=square_mission_items(side_m=6.0)) as peer:
        with DaemonProc(_config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry")
            wait_for(lambda: peer.boot_ms() > 4000, 10, "an autopilot up for 4 s")  # so its clock can go back
            assert d.control("fly")["ok"]
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 20, "flight end")
            assert "home is unknown: the autopilot rebooted" in st["last_error"], st
            assert st["last_outcome"] != "internal_error", st
        assert not peer.of_type("SET_POSITION_TARGET_LOCAL_NED")


def test_streams_ok_is_false_while_the_rates_are_asked_again_after_the_autopilot_returns(tmp_path):
    """An autopilot back after a silence (a reboot, a radio out of range) is asked for every rate again;
    until it has answered, `status` said `streams_ok` from the last time. Here it never answers the new
    requests, while its telemetry streams on at the old rates."""
    with AutopilotPeer(mission_items=square_mission_items()) as peer:
        with DaemonProc(_config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link"]["streams_ok"], 10, "every rate set")
            asked_before = len(peer.of_type("COMMAND_LONG"))
            peer.command_results[511] = None  # SET_MESSAGE_INTERVAL: no COMMAND_ACK from now on
            peer.blackout(3.0)
            d.wait_status(lambda s: s["link_age_s"] is not None and s["link_age_s"] > 1.5, 5, "the link to age")
            wait_for(lambda: [r for r in peer.of_type("COMMAND_LONG")[asked_before:] if r.msg.command == 511], 10,
                     "the rates asked again")
            st = d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 5,
                               "telemetry again")
            assert not st["link"]["streams_ok"], st
