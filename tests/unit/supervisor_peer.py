"""A small scripted MAVLink autopilot peer on a real loopback UDP socket, for the daemon's layer tests.

It is NOT the simulator (that is `sim-bridge`, used by tests/integration): it moves a point toward the last
GUIDED position target at a fixed speed, answers commands, parameters and mission downloads as ArduPilot
does (DESIGN.md section 5), and records everything it receives, so tests can script exact situations
(an unacknowledged command, a signed link, a mode change at a known instant).
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

GUIDED, LOITER, BRAKE, LAND, RTL = 4, 5, 17, 9, 6


@dataclass
class Received:
    wall: float
    msg: Any
    mode: int


@dataclass
class AutopilotPeer:
    """:param mission_items: WireItem list served on download (seq 0 = home).
    :param signing_key: when set, sign what we send and drop unsigned input.
    :param speed_mps: how fast the point flies to its target."""

    mission_items: list[Any] = field(default_factory=list)
    signing_key: bytes | None = None
    speed_mps: float = 3.0
    mode: int = GUIDED
    armed: bool = True
    position_ned_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -10.0]))
    params: dict[str, float] = field(default_factory=dict)
    command_results: dict[int, Any] = field(default_factory=dict)  # command -> MAV_RESULT, list, None = no ACK
    refusal_texts: dict[int, str] = field(default_factory=dict)  # command -> STATUSTEXT sent with a refusal
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    attitude_nan: bool = False
    yaw_rad: float = 0.0  # the ATTITUDE yaw it reports
    # LOCAL_POSITION_NED (x, y, z, vx, vy, vz) and ATTITUDE (roll ... yawspeed) fields it sends as NaN; a test
    # may change the set at any time (a failing estimate)
    nan_fields: set[str] = field(default_factory=set)
    home_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    answers_mission: bool = True  # False: MISSION_REQUEST_LIST goes unanswered (a link that drops them)
    home_ned_after_arming_m: tuple[float, float, float] | None = None  # ArduPilot sets home again at arming
    interval_results: dict[int, int] = field(default_factory=dict)  # message id -> SET_MESSAGE_INTERVAL result
    sends_home: bool = True  # False: no HOME_POSITION, streamed or requested (home never set)
    heartbeat_period_s: float = 1.0  # ArduPilot's is 1 s, and a mode change does not send one at once
    signing_link_id: int = 0  # the link id we sign with (ArduPilot's is its channel number)
    daemon_port: int | None = None  # set: the daemon listens (udpin) there and we send to it first

    def __post_init__(self) -> None:
        # every ArduCopter has GUID_OPTIONS; the daemon reads it in preflight (a peer silent about it costs
        # each flight the read's timeout)
        self.params.setdefault("GUID_OPTIONS", 0.0)
        self.params.setdefault("ANGLE_MAX", 3000.0)  # Copter's default (cdeg), read by the beyond-authority watch
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.005)
        self.port = self.sock.getsockname()[1]
        self.url_for_daemon = f"udpout:127.0.0.1:{self.port}"
        if self.daemon_port is not None:
            self.url_for_daemon = f"udpin:127.0.0.1:{self.daemon_port}"
        self.mav = mavlink2.MAVLink(self, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx.robust_parsing = True
        if self.signing_key is not None:
            for codec, sign in ((self.mav, True), (self.rx, False)):
                codec.signing.secret_key = self.signing_key
                codec.signing.sign_outgoing = sign
                codec.signing.timestamp = int((time.time() - 1420070400) * 1e5)
                codec.signing.allow_unsigned_callback = lambda _m, _i: False
            self.mav.signing.link_id = self.signing_link_id
        self.peer: tuple[str, int] | None = None if self.daemon_port is None else ("127.0.0.1", self.daemon_port)
        self.target_ned_m = self.position_ned_m.copy()
        self.received: list[Received] = []
        self.rates_hz: dict[int, float] = {}
        self.blackout_until = 0.0
        self.bad_packets = 0
        self.heartbeats_sent: list[tuple[float, int]] = []  # (wall, mode) of each HEARTBEAT we sent
        self.streamed: dict[int, int] = {}  # message id -> how many of that stream were sent
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)

    # pymavlink encoder sink
    def write(self, data: bytes) -> None:
        if self.peer is not None and time.monotonic() >= self.blackout_until:
            self.sock.sendto(bytes(data), self.peer)

    def __enter__(self) -> AutopilotPeer:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    # test controls ---------------------------------------------------------------------------------------
    def boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000)

    def set_mode(self, mode: int) -> None:
        with self._lock:
            self.mode = mode

    def teleport(self, position_ned_m: Any) -> None:
        with self._lock:
            self.position_ned_m = np.asarray(position_ned_m, float)
            self.target_ned_m = self.position_ned_m.copy()

    def send_unsigned(self, msg: Any) -> None:
        """A packet from our sysid/compid but without a signature (a spoofer's)."""
        if self.peer is not None:
            self.sock.sendto(msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)), self.peer)

    def send_garbage(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def blackout(self, seconds: float) -> None:
        """Drop everything in both directions for ``seconds``."""
        self.blackout_until = time.monotonic() + seconds

    def of_type(self, kind: str) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.msg.get_type() == kind]

    # the loop ----------------------------------------------------------------------------------------------
    def _run(self) -> None:
        next_send: dict[int, float] = {}
        last_hb = 0.0
        last = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
                if time.monotonic() >= self.blackout_until:
                    self.peer = addr
                    for m in self.rx.parse_buffer(data) or []:
                        if m.get_type() == "BAD_DATA":
                            self.bad_packets += 1
                            continue
                        self._handle(m)
            except TimeoutError:
                pass
            now = time.monotonic()
            dt = now - last
            last = now
            with self._lock:
                err = self.target_ned_m - self.position_ned_m
                dist = float(np.linalg.norm(err))
                step = min(dist, self.speed_mps * dt)
                velocity = err / dist * self.speed_mps if dist > 1e-6 else np.zeros(3)
                if dist > 1e-9:
                    self.position_ned_m = self.position_ned_m + err / dist * step
            if self.peer is None:
                continue
            if now - last_hb >= self.heartbeat_period_s:
                last_hb = now
                base = 0x51 | 0x08 | (0x80 if self.armed else 0)
                self.mav.heartbeat_send(2, 3, base, self.mode, 4, 3)
                self.heartbeats_sent.append((now, self.mode))
            for msg_id, hz in list(self.rates_hz.items()):
                if now >= next_send.get(msg_id, 0.0):
                    next_send[msg_id] = now + 1.0 / hz
                    self._send_stream(msg_id, velocity)

    def _send_stream(self, msg_id: int, velocity: np.ndarray) -> None:
        t = self.boot_ms()
        p = self.position_ned_m
        self.streamed[msg_id] = self.streamed.get(msg_id, 0) + 1
        nan = self.nan_fields
        if msg_id == 32:
            values = dict(zip(("x", "y", "z", "vx", "vy", "vz"), (*p, *velocity), strict=True))
            self.mav.local_position_ned_send(t, *(math.nan if k in nan else float(v) for k, v in values.items()))
        elif msg_id == 30:
            values = {"roll": math.nan if self.attitude_nan else 0.0, "pitch": 0.0, "yaw": self.yaw_rad,
                      "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0}
            self.mav.attitude_send(t, *(math.nan if k in nan else v for k, v in values.items()))
        elif msg_id == 245:
            self.mav.extended_sys_state_send(0, 2 if self.armed else 1)
        elif msg_id == 242:
            self._send_home()

    def _send_home(self) -> None:
        if not self.sends_home:
            return
        lat, lon, alt = self.home
        x, y, z = self.home_ned_m
        self.mav.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), x, y, z, [1, 0, 0, 0], 0, 0, 0)

    def _ack(self, cmd: int, result: int) -> None:
        self.mav.command_ack_send(cmd, result)

    def _handle(self, m: Any) -> None:
        kind = m.get_type()
        with self._lock:
            self.received.append(Received(time.monotonic(), m, self.mode))
        if kind == "COMMAND_LONG":
            cmd = int(m.command)
            if cmd in self.command_results:
                result = self.command_results[cmd]
                for r in result if isinstance(result, list) else [result]:
                    if r is None:
                        continue
                    if r not in (0, 5) and cmd in self.refusal_texts:
                        self.mav.statustext_send(4, self.refusal_texts[cmd].encode())
                    self._ack(cmd, r)
                return
            if cmd == 176:
                self.set_mode(int(m.param2))
            elif cmd == 400:
                self.armed = bool(m.param1)
                if self.armed and self.home_ned_after_arming_m is not None:
                    self.home_ned_m = self.home_ned_after_arming_m
            elif cmd == 22:
                self.target_ned_m = np.array([self.position_ned_m[0], self.position_ned_m[1], -m.param7])
            elif cmd == 511:
                if int(m.param1) in self.interval_results:
                    self._ack(cmd, self.interval_results[int(m.param1)])
                    return
                if m.param2 > 0:
                    self.rates_hz[int(m.param1)] = 1e6 / m.param2
            elif cmd == 512:
                if int(m.param1) == 242:
                    self._ack(cmd, 0)
                    self._send_home()
                    return
            self._ack(cmd, 0)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            used = [m.x, m.y, m.z] + ([m.yaw] if m.type_mask == 0x09F8 else [])
            if not all(math.isfinite(v) for v in used):  # ArduPilot stops the vehicle on a NaN target
                with self._lock:
                    self.target_ned_m = self.position_ned_m.copy()
            elif self.mode == GUIDED and m.type_mask in (0x0DF8, 0x09F8):
                with self._lock:
                    self.target_ned_m = np.array([m.x, m.y, m.z])
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id
            if name in self.params:
                self.mav.param_value_send(name.encode(), self.params[name], 9, len(self.params),
                                          sorted(self.params).index(name))
        elif kind == "MISSION_REQUEST_LIST" and self.answers_mission:
            self.mav.mission_count_send(m.get_srcSystem(), m.get_srcComponent(), len(self.mission_items), 0)
        elif kind == "MISSION_REQUEST_INT":
            item = self.mission_items[int(m.seq)]
            self.mav.send(item.to_message(self.mav, m.get_srcSystem(), m.get_srcComponent()))
