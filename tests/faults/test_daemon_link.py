"""The real `supervisor run` process against the scripted autopilot peer (tests/unit/supervisor_peer.py) under
attacks on its MAVLink link (issue 17, defects 1 and 4): a forged signed frame, a STATUSTEXT injected from
another port, a flood of 1-byte datagrams at a udpin link. The rules are in supervisor/link/__init__.py's docstring."""

from __future__ import annotations

import socket
import threading
import time

from supervisor.link import mavlink2
from tests.daemonproc import DaemonProc, square_mission_items
from tests.simproc import wait_for
from tests.unit.supervisor_peer import AutopilotPeer

KEY = bytes(range(100, 132))
LINK_ID = 7  # the autopilot's signing link id, which the forger copies
FLIGHT = {"telemetry_timeout_s": 1.0, "preflight_timeout_s": 8.0}


def _config(peer: AutopilotPeer, **link: object) -> dict:
    return {"link": {"url": peer.url_for_daemon, **link}, "flight": dict(FLIGHT)}


def _fly(d: DaemonProc) -> None:
    d.wait_status(lambda s: s["position_age_s"] is not None, 10, "telemetry at the daemon")
    reply = d.control("fly")
    assert reply["ok"], reply
    d.wait_status(lambda s: s["state"] == "flying", 10, "flying")


def _setpoints_after(peer: AutopilotPeer, t: float) -> int:
    return sum(1 for r in peer.of_type("SET_POSITION_TARGET_LOCAL_NED") if r.wall > t)


def _heartbeats_sent_after(peer: AutopilotPeer, t: float) -> int:
    return sum(1 for wall, _mode in list(peer.heartbeats_sent) if wall > t)


def _forged_heartbeat() -> bytes:
    """A HEARTBEAT with the autopilot's ids and signing link id, a wrong key and a timestamp near 2^48."""
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.signing.secret_key = bytes(32)
    enc.signing.link_id = LINK_ID
    enc.signing.sign_outgoing = True
    enc.signing.timestamp = (1 << 48) - 16
    return mavlink2.MAVLink_heartbeat_message(2, 3, 0x51, 5, 4, 3).pack(enc)


def test_a_forged_signed_frame_does_not_blind_the_signed_link(tmp_path):
    """It used to: pymavlink stored the forged timestamp before checking the signature, every genuine frame
    after it was 'old', the link was lost within a second and never came back until a restart."""
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o600)
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), signing_key=KEY,
                       signing_link_id=LINK_ID) as peer:
        with DaemonProc(_config(peer, signing_key_file=str(key)), args=["--no-policy"], workdir=tmp_path) as d:
            _fly(d)
            peer.send_garbage(_forged_heartbeat())  # from the autopilot's own address
            forged = time.monotonic()
            d.wait_status(lambda s: s["link"]["rx_rejected_unsigned"] >= 1, 3, "the forged frame refused")
            # two more autopilot HEARTBEATs (the link's deadline is 1 s) and setpoints all along
            wait_for(lambda: _heartbeats_sent_after(peer, forged) >= 2 and _setpoints_after(peer, forged) >= 5,
                     10, "heartbeats and setpoints after the forged frame")
            st = d.status()
            assert st["state"] == "flying" and st["mode"] == "GUIDED", st
            assert st["link_age_s"] is not None and st["link_age_s"] < 2.0, st
            assert st["link"]["rx_rejected_unsigned"] == 1, st["link"]  # the genuine frames all taken
            assert not d.has_line("link lost"), d.log_tail()
            reply = d.control("abort")
            assert reply["ok"] and "when the link returns" not in reply["message"], reply
        assert peer.bad_packets == 0  # and everything the daemon sent was signed


def test_a_statustext_injected_from_another_port_is_not_the_autopilots(tmp_path):
    with AutopilotPeer() as peer, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
        intruder.bind(("127.0.0.1", 0))
        with DaemonProc(_config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["link_age_s"] is not None, 10, "the autopilot's heartbeat")
            daemon_addr = peer.peer
            assert daemon_addr is not None
            fake = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            intruder.sendto(mavlink2.MAVLink_statustext_message(2, b"injected: EKF failure").pack(fake), daemon_addr)
            peer.mav.statustext_send(6, b"genuine: hello")
            wait_for(lambda: d.has_line("autopilot: genuine: hello"), 5, "the autopilot's STATUSTEXT logged")
            # the injected one was sent first: had the daemon taken it, it would be in the log by now
            assert not d.has_line("autopilot: injected"), d.log_tail()
            assert d.status()["link"]["peer"] == f"127.0.0.1:{peer.port}"


def test_a_one_byte_flood_at_a_udpin_link_diverts_no_setpoint(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        daemon_port = probe.getsockname()[1]
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0), daemon_port=daemon_port) as peer, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flooder:
        flooder.bind(("127.0.0.1", 0))
        flooder.settimeout(0.01)
        with DaemonProc(_config(peer), args=["--no-policy"], workdir=tmp_path) as d:
            _fly(d)
            d.wait_line(f"autopilot pinned at 127.0.0.1:{peer.port}")
            started = time.monotonic()
            stop = threading.Event()
            diverted: list[bytes] = []

            def flood() -> None:
                deadline = time.monotonic() + 10.0  # bounded, whatever the test does
                while not stop.is_set() and time.monotonic() < deadline:
                    flooder.sendto(b"\x00", ("127.0.0.1", daemon_port))
                    try:
                        diverted.append(flooder.recvfrom(65535)[0])  # what the daemon sent us instead
                    except TimeoutError:
                        pass

            thread = threading.Thread(target=flood, daemon=True)
            thread.start()
            try:
                # the flood goes on over several setpoints and one of our HEARTBEATs to the autopilot
                wait_for(lambda: _setpoints_after(peer, started) >= 6
                         and any(r.wall > started for r in peer.of_type("HEARTBEAT")), 8,
                         "setpoints and a heartbeat at the autopilot during the flood")
            finally:
                stop.set()
                thread.join(2.0)
            assert diverted == [], f"{len(diverted)} datagrams went to the flooder"
            st = d.status()
            assert st["state"] == "flying", st
            assert st["link"]["rx_foreign"] > 0 and st["link"]["peer"] == f"127.0.0.1:{peer.port}", st["link"]
            d.control("abort")
