"""A small lock-step MAVLink client for the interop tests: it advances simulated time, records every
message it receives with the simulated time it arrived at, and waits on conditions with two deadlines
(simulated seconds for the vehicle, wall seconds for the process).

Everything here talks to a real ``sim-bridge`` over a real socket through pymavlink; nothing is faked.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from tests.simproc import MAV_CMD_USER_1, SimBridge, SimBridgeError, _mavutil

# ArduPilot Copter mode numbers and the MAVLink constants the tests use, spelled out for readability.
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE = 0, 2, 3, 4, 5, 6, 9, 16, 17
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 0, 2, 3, 4
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4
MASK_POSITION = 0x0DF8  # 3576: position only, yaw and yaw rate ignored
MASK_VELOCITY = 0x0DC7  # 3527: velocity only
MASK_ACCEL = 0x0C3F
MASK_POS_VEL = 0x0DC0
MASK_POS_VEL_ACC = 0x0C00
SAFETY_ARMED = 0x80


@dataclass
class Received:
    """One message as received: the simulated time (s) the driver had advanced to, and the message."""

    t_s: float
    msg: Any

    @property
    def type(self) -> str:
        return self.msg.get_type()


class Driver:
    """Drive one sim-bridge started with ``--lockstep`` through one pymavlink connection.

    :param sim: the running :class:`SimBridge` (its log tail goes into every timeout error).
    :param conn: a connection from ``sim.connect()``.
    :param step_s: the default simulated step between condition checks.
    :param gcs_heartbeat: send our own GCS HEARTBEAT once per simulated second, as a ground station does.
    :param wall_timeout_s: wall-clock budget for any single wait.
    """

    def __init__(
        self,
        sim: SimBridge,
        conn: Any,
        step_s: float = 0.1,
        gcs_heartbeat: bool = True,
        wall_timeout_s: float = 60.0,
    ) -> None:
        self.sim = sim
        self.conn = conn
        self.mavlink = _mavutil().mavlink
        self.step_s = step_s
        self.gcs_heartbeat = gcs_heartbeat
        self.wall_timeout_s = wall_timeout_s
        self.t_s = 0.0
        self.log: list[Received] = []
        self._next_hb_s = 0.0
        self.last_heartbeat_s: float | None = None  # simulated time our last GCS HEARTBEAT went out

    # --- time and reception ------------------------------------------------------------------------------
    def _record(self, msgs: Iterable[Any]) -> None:
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_type() == "COMMAND_ACK" and msg.command == MAV_CMD_USER_1:
                continue
            self.log.append(Received(self.t_s, msg))

    def pump(self, wall_s: float = 0.05) -> None:
        """Record whatever arrives within ``wall_s`` wall seconds, without advancing simulated time."""
        deadline = time.monotonic() + wall_s
        got = []
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            msg = self.conn.recv_match(blocking=True, timeout=remaining)
            if msg is not None:
                got.append(msg)
        self._record(got)

    def step(self, sim_s: float | None = None) -> None:
        """Advance simulated time by ``sim_s`` (default ``step_s``) and record the step's telemetry."""
        dt = self.step_s if sim_s is None else sim_s
        if self.gcs_heartbeat and self.t_s >= self._next_hb_s:
            self.send_heartbeat()
            self._next_hb_s = self.t_s + 1.0
        msgs = self.sim.advance(self.conn, dt)
        self.t_s += dt
        self._record(msgs)

    def run_for(self, sim_s: float, step_s: float | None = None) -> None:
        """Advance ``sim_s`` simulated seconds in steps."""
        dt = self.step_s if step_s is None else step_s
        end = self.t_s + sim_s - 1e-9
        while self.t_s < end:
            self.step(min(dt, end - self.t_s + 1e-9))

    def send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(self.mavlink.MAV_TYPE_GCS, self.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.last_heartbeat_s = self.t_s

    def mark(self) -> int:
        """A cursor into the log: pass it as ``since`` to look only at later messages."""
        return len(self.log)

    def find(
        self,
        types: str | Sequence[str],
        condition: Callable[[Any], bool] | None = None,
        since: int = 0,
    ) -> list[Received]:
        """Logged messages of ``types`` after cursor ``since`` for which ``condition`` holds."""
        names = {types} if isinstance(types, str) else set(types)
        return [r for r in self.log[since:] if r.type in names and (condition is None or condition(r.msg))]

    def last(self, types: str | Sequence[str], since: int = 0) -> Any | None:
        hits = self.find(types, since=since)
        return hits[-1].msg if hits else None

    def wait(
        self,
        types: str | Sequence[str],
        condition: Callable[[Any], bool] | None = None,
        since: int | None = None,
        max_sim_s: float = 5.0,
        what: str = "",
        grace_wall_s: float = 0.05,
    ) -> Received:
        """The first message (after ``since``, default now) matching; advances time until it comes.

        Replies that need no simulated time (command ACKs, parameter and mission answers) are picked up
        during a short wall-clock grace before each step, so they are found whether sim-bridge answers at
        once or at its next physics tick.

        :raises SimBridgeError: after ``max_sim_s`` simulated or ``wall_timeout_s`` wall seconds.
        """
        cursor = self.mark() if since is None else since
        sim_deadline = self.t_s + max_sim_s
        wall_deadline = time.monotonic() + self.wall_timeout_s
        self.pump(grace_wall_s)
        while True:
            hits = self.find(types, condition, cursor)
            if hits:
                return hits[0]
            if self.t_s >= sim_deadline or time.monotonic() >= wall_deadline:
                break
            self.step()
        last = self.last(types, since=cursor)
        raise SimBridgeError(
            f"waited {max_sim_s:.1f} simulated s (now t={self.t_s:.1f} s) for {what or types}"
            + (f"; last {types} seen: {last}" if last is not None else f"; no {types} at all")
            + f"\n--- sim-bridge stderr (tail) ---\n{self.sim.log_tail()}"
        )

    def run_until(self, predicate: Callable[[], Any], max_sim_s: float, what: str) -> Any:
        """Advance time until ``predicate()`` is truthy (checked after every step)."""
        sim_deadline = self.t_s + max_sim_s
        wall_deadline = time.monotonic() + self.wall_timeout_s
        while True:
            value = predicate()
            if value:
                return value
            if self.t_s >= sim_deadline or time.monotonic() >= wall_deadline:
                raise SimBridgeError(
                    f"waited {max_sim_s:.1f} simulated s (now t={self.t_s:.1f} s) for {what}"
                    f"\n--- sim-bridge stderr (tail) ---\n{self.sim.log_tail()}"
                )
            self.step()

    # --- requests ----------------------------------------------------------------------------------------
    def command(
        self,
        command: int,
        params: Sequence[float] = (),
        max_sim_s: float = 2.0,
        target_component: int = 1,
    ) -> Any:
        """COMMAND_LONG; returns its COMMAND_ACK (the first one naming ``command`` after sending)."""
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        cursor = self.mark()
        self.conn.mav.command_long_send(self.conn.target_system, target_component, command, 0, *values)
        return self.wait(
            "COMMAND_ACK", lambda m: m.command == command, since=cursor, max_sim_s=max_sim_s,
            what=f"COMMAND_ACK for command {command}",
        ).msg

    def command_int(
        self,
        command: int,
        frame: int,
        params: Sequence[float] = (),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        max_sim_s: float = 2.0,
    ) -> Any:
        """COMMAND_INT; returns its COMMAND_ACK."""
        values = [float(p) for p in params] + [0.0] * (4 - len(params))
        cursor = self.mark()
        self.conn.mav.command_int_send(self.conn.target_system, 1, frame, command, 0, 0, *values, x, y, z)
        return self.wait(
            "COMMAND_ACK", lambda m: m.command == command, since=cursor, max_sim_s=max_sim_s,
            what=f"COMMAND_ACK for COMMAND_INT {command}",
        ).msg

    def set_interval(self, msg_id: int, hz: float) -> Any:
        """MAV_CMD_SET_MESSAGE_INTERVAL; returns the ACK."""
        return self.command(511, [msg_id, 1e6 / hz if hz > 0 else -1])

    def set_mode(self, mode: int) -> Any:
        """MAV_CMD_DO_SET_MODE as GCSs send it (base_mode with CUSTOM_MODE_ENABLED); returns the ACK."""
        return self.command(176, [1, mode])

    def arm(self, force: bool = False) -> Any:
        return self.command(400, [1, 2989 if force else 0])

    def disarm(self, force: bool = False) -> Any:
        return self.command(400, [0, 21196 if force else 0])

    def param_set(self, name: str, value: float, param_type: int = 9, max_sim_s: float = 2.0) -> Any:
        """PARAM_SET; returns the PARAM_VALUE echo."""
        cursor = self.mark()
        self.conn.mav.param_set_send(self.conn.target_system, 1, name.encode(), float(value), param_type)
        return self.wait(
            "PARAM_VALUE", lambda m: m.param_id == name, since=cursor, max_sim_s=max_sim_s,
            what=f"PARAM_VALUE echo of PARAM_SET {name}",
        ).msg

    def param_read(self, name: str, max_sim_s: float = 2.0) -> Any:
        cursor = self.mark()
        self.conn.mav.param_request_read_send(self.conn.target_system, 1, name.encode(), -1)
        return self.wait(
            "PARAM_VALUE", lambda m: m.param_id == name, since=cursor, max_sim_s=max_sim_s,
            what=f"PARAM_VALUE answering PARAM_REQUEST_READ {name}",
        ).msg

    def rc_throttle(self, pwm: int) -> None:
        """RC_CHANNELS_OVERRIDE of the throttle (RC3) only, as a ground station (sysid 255) sends it; 0 releases."""
        self.conn.mav.rc_channels_override_send(self.conn.target_system, 1, 0xFFFF, 0xFFFF, pwm,
                                                *([0xFFFF] * 5), *([0] * 10))

    @contextlib.contextmanager
    def throttle_held_mid(self) -> Iterator[None]:
        """A pilot holding the throttle mid-stick for the block: LOITER and POSHOLD follow the stick, and with
        SITL's idle throttle (RC3_MIN) they sink. RC_OVERRIDE_TIME -1 keeps the one override alive however long
        the block runs; both are undone after it."""
        self.param_set("RC_OVERRIDE_TIME", -1)
        self.rc_throttle(1500)
        try:
            yield
        finally:
            self.rc_throttle(0)
            self.param_set("RC_OVERRIDE_TIME", 3)

    def local_target(
        self,
        frame: int,
        type_mask: int,
        pos: Sequence[float] = (0, 0, 0),
        vel: Sequence[float] = (0, 0, 0),
        acc: Sequence[float] = (0, 0, 0),
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (fire and forget, as on the wire)."""
        self.conn.mav.set_position_target_local_ned_send(
            int(self.t_s * 1000), self.conn.target_system, 1, frame, type_mask, *pos, *vel, *acc, yaw, yaw_rate
        )

    def global_target(
        self,
        frame: int,
        type_mask: int,
        lat_e7: int,
        lon_e7: int,
        alt_m: float,
        vel: Sequence[float] = (0, 0, 0),
    ) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (fire and forget)."""
        self.conn.mav.set_position_target_global_int_send(
            int(self.t_s * 1000), self.conn.target_system, 1, frame, type_mask, lat_e7, lon_e7, alt_m, *vel,
            0, 0, 0, 0, 0,
        )

    # --- vehicle state from telemetry -------------------------------------------------------------------
    def heartbeat(self) -> Any:
        """The latest vehicle HEARTBEAT (compid 1) received; waits for one if none yet."""
        hits = [r for r in self.find("HEARTBEAT") if r.msg.get_srcComponent() == 1]
        if hits:
            return hits[-1].msg
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, since=0, max_sim_s=3.0).msg

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & SAFETY_ARMED)

    def mode(self) -> int:
        return int(self.heartbeat().custom_mode)

    def position(self) -> Any | None:
        """The latest LOCAL_POSITION_NED, or None."""
        return self.last("LOCAL_POSITION_NED")

    def fresh_position(self, max_sim_s: float = 2.0) -> Any:
        """The next LOCAL_POSITION_NED after now."""
        return self.wait("LOCAL_POSITION_NED", max_sim_s=max_sim_s, what="a LOCAL_POSITION_NED").msg

    def landed_state(self) -> int | None:
        msg = self.last("EXTENDED_SYS_STATE")
        return None if msg is None else int(msg.landed_state)

    def texts(self, since: int = 0) -> list[tuple[float, int, str]]:
        """(t_s, severity, text) of every STATUSTEXT after ``since``."""
        return [(r.t_s, int(r.msg.severity), r.msg.text) for r in self.find("STATUSTEXT", since=since)]

    # --- composite manoeuvres -----------------------------------------------------------------------------
    def request_standard_streams(self, hz: float = 10.0) -> None:
        """The streams the flight tests watch: ATTITUDE, LOCAL/GLOBAL position, SYS_STATUS, EXTENDED_SYS_STATE,
        HOME_POSITION, POSITION_TARGET_LOCAL_NED; each ACK must be ACCEPTED."""
        for msg_id, rate in ((30, hz), (32, hz), (33, hz), (1, 1.0), (245, 2.0), (242, 1.0), (85, hz)):
            ack = self.set_interval(msg_id, rate)
            if ack.result != MAV_RESULT_ACCEPTED:
                raise SimBridgeError(f"SET_MESSAGE_INTERVAL for message {msg_id} answered {ack.result}")

    def arm_when_ready(self, max_sim_s: float = 90.0, retry_s: float = 1.0) -> list[Any]:
        """Retry ARM once per simulated ``retry_s`` until ACCEPTED; return every ACK (refusals first)."""
        acks = []
        deadline = self.t_s + max_sim_s
        while self.t_s <= deadline:
            ack = self.arm()
            acks.append(ack)
            if ack.result == MAV_RESULT_ACCEPTED:
                return acks
            self.run_for(retry_s)
        raise SimBridgeError(
            f"arming still refused after {max_sim_s:.0f} simulated s; results {[a.result for a in acks[-5:]]}, "
            f"last texts {self.texts()[-3:]}\n--- sim-bridge stderr (tail) ---\n{self.sim.log_tail()}"
        )

    def takeoff(self, alt_m: float, max_sim_s: float = 40.0, tolerance_m: float = 0.5) -> Any:
        """NAV_TAKEOFF (must be ACCEPTED) and wait until within ``tolerance_m`` of ``alt_m`` above home."""
        ack = self.command(22, [0, 0, 0, 0, 0, 0, alt_m])
        if ack.result != MAV_RESULT_ACCEPTED:
            raise SimBridgeError(f"NAV_TAKEOFF to {alt_m} m answered {ack.result}, not ACCEPTED")
        self.run_until(
            lambda: (p := self.position()) is not None and abs(-p.z - alt_m) < tolerance_m,
            max_sim_s, f"reaching {alt_m} m after NAV_TAKEOFF",
        )
        return ack

    def fly_to_hover(self, alt_m: float = 10.0) -> None:
        """From power-on: streams, GUIDED, arm when the position estimate allows, take off to ``alt_m``."""
        self.request_standard_streams()
        ack = self.set_mode(GUIDED)
        if ack.result != MAV_RESULT_ACCEPTED:
            raise SimBridgeError(f"DO_SET_MODE GUIDED answered {ack.result}")
        self.arm_when_ready()
        self.takeoff(alt_m)

    def wait_settled(self, max_sim_s: float = 20.0, speed_mps: float = 0.2) -> Any:
        """Advance until the horizontal and vertical speed are below ``speed_mps``; the position then."""
        return self.run_until(
            lambda: (p := self.position()) is not None and math.sqrt(p.vx**2 + p.vy**2 + p.vz**2) < speed_mps
            and p,
            max_sim_s, f"the vehicle settling below {speed_mps} m/s",
        )


