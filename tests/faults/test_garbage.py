"""Garbage and absurd frames into both processes (issue 17's fault-injection suite): random bytes, and MAVLink 2
frames whose CRC is right but whose payload is random (every field a random bit pattern: NaN and huge floats,
enums far out of range) for every message id of the dialect. Neither process may crash, hang, grow without bound
or move the vehicle; both go on answering. Bounded in count and time; loopback only; seeded."""

from __future__ import annotations

import random
import socket
import struct
import time
from pathlib import Path

from pymavlink.generator.mavcrc import x25crc

from supervisor.link import mavlink2
from tests.daemonproc import DaemonProc, UdpRelay
from tests.simproc import SimBridge, recv_match_deadline, wait_for

GARBAGE = 3000  # datagrams of random bytes
ABSURD = 3000  # CRC-valid frames with random payloads
# messages that would legitimately change who may talk (a random signing key locks every unsigned client out, as
# ArduPilot does), so an absurd one proves nothing about robustness
NOT_RANDOMISED = frozenset({"SETUP_SIGNING"})


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for pid {pid}")


def absurd_frame(rng: random.Random, sysid: int, compid: int, seq: int) -> bytes:
    """A MAVLink 2 frame of a random message id with a random payload and the right CRC (crc_extra included)."""
    msg_id, cls = rng.choice([(i, c) for i, c in sorted(mavlink2.mavlink_map.items()) if c.msgname not in
                              NOT_RANDOMISED])
    payload = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, cls.unpacker.size)))
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid, msg_id & 0xFFFF,
                         msg_id >> 16)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", cls.crc_extra))
    return header + payload + struct.pack("<H", crc.crc)


def _spray(send, rng: random.Random, sysid: int, compid: int) -> None:
    for i in range(max(GARBAGE, ABSURD)):
        if i < GARBAGE:
            send(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280))))
        if i < ABSURD:
            send(absurd_frame(rng, sysid, compid, i))
        if i % 200 == 199:
            time.sleep(0.01)  # a few ms per 200: the kernel's socket buffer, not the process, would drop the rest


def _request_position(conn, timeout_s: float):
    """LOCAL_POSITION_NED asked for once a second (REQUEST_MESSAGE) until one arrives or the deadline passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        conn.mav.command_long_send(1, 1, 512, 0, 32, 0, 0, 0, 0, 0, 0)
        msg = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
        if msg is not None:
            return msg
    raise AssertionError(f"no LOCAL_POSITION_NED within {timeout_s:.0f} s")


def test_sim_bridge_survives_garbage_and_absurd_frames_and_the_vehicle_stays_put():
    rng = random.Random(17)
    with SimBridge(listen=["udpin", "tcp"], speedup=5.0, seed=3) as sim:
        _request_position(sim.connect(1), 30)  # booted: the position estimate is there before the flood
        rss_before = _rss_kb(sim.proc.pid)
        url = sim.client_url(0)
        host, port = url.split(":")[1], int(url.split(":")[2])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            # an attacker's own system id: a GCS's (255) would also be routed to it, as ArduPilot routes
            _spray(lambda data: sock.sendto(data, (host, port)), rng, 200, 190)
        assert sim.alive(), sim.log_tail()
        # a ground station that connects now is answered, and the vehicle has not moved
        gcs = sim.connect(1)
        gcs.mav.param_request_read_send(1, 1, b"ANGLE_MAX", -1)
        recv_match_deadline(gcs, "PARAM_VALUE", 10, lambda m: m.param_id == "ANGLE_MAX")
        hb = recv_match_deadline(gcs, "HEARTBEAT", 5, lambda m: m.get_srcComponent() == 1)
        assert not hb.base_mode & 0x80, "armed by garbage"
        pos = _request_position(gcs, 20)
        assert abs(pos.z) < 0.5 and abs(pos.vx) + abs(pos.vy) + abs(pos.vz) < 0.5, pos
        assert _rss_kb(sim.proc.pid) - rss_before < 50_000, "sim-bridge grew by more than 50 MB"


def test_the_daemon_survives_garbage_and_absurd_frames_from_the_autopilots_address(tmp_path):
    rng = random.Random(18)
    cfg = {"link": {"url": ""}, "flight": {"telemetry_timeout_s": 1.0}}
    with SimBridge(listen=["udpin", "tcp"], speedup=5.0, seed=4) as sim:
        port = int(sim.client_url(0).rsplit(":", 1)[1])
        with UdpRelay(port) as relay:
            cfg["link"]["url"] = relay.url_for_daemon
            with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
                d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 30,
                              "telemetry")
                rss_before = _rss_kb(d.proc.pid)
                flood_began = time.monotonic()
                # from the relay's socket, i.e. from the autopilot's own address, in the autopilot's name
                _spray(relay.inject_to_daemon, rng, 1, 1)
                assert d.proc.poll() is None, d.log_tail()
                st = d.status()  # still answering its operator
                assert st["state"] == "idle", st
                # the real autopilot's telemetry is taken again at once
                d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 10,
                              "fresh telemetry after the flood")
                # it commanded nothing: no setpoint, no arming, take-off, mode or fly-to request went to the vehicle
                # (asking for message rates again, when absurd clocks looked like a reboot, moves nothing)
                moving = [m for t, m in list(relay.to_sim) if t > flood_began and (
                    m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                    or (m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.command in (22, 176, 192, 400)))]
                assert not moving, moving
                assert _rss_kb(d.proc.pid) - rss_before < 50_000, "the daemon grew by more than 50 MB"
                wait_for(lambda: st["link"]["rx_bad"] > 0 or d.status()["link"]["rx_bad"] > 0, 5, "bad counted")
