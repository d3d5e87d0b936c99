"""The vehicle API over a MavLink, in asyncio: commands with checked COMMAND_ACKs, parameters, message
rates, our HEARTBEAT, setpoints, and the mission download (the mission package's client on the event loop).

Transport lives in link.py; state in telemetry.py; what to fly in flight/.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mission.mavlink_vocab import MAV_FRAME_LOCAL_NED, MAV_RESULT_NAMES, short_command_name
from supervisor.link import MavLink, mavlink2
from supervisor.telemetry import COPTER_MODES, Telemetry

log = logging.getLogger("supervisor.vehicle")

# position only, yaw held: bits 3-8 (velocity, acceleration), 9 (force) and 11 (yaw rate) set, 10 (yaw) clear.
# ArduPilot accepts 0x0DF8 as "position" (DESIGN.md section 5) and reads the yaw field when bit 10 is clear.
TYPE_MASK_POSITION_YAW = 0x09F8
TYPE_MASK_POSITION = 0x0DF8
# autopilot milliseconds between TIMESYNC probes behind setpoints: one behind each at the usual few per second,
# not one more message per setpoint when they come at the telemetry rate
PROBE_PERIOD_MS = 100
MSG_ID = {"LOCAL_POSITION_NED": 32, "ATTITUDE": 30, "EXTENDED_SYS_STATE": 245, "HOME_POSITION": 242,
          "HEARTBEAT": 0, "GLOBAL_POSITION_INT": 33, "MISSION_CURRENT": 42, "POSITION_TARGET_LOCAL_NED": 85,
          "RC_CHANNELS": 65}
_MISSION_TYPES = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST", "MISSION_REQUEST_INT",
                  "MISSION_ACK", "MISSION_CURRENT", "MISSION_ITEM_REACHED"}


@dataclasses.dataclass(slots=True)
class SentSetpoint:
    """A position setpoint as sent: what POSITION_TARGET_LOCAL_NED should show once the autopilot took it."""

    number: int  # Vehicle.setpoints_sent after it
    boot_ms: int  # the autopilot time it was sent at, as far as the daemon knew then (behind at a busy daemon)
    sent_s: float  # time.monotonic() of sending
    north_m: float
    east_m: float
    down_m: float
    # the autopilot's time (ms) by which it had processed this setpoint: its answer to the TIMESYNC sent right
    # after it (an autopilot handles a link's messages in order); None until that answer arrives
    processed_ms: int | None = None


class CommandError(RuntimeError):
    """A command the autopilot refused or never acknowledged (the message names command and result)."""


class MissionConnection:
    """The daemon's end of a mission transfer: the asyncio connection of ``mission.transfer.MissionClient`` (see
    ``mission.transfer_exchange``). ``.mav`` encodes with its own sequence numbers and signing link id and queues
    on the link; ``recv`` awaits the mission-protocol messages ``Vehicle.dispatch`` feeds it, on the event loop."""

    def __init__(self, link: MavLink, target_system: int, target_component: int) -> None:
        self.mav = link.make_encoder()
        self.target_system = target_system
        self.target_component = target_component
        self.source_system = link.source_system
        self.source_component = link.source_component
        self._queue: asyncio.Queue[Any] = asyncio.Queue()

    def feed(self, msg: Any) -> None:
        self._queue.put_nowait(msg)

    async def recv(self, types: list[str], timeout_s: float) -> Any | None:
        """The next fed message of these types within ``timeout_s``, or None (others are dropped)."""
        wanted = set(types)
        try:
            async with asyncio.timeout(timeout_s):
                while True:
                    msg = await self._queue.get()
                    if msg.get_type() in wanted:
                        return msg
        except TimeoutError:
            return None


class Vehicle:
    """The autopilot, seen from the event loop.

    :param link: the MAVLink link (started by ``start``).
    :param telemetry: the state this updates.
    :param command_timeout_s: deadline per COMMAND_ACK.
    :param command_retries: resends when no ACK arrives (only for commands safe to repeat).
    """

    def __init__(self, link: MavLink, telemetry: Telemetry, command_timeout_s: float = 0.5,
                 command_retries: int = 3) -> None:
        self.link = link
        self.telemetry = telemetry
        self.target_system = telemetry.target_system
        self.target_component = telemetry.target_component
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        # command -> queues of the calls waiting for its ACKs (a queue, not a future: an IN_PROGRESS and the
        # final ACK can arrive in one batch, before the waiting call runs again)
        self._ack_waiters: dict[int, list[asyncio.Queue[Any]]] = {}
        self._param_waiters: dict[str, list[asyncio.Future[float]]] = {}
        self._listeners: list[Callable[[Any, float], None]] = []
        self._mission_conns: list[MissionConnection] = []
        self.setpoints_sent = 0
        # the latest position setpoints sent (256: over 2 s even at one setpoint per 100 Hz sample), and the
        # TIMESYNC probes (ts1) sent behind them, by ts1, with the autopilot time of the last one sent
        self.recent_setpoints: collections.deque[SentSetpoint] = collections.deque(maxlen=256)
        self._probes: collections.OrderedDict[int, SentSetpoint] = collections.OrderedDict()
        self._last_probe_ns = 0
        self._last_probe_boot_ms = -PROBE_PERIOD_MS
        # message -> why its SET_MESSAGE_INTERVAL failed last (refused or unanswered); gone once accepted
        self.interval_errors: dict[str, str] = {}

    def add_listener(self, fn: Callable[[Any, float], None]) -> None:
        """``fn(msg, t_rx)`` for every autopilot message, after telemetry was updated."""
        self._listeners.append(fn)

    # receiving -----------------------------------------------------------------------------------------
    def dispatch(self, msgs: list[Any], t_rx: float) -> None:
        """Called on the event loop with each batch the link decoded."""
        for msg in msgs:
            if not self.telemetry.is_from_autopilot(msg):
                continue
            self.telemetry.update(msg, t_rx)
            kind = msg.get_type()
            if kind == "COMMAND_ACK":
                # ArduPilot addresses each ACK to its requester: a GCS's answer to its own command is not ours
                if self._ack_is_ours(msg):
                    for waiting in self._ack_waiters.get(int(msg.command), []):
                        waiting.put_nowait(msg)
            elif kind == "PARAM_VALUE":
                name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else str(msg.param_id)
                for fut in self._param_waiters.pop(name, []):
                    if not fut.done():
                        fut.set_result(float(msg.param_value))
            elif kind == "TIMESYNC":
                sent = self._probes.pop(int(msg.ts1), None) if msg.tc1 != 0 else None
                if sent is not None:
                    self._processed_by(sent, int(msg.tc1) // 1_000_000)
            elif kind in _MISSION_TYPES:
                for conn in self._mission_conns:
                    conn.feed(msg)
            for fn in self._listeners:
                fn(msg, t_rx)

    def _ack_is_ours(self, msg: Any) -> bool:
        """True unless the ACK names another requester (0 = unaddressed, as from MAVLink 1 peers)."""
        system = int(getattr(msg, "target_system", 0) or 0)
        component = int(getattr(msg, "target_component", 0) or 0)
        return (system in (0, self.link.source_system)
                and component in (0, self.link.source_component))

    # commands ------------------------------------------------------------------------------------------
    async def command_long(self, command: int, *params: float, retries: int | None = None,
                           timeout_s: float | None = None) -> int:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; resend up to ``retries`` times without one.

        :returns: MAV_RESULT_ACCEPTED (0); any other result raises.
        :raises CommandError: refused (naming the result and the latest STATUSTEXT) or never acknowledged.
        """
        p = list(params) + [0.0] * (7 - len(params))
        retries = self.command_retries if retries is None else retries
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        sent_at = time.monotonic()
        acks: asyncio.Queue[Any] = asyncio.Queue()
        self._ack_waiters.setdefault(command, []).append(acks)
        try:
            for attempt in range(retries + 1):
                self.link.send(mavlink2.MAVLink_command_long_message(
                    self.target_system, self.target_component, command, attempt, *p))
                try:
                    async with asyncio.timeout(timeout_s):
                        ack = await acks.get()
                        while int(ack.result) == 5:  # IN_PROGRESS: wait (without resending) for the final ACK
                            ack = await acks.get()
                except TimeoutError:
                    continue
                result = int(ack.result)
                if result == 0:
                    return 0
                reason = self._latest_statustext(since=sent_at)
                raise CommandError(f"{short_command_name(command)} refused: {MAV_RESULT_NAMES.get(result, result)}"
                                   + (f" ({reason})" if reason else ""))
        finally:
            self._ack_waiters[command].remove(acks)
        raise CommandError(f"{short_command_name(command)}: no COMMAND_ACK within {timeout_s:.2f} s "
                           f"after {retries + 1} tries")

    def _latest_statustext(self, since: float) -> str:
        texts = [s.text for s in self.telemetry.statustexts if s.rx_wall >= since]
        return texts[-1] if texts else ""

    async def set_mode(self, mode: str) -> None:
        """MAV_CMD_DO_SET_MODE with CUSTOM_MODE_ENABLED (ArduPilot acks it; SET_MODE gets no ACK)."""
        await self.command_long(176, 1, COPTER_MODES[mode])

    async def arm(self) -> None:
        await self.command_long(400, 1)

    async def takeoff(self, altitude_m: float) -> None:
        """NAV_TAKEOFF in GUIDED: param7 = altitude above home. Sent once: a resend after a lost ACK would be
        refused ("not landed") by a vehicle that is already climbing, so the caller watches the altitude."""
        await self.command_long(22, 0, 0, 0, math.nan, 0, 0, altitude_m, retries=0,
                                timeout_s=2 * self.command_timeout_s)

    async def set_message_interval(self, message: str, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one message; the outcome is kept in ``interval_errors``.

        :raises CommandError: naming the message, when refused or unanswered."""
        try:
            await self.command_long(511, MSG_ID[message], 1e6 / rate_hz)
        except CommandError as exc:
            self.interval_errors[message] = f"{message} at {rate_hz:g} Hz: {exc}"
            raise CommandError(self.interval_errors[message]) from None
        self.interval_errors.pop(message, None)

    async def request_message(self, message: str) -> None:
        await self.command_long(512, MSG_ID[message])

    async def read_param(self, name: str, timeout_s: float | None = None, retries: int | None = None) -> float:
        """PARAM_REQUEST_READ by name (deadline and resends as for commands).

        :raises CommandError: when no PARAM_VALUE answers (an unknown name gets no answer from ArduPilot).
        """
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        retries = min(self.command_retries, 2) if retries is None else retries
        loop = asyncio.get_running_loop()
        for _ in range(retries + 1):
            fut: asyncio.Future[float] = loop.create_future()
            self._param_waiters.setdefault(name, []).append(fut)
            self.link.send(mavlink2.MAVLink_param_request_read_message(
                self.target_system, self.target_component, name.encode("ascii"), -1))
            try:
                async with asyncio.timeout(timeout_s):
                    return await fut
            except TimeoutError:
                continue
        raise CommandError(f"parameter {name}: no PARAM_VALUE within {timeout_s:.2f} s after {retries + 1} tries")

    # streaming -----------------------------------------------------------------------------------------
    def send_heartbeat(self) -> None:
        self.link.send(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE, 3))

    def send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to whoever listens (a broadcast: ArduPilot's routing and mavlink-router pass it on to the
        ground station). ``text`` is cut to the field's 50 characters."""
        self.link.send(mavlink2.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50]))

    def send_position_target(self, position_ned_m: np.ndarray, yaw_rad: float | None, boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, position only (with yaw held when given)."""
        mask = TYPE_MASK_POSITION if yaw_rad is None else TYPE_MASK_POSITION_YAW
        x, y, z = (float(v) for v in position_ned_m)
        self.link.send(mavlink2.MAVLink_set_position_target_local_ned_message(
            boot_ms & 0xFFFFFFFF, self.target_system, self.target_component, MAV_FRAME_LOCAL_NED, mask,
            x, y, z, 0, 0, 0, 0, 0, 0, 0.0 if yaw_rad is None else float(yaw_rad), 0))
        self.setpoints_sent += 1
        sent = SentSetpoint(self.setpoints_sent, int(boot_ms), time.monotonic(), x, y, z)
        self.recent_setpoints.append(sent)
        # a TIMESYNC request right behind it: ArduPilot answers each with its own clock (tc1, ns since boot, the
        # clock of time_boot_ms) and handles a link's messages in order, so the answer says by when the autopilot
        # had this setpoint, however late the daemon reads its telemetry (a busy companion computer, a simulator
        # at a speed-up). ts1 is ours, unique, to match the answer among other clients' (a router passes them on)
        if 0 <= boot_ms - self._last_probe_boot_ms < PROBE_PERIOD_MS:
            return  # setpoints faster than that: the next probe's answer times this one too (a bound from above)
        self._last_probe_boot_ms = int(boot_ms)
        probe = max(time.monotonic_ns(), self._last_probe_ns + 1)
        self._last_probe_ns = probe
        self.link.send(mavlink2.MAVLink_timesync_message(0, probe))
        self._probes[probe] = sent
        while len(self._probes) > self.recent_setpoints.maxlen:
            self._probes.popitem(last=False)

    def _processed_by(self, probed: SentSetpoint, autopilot_ms: int) -> None:
        """The autopilot had ``probed``, and every setpoint sent before it, by ``autopilot_ms``."""
        for sent in reversed(self.recent_setpoints):
            if sent.number > probed.number:
                continue
            if sent.processed_ms is not None:
                break
            sent.processed_ms = autopilot_ms

    # mission ---------------------------------------------------------------------------------------------
    async def download_mission(self, timeout_s: float, item_timeout_s: float = 0.5, retries: int = 5) -> Any:
        """The autopilot's mission (a ``mission.model.Mission``) by the mission package's transfer client, run on
        the event loop: it gives up after ``timeout_s`` by itself, and cancelling the awaiting task (abort,
        SIGTERM) ends the transfer at once, with nothing more sent.

        :raises mission.transfer.MissionTransferError: refused or unanswered; ``MissionError``: not flyable
        """
        from mission.transfer import MissionClient

        conn = self.mission_connection()
        try:
            client = MissionClient(conn, target_system=self.telemetry.target_system,
                                   target_component=self.telemetry.target_component, item_timeout_s=item_timeout_s,
                                   retries=retries, deadline_s=timeout_s)
            return await client.download_async()
        finally:
            self.drop_mission_connection(conn)

    def mission_connection(self) -> MissionConnection:
        """A connection for one mission transfer, fed every mission-protocol message until dropped."""
        conn = MissionConnection(self.link, self.target_system, self.target_component)
        self._mission_conns.append(conn)
        return conn

    def drop_mission_connection(self, conn: MissionConnection) -> None:
        if conn in self._mission_conns:
            self._mission_conns.remove(conn)