def speed_mps(pos: Any) -> float:
    """Ground speed magnitude of a LOCAL_POSITION_NED."""
    return math.sqrt(pos.vx**2 + pos.vy**2 + pos.vz**2)


def horizontal_distance_m(a: Any, b: Sequence[float]) -> float:
    """Horizontal distance between a LOCAL_POSITION_NED and an (x, y[, z]) point."""
    return math.hypot(a.x - b[0], a.y - b[1])


M_PER_DEG_LAT = 111_320.0  # metres per degree of latitude (spherical approximation, fine over a few km)


def offset_latlon_e7(home: Any, north_m: float, east_m: float) -> tuple[int, int]:
    """The lat/lon (degE7) ``north_m``/``east_m`` from a HOME_POSITION."""
    lat = home.latitude + int(north_m / M_PER_DEG_LAT * 1e7)
    lon = home.longitude + int(east_m / (M_PER_DEG_LAT * math.cos(math.radians(home.latitude / 1e7))) * 1e7)
    return lat, lon


@contextlib.contextmanager
def vehicle_on_ground(seed: int) -> Iterator[Driver]:
    """A lock-step sim-bridge with the vehicle on the ground and its position estimate ready."""
    with SimBridge(lockstep=True, seed=seed) as sim:
        drv = Driver(sim, sim.connect())
        drv.request_standard_streams()
        drv.run_until(drv.position, 90.0, "LOCAL_POSITION_NED (the EKF position estimate)")
        yield drv


