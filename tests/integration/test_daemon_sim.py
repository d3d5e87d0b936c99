"""End to end with real processes over loopback: sim-bridge + `supervisor run` + `mission upload` +
`supervisor fly`, with a UDP relay under the test's control between the daemon and the simulator."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from supervisor.flightlog import read_log
from supervisor.plot import summarize
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, start_flight
from tests.simproc import SimBridge, command_long, wait_for

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
LANGLEY = REPO / "mission" / "examples" / "langley.yaml"
SHIPPED_POLICY = REPO / "supervisor" / "policies" / "wind_5n_90.npz"
GUIDED, LOITER, BRAKE = 4, 5, 17


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def finished(d: DaemonProc, timeout_s: float) -> dict:
    return d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, timeout_s, "the flight to end")


def flight_summary(d: DaemonProc) -> dict:
    return summarize(read_log(d.flight_logs()[-1]))


def daemon_config(url: str, **flight) -> dict:
    # a calm deadline, so a busy CI machine does not fake a lost link; the blackout test uses 0.5 s
    return {"link": {"url": url}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S, **flight}}


@pytest.mark.parametrize("policy", ["none", "shipped"])
def test_square_in_wind_end_to_end(tmp_path, policy):
    if policy == "shipped" and not SHIPPED_POLICY.exists():
        pytest.skip(f"{SHIPPED_POLICY.name} not shipped yet (supervisor/policies/)")
    cfg = daemon_config("")
    args = ["--no-policy"] if policy == "none" else []
    if policy == "shipped":
        cfg["policy"] = {"path": str(SHIPPED_POLICY)}
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, wind="5@90", seed=1) as sim:
        cfg["link"]["url"] = sim.client_url(0)
        with DaemonProc(cfg, args=args, workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            st = finished(d, 60)
            assert st["last_outcome"] == "completed", st
            s = flight_summary(d)
            records = read_log(d.flight_logs()[-1])
    assert s["waypoints_reached"] == s["waypoints"] == 5  # take-off point + the four corners
    # one judge (supervisor.metrics): the daemon's end-of-flight summary gives the numbers `supervisor plot` (and
    # the demo) give for its log, to the log's 6 decimals
    daemon = next(r for r in records if r["kind"] == "end")["summary"]
    for key in ("path_deviation_mean_m", "path_deviation_p95_m", "path_deviation_max_m", "leg_line_xte_mean_m",
                "time_s", "waypoints_reached"):
        assert daemon[key] == pytest.approx(s[key], abs=2e-6), key
    assert daemon["path_deviation_samples"] == s["path_deviation_samples"] > 100
    # at 10x the setpoints are still 0.31 s apart on the autopilot's clock (f_RL), not on the wall clock
    sp = [r for r in records if r["kind"] == "setpoint"]
    gaps = [b["boot_s"] - a["boot_s"] for a, b in zip(sp, sp[1:], strict=False) if a["leg"] == b["leg"]]
    assert gaps and abs(sorted(gaps)[len(gaps) // 2] - 0.31) < 0.06, gaps
    # the PID-only baseline is a good ArduPilot (DESIGN.md section 3); a policy may trade some cross-track error
    # for its own reward, but must stay well inside its corridor
    assert s["path_deviation_mean_m"] < (0.5 if policy == "none" else 1.0), s
    assert s["path_deviation_max_m"] < 2.5, s
    assert st["mode"] == "GUIDED"  # the default end action holds there (LOITER would sink with the throttle low)


def test_langley_path_at_speedup(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=50.0, seed=2) as sim:
        # the daemon on TCP this time, sharing the simulator's TCP server with `mission upload`
        with DaemonProc(daemon_config(sim.client_url(1), leg_timeout_s=60.0), args=["--no-policy"],
                        workdir=tmp_path) as d:
            start_flight(sim, LANGLEY, d)
            st = finished(d, 90)
            assert st["last_outcome"] == "completed", st
            s = flight_summary(d)
    assert s["waypoints_reached"] == s["waypoints"] and s["legs"] > 60, s
    assert s["path_deviation_mean_m"] < 0.5, s


def test_pilot_override_from_a_second_client(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=3) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(daemon_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= 2, 30, "flying leg 2")
            gcs = sim.connect(1)
            gcs.mav.command_long_send(1, 1, 176, 0, 1, LOITER, 0, 0, 0, 0, 0)  # the pilot takes over
            st = d.wait_status(lambda s: s["state"] == "idle", 10, "the daemon to stand down")
            assert "pilot override: mode changed to LOITER" in st["last_error"], st
            seen = relay.first_to_daemon(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LOITER
                                         and m.get_srcComponent() == 1)
            assert seen is not None
            # two autopilot seconds of telemetry reach the daemon: six setpoints' worth of chances to fight back
            wait_for(lambda: relay.autopilot_s_to_daemon(seen) >= 2.0, 5, "2 s of telemetry after the override")
            after = relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=seen + 0.02)
            assert after == [], f"{len(after)} setpoints after the pilot's LOITER was seen"
            modes = [int(m.param2) for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176]
            assert modes[-1] == GUIDED and BRAKE not in modes  # only the initial GUIDED: never fights back
            assert d.status()["mode"] == "LOITER"
            # the GCS hands GUIDED back: the daemon stays off (ArduCopter's GUIDED starts by stopping) until
            # the operator says `fly` again
            back = time.monotonic()
            assert command_long(gcs, 176, [1, GUIDED]).result == 0
            st = d.wait_status(lambda s: s["mode"] == "GUIDED", 5, "GUIDED at the daemon")
            wait_for(lambda: relay.first_to_daemon(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == GUIDED,
                                                   after=back + 1.0), 5, "a HEARTBEAT a second into GUIDED")
            assert st["state"] == "idle" and st["flights"] == 1, st
            assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=seen + 0.02) == []
            assert [m for _, m in relay.sent_to_sim("COMMAND_LONG", after=seen + 0.02) if m.command != 511] == []


def test_link_blackout_stops_and_brakes_on_return(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=4.0, seed=4) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(daemon_config(relay.url_for_daemon, telemetry_timeout_s=0.5), args=["--no-policy"],
                           workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            d.wait_status(lambda s: s["state"] == "flying", 40, "flying")
            began = time.monotonic()
            ends = relay.blackout(5.0)
            st = d.wait_status(lambda s: s["state"] == "link_lost", 3, "link_lost")
            assert "no LOCAL_POSITION_NED for 0.50 s" in st["last_error"]
            st = d.wait_status(lambda s: s["state"] == "idle", 15, "stand down after the link returns")
            assert "asked for BRAKE" in st["last_error"], st
            wait_for(lambda: relay.autopilot_s_to_daemon(ends) >= 2.0, 5, "2 s of telemetry after the blackout")
            assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=ends) == []
            brakes = [t for t, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176 and m.param2 == BRAKE]
            assert len(brakes) == 1 and brakes[0] >= ends, brakes  # once, after the link is back, acknowledged:
            assert relay.first_to_daemon(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176
                                         and m.result == 0, after=brakes[0]) is not None
            assert d.status()["mode"] == "BRAKE"
            records = read_log(d.flight_logs()[-1])
    t0 = next(r for r in records if r["kind"] == "start")["monotonic_t0"]
    last_setpoint = max(r["t"] for r in records if r["kind"] == "setpoint") + t0
    assert last_setpoint - began <= 0.5 + 0.1, "commanded for longer than one telemetry deadline into the blackout"
    declared = next(r["t"] + t0 for r in records if r["kind"] == "event" and r.get("event") == "report"
                    and r["text"].startswith("link lost"))
    assert 0.3 <= declared - began <= 0.5 + 0.25, f"link loss declared {declared - began:.2f} s into the blackout"


def test_garbage_datagrams_mid_flight_are_survived(tmp_path):
    import random

    rng = random.Random(7)
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=5) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(daemon_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            d.wait_status(lambda s: s["state"] == "flying", 30, "flying")
            for i in range(200):
                n = rng.randint(1, 300)
                junk = bytes(rng.getrandbits(8) for _ in range(n))
                relay.inject_to_daemon((b"\xfd" if i % 3 == 0 else b"") + junk)
            st = finished(d, 60)
            assert st["last_outcome"] == "completed", st
            assert st["link"]["rx_bad"] > 0


def test_sigterm_mid_flight(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=5.0, seed=6) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay:
            d = DaemonProc(daemon_config(relay.url_for_daemon), args=["--no-policy"], workdir=tmp_path).start()
            try:
                start_flight(sim, SQUARE, d)
                d.wait_status(lambda s: s["state"] == "flying", 30, "flying")
            finally:
                code = d.stop(check=False)
            assert code == 0, d.log_tail()
            # the vehicle is left holding in GUIDED (no mode asked for), and the ground station is told so
            wait_for(lambda: relay.sent_to_sim("STATUSTEXT"), 3, "the daemon's STATUSTEXT through the relay")
            told = [(t, m.text) for t, m in relay.sent_to_sim("STATUSTEXT") if m.get_srcComponent() == 191]
            assert [text for _, text in told] == ["RL supervisor off (shutdown): GUIDED holds"], told
            # ... once commanding has stopped: no setpoint follows it
            assert relay.sent_to_sim("SET_POSITION_TARGET_LOCAL_NED", after=told[0][0]) == []
            assert [m.param2 for _, m in relay.sent_to_sim("COMMAND_LONG") if m.command == 176] == [GUIDED]
    d.wait_line("SIGTERM: stopping")
    assert read_log(d.flight_logs()[-1])[-1]["outcome"] == "shutdown"


def test_autopilot_restart_link_and_streams_come_back(tmp_path):
    from tests.simproc import free_port

    url = f"udpin:127.0.0.1:{free_port('udp')}"
    cfg = daemon_config("udpout:" + url.split(":", 1)[1])
    cfg["link"]["reconnect_after_s"] = 1.0
    with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
        with SimBridge(listen=[url], speedup=5.0, seed=7):
            d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 20, "telemetry")
        # the autopilot is gone (a reboot, a pulled cable): the link is reported down, then it comes back
        d.wait_status(lambda s: s["link_age_s"] is not None and s["link_age_s"] > 1.5, 10, "the link to age")
        with SimBridge(listen=[url], speedup=5.0, seed=8):
            # a fresh autopilot streams nothing until asked: fresh telemetry proves the rates were asked again
            # (the first position sample comes as soon as its own rate is set, before the other rates' ACKs)
            st = d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5
                               and s["link"]["streams_ok"], 20, "telemetry and every rate from the restarted autopilot")
            assert st["link"]["reconnects"] >= 1, st
            wait_for(lambda: sum("message rates set" in line for line in d.lines) >= 2, 10,
                     f"the rates asked again to be logged\n{d.log_tail()}")
