"""MAVLink 2 signing end to end (issue 17 #2): a signed daemon flies a signed sim-bridge; an unsigned third
client cannot arm, change the mode or move the vehicle; forged frames change nothing.

Real processes over loopback: sim-bridge ``--signing-key``, ``supervisor run`` with ``link.signing_key_file``.
The mission goes up over a signed pymavlink connection (``mission upload`` has no signing option yet).
"""

from __future__ import annotations

import socket
import time

from mission.signing import timestamp_now
from mission.transfer import MissionClient
from supervisor.link import mavlink2
from tests.daemonproc import DaemonProc, UdpRelay, run_cli, square_mission_items
from tests.simproc import SimBridge, command_long, recv_match_deadline, wait_for

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(32)
CMAC = (-35.363262, 149.165237, 584.0)  # sim-bridge's default home
GUIDED, LAND, BRAKE = 4, 9, 17
MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM = 176, 400
FORCE_DISARM, FORCE_ARM = 21196, 2989
ARMED_FLAG = 0x80
DAEMON_SYSID, DAEMON_COMPID = 1, 191  # the daemon's defaults (supervisor/config.py, link.py)


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _key_file(tmp_path, key: bytes = KEY):
    path = tmp_path / "signing.key"
    path.write_bytes(key)
    path.chmod(0o600)
    return path


def _daemon_config(url: str, key_path) -> dict:
    return {"link": {"url": url, "signing_key_file": str(key_path)},
            "flight": {"takeoff": True, "telemetry_timeout_s": 1.0}}


def _upload_and_fly(sim: SimBridge, d: DaemonProc, side_m: float = 6.0):
    """Upload a square over a signed connection to endpoint 1 and start the flight; returns that connection."""
    gcs = sim.connect(1, signing_key=KEY)
    MissionClient(gcs, target_system=1).upload_items(square_mission_items(side_m=side_m, home=CMAC))
    d.wait_status(lambda s: s["position_age_s"] is not None, 20, "telemetry at the daemon")
    res = run_cli("fly", "--socket", d.socket, "--no-wait")
    assert res.returncode == 0, res.stderr + res.stdout
    return gcs


def _heartbeat(conn):
    """The vehicle's next HEARTBEAT from now on (what is queued from before is read past)."""
    for _ in range(100_000):  # bounded: the queue is finite
        if conn.recv_match(blocking=False) is None:
            break
    return recv_match_deadline(conn, "HEARTBEAT", 5, condition=lambda m: m.get_srcComponent() == 1)


def _refused_in_log(sim: SimBridge) -> int:
    """The highest 'N refused so far' count sim-bridge logged (first and every 100th refusal are logged)."""
    counts = [int(line.rsplit(";", 1)[1].split()[0]) for line in sim.log_text().splitlines()
              if "without a valid signature" in line and "refused so far" in line]
    return max(counts, default=0)


def _hostile_commands(conn) -> None:
    """Everything a hijacker would try: disarm, LAND, BRAKE, a SET_MODE, a far setpoint, a cleared mission."""
    conn.mav.command_long_send(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0)
    conn.mav.command_long_send(1, 1, MAV_CMD_DO_SET_MODE, 0, 1, LAND, 0, 0, 0, 0, 0)
    conn.mav.command_long_send(1, 1, MAV_CMD_DO_SET_MODE, 0, 1, BRAKE, 0, 0, 0, 0, 0)
    conn.mav.set_mode_send(1, 1, LAND)
    conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x0DF8, 500.0, 500.0, -50.0, 0, 0, 0, 0, 0, 0, 0, 0)
    conn.mav.mission_clear_all_send(1, 1)


def test_an_unsigned_client_cannot_arm_or_change_the_mode_and_gets_no_ack():
    with SimBridge(listen=["tcp"], speedup=10.0, seed=1, signing_key=KEY) as sim:
        signed = sim.connect(0, signing_key=KEY)
        wait_for(lambda: "arming allowed" in sim.log_text(), 30, "the position estimate")
        assert command_long(signed, MAV_CMD_DO_SET_MODE, [1, GUIDED]).result == 0
        intruder = sim.connect(0, source_system=254, send_heartbeat=True)  # it hears the vehicle (signed)...
        for _ in range(3):
            intruder.mav.command_long_send(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, FORCE_ARM, 0, 0, 0, 0, 0)
            intruder.mav.command_long_send(1, 1, MAV_CMD_DO_SET_MODE, 0, 1, LAND, 0, 0, 0, 0, 0)
            intruder.mav.set_mode_send(1, 1, LAND)
        wait_for(lambda: _refused_in_log(sim) >= 1, 5, "sim-bridge to refuse the unsigned messages")
        # ... but what it says is refused without an answer (ArduPilot drops the frame in the parser)
        assert intruder.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None
        hb = _heartbeat(signed)
        assert hb.custom_mode == GUIDED and not hb.base_mode & ARMED_FLAG, hb
        # the same commands, signed, are obeyed: the refusal above was the signature's doing
        assert command_long(signed, MAV_CMD_COMPONENT_ARM_DISARM, [1, FORCE_ARM]).result == 0
        assert _heartbeat(signed).base_mode & ARMED_FLAG