def upload_items(drv: Driver, count: int, send_item: Callable[[int], None], mission_type: int = 0,
                 answer: int | None = None) -> Any | None:
    """The upload side of the mission protocol: MISSION_COUNT, then ``send_item(seq)`` for each request.

    :param answer: answer requests for seq below this only (default all)
    :returns: the MISSION_ACK that ended the upload, or None once the vehicle asks for a seq not answered
    """
    answer = count if answer is None else answer
    cursor = drv.mark()
    drv.conn.mav.mission_count_send(1, 1, count, mission_type)
    while True:
        r = drv.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], since=cursor, max_sim_s=3.0,
                     what=f"type {mission_type} upload request or ACK")
        cursor = drv.log.index(r) + 1
        if r.type == "MISSION_ACK":
            return r.msg
        assert r.type == "MISSION_REQUEST", "ArduPilot 4.6 asks with MISSION_REQUEST (the recorded session does)"
        assert r.msg.mission_type == mission_type, r.msg
        if r.msg.seq >= answer:
            return None
        send_item(r.msg.seq)


def download_items(drv: Driver, mission_type: int = 0) -> list[Any]:
    """The download side: MISSION_REQUEST_LIST, each MISSION_ITEM_INT by seq, then the closing MISSION_ACK."""
    cursor = drv.mark()
    drv.conn.mav.mission_request_list_send(1, 1, mission_type)
    count = drv.wait("MISSION_COUNT", lambda m: m.mission_type == mission_type, since=cursor,
                     max_sim_s=2.0).msg.count
    got = []
    for seq in range(count):
        cursor = drv.mark()
        drv.conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        got.append(drv.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, since=cursor, max_sim_s=2.0).msg)
    drv.conn.mav.mission_ack_send(1, 1, 0, mission_type)
    return got


def upload_positions(drv: Driver, items: Sequence[tuple[int, int, int, int, int, float]]) -> Any:
    """Upload a waypoint mission of (seq, frame, command, lat_e7, lon_e7, alt) items; returns the MISSION_ACK."""
    def send(seq: int) -> None:
        _, frame, command, lat, lon, alt = items[seq]
        drv.conn.mav.mission_item_int_send(1, 1, seq, frame, command, 0, 1, 0, 0, 0, float("nan"), lat, lon, alt, 0)

    return upload_items(drv, len(items), send)