def test_signed_daemon_flies_and_an_unsigned_third_client_changes_nothing(tmp_path):
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=3, signing_key=KEY) as sim:
        with DaemonProc(_daemon_config(sim.client_url(0), _key_file(tmp_path)), args=["--no-policy"],
                        workdir=tmp_path) as d:
            gcs = _upload_and_fly(sim, d)
            d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= 1, 40, "flying leg 1")
            intruder = sim.connect(1, source_system=255, source_component=190)
            for _ in range(3):
                _hostile_commands(intruder)
            wait_for(lambda: _refused_in_log(sim) >= 1, 5, "sim-bridge to refuse the unsigned messages")
            assert intruder.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5) is None
            hb = _heartbeat(gcs)
            assert hb.custom_mode == GUIDED and hb.base_mode & ARMED_FLAG, hb
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 90, "the flight to end")
            assert st["last_outcome"] == "completed", st
            assert st["link"]["rx_rejected_unsigned"] == 0, st["link"]  # everything sim-bridge sent was signed
    assert "signing key" not in sim.log_text()  # nobody ran SETUP_SIGNING


def _forged(msg, *, key: bytes, link_id: int, timestamp: int) -> bytes:
    """``msg`` packed as the daemon's (sysid 1, compid 191), signed with ``key`` at ``timestamp``."""
    enc = mavlink2.MAVLink(None, srcSystem=DAEMON_SYSID, srcComponent=DAEMON_COMPID)
    enc.signing.secret_key, enc.signing.sign_outgoing = key, True
    enc.signing.link_id, enc.signing.timestamp = link_id, timestamp
    return bytes(msg.pack(enc))


def test_forged_frames_on_the_daemons_own_link_change_nothing(tmp_path):
    """Wrongly signed frames in the daemon's name with a far-future timestamp, injected into the daemon's own
    UDP flow: refused, and (verify before storing the timestamp) the daemon's genuine frames still count.
    With pymavlink's own check_signature, which stores first, the flow went blind: no setpoint obeyed."""
    far_future = timestamp_now(time.time() + 10 * 365 * 86400)
    hostile = [mavlink2.MAVLink_command_long_message(1, 1, MAV_CMD_DO_SET_MODE, 0, 1, LAND, 0, 0, 0, 0, 0),
               mavlink2.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0DF8, 500.0, 500.0, -50.0,
                                                                     0, 0, 0, 0, 0, 0, 0, 0)]
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=4, signing_key=KEY) as sim:
        with UdpRelay(_port(sim.client_url(0))) as relay, \
                DaemonProc(_daemon_config(relay.url_for_daemon, _key_file(tmp_path)), args=["--no-policy"],
                           workdir=tmp_path) as d:
            gcs = _upload_and_fly(sim, d)
            d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= 1, 40, "flying leg 1")
            for link_id in range(4):  # the daemon signs with link ids 0 (main) and 1.. (other encoders)
                for msg in hostile:
                    relay.up.sendto(_forged(msg, key=WRONG_KEY, link_id=link_id, timestamp=far_future), relay.upstream)
            # and one from a port of its own, as a third party would send it
            spoof = mavlink2.MAVLink_command_long_message(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM,
                                                          0, 0, 0, 0, 0)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
                other.sendto(_forged(spoof, key=WRONG_KEY, link_id=0, timestamp=far_future), relay.upstream)
            wait_for(lambda: _refused_in_log(sim) >= 1, 5, "sim-bridge to refuse the forged frames")
            hb = _heartbeat(gcs)
            assert hb.custom_mode == GUIDED and hb.base_mode & ARMED_FLAG, hb
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 90, "the flight to end")
            assert st["last_outcome"] == "completed", st
            assert "(bad signature)" in sim.log_text()


def test_setup_signing_sets_the_key_on_every_link_but_not_while_armed():
    """GCS_MAVLINK::handle_setup_signing: the key takes effect at once on all links; refused when armed."""
    with SimBridge(listen=["tcp"], speedup=10.0, seed=2) as sim:
        gcs, other = sim.connect(0), sim.connect(0, source_system=254)
        wait_for(lambda: "arming allowed" in sim.log_text(), 30, "the position estimate")
        assert command_long(gcs, MAV_CMD_DO_SET_MODE, [1, GUIDED]).result == 0
        assert command_long(gcs, MAV_CMD_COMPONENT_ARM_DISARM, [1, FORCE_ARM]).result == 0
        gcs.mav.setup_signing_send(1, 1, list(KEY), timestamp_now())
        recv_match_deadline(gcs, "STATUSTEXT", 5, condition=lambda m: "Won't setup signing when armed" in m.text)
        assert command_long(gcs, MAV_CMD_COMPONENT_ARM_DISARM, [0, FORCE_DISARM]).result == 0  # still unsigned
        gcs.mav.setup_signing_send(1, 1, list(KEY), timestamp_now())
        wait_for(lambda: "signing key set by SETUP_SIGNING" in sim.log_text(), 5, "the key to be set")
        # the other link, which never saw the key, is signed-only now too
        other.mav.command_long_send(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, FORCE_ARM, 0, 0, 0, 0, 0)
        wait_for(lambda: _refused_in_log(sim) >= 1, 5, "the unsigned arm refused")
        assert other.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5) is None
        other.setup_signing(KEY, sign_outgoing=True, link_id=2)
        hb = _heartbeat(other)
        assert hb.get_signed() and not hb.base_mode & ARMED_FLAG, hb  # verified with the key by pymavlink
        assert command_long(other, MAV_CMD_COMPONENT_ARM_DISARM, [1, FORCE_ARM]).result == 0
