"""The endpoint process: sockets, the time loop, and MAVLink dispatch to the vehicle, parameter and mission layers.

One thread, one ``selectors`` loop. Simulated time advances in chunks of physics steps that end at the next
due event (a telemetry message of some link, the vehicle's 20 Hz logic tick, the 1 Hz HEARTBEAT), so the
streams run at exactly the requested simulated rates whatever the speed-up. Between chunks the sockets are
polled without waiting, so input is never starved and no client can stall the physics.

Time control:
- real time (speed-up 1) or ``speedup`` X: simulated time follows X times wall time; if the machine cannot
  keep up, the simulation runs as fast as it can and says so once;
- ``lockstep``: simulated time moves only on COMMAND_LONG MAV_CMD_USER_1 (31010), param1 = seconds to
  simulate; the COMMAND_ACK ACCEPTED follows the telemetry of that interval.
"""

from __future__ import annotations

import logging
import math
import selectors
import signal
import socket
import struct
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.signing import KEY_LEN, SigningStreams
from sim_bridge.endpoint import arming, boot, navigation, telemetry
from sim_bridge.endpoint.arming import FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC
from sim_bridge.endpoint.boot import BootSchedule
from sim_bridge.endpoint.codec import Channel
from sim_bridge.endpoint.copter import ACCEPTED, DENIED, FAILED, SEV_INFO, SEV_WARNING, UNSUPPORTED, Mode
from sim_bridge.endpoint.geo import GeoOrigin
from sim_bridge.endpoint.lograte import RepeatLimiter
from sim_bridge.endpoint.mission_server import MissionServer, TransferClock
from sim_bridge.endpoint.modes import guided
from sim_bridge.endpoint.params import WIND_PARAMS, ParamError, ParamTable
from sim_bridge.endpoint.routing import NEVER_FORWARDED, Router
from sim_bridge.endpoint.transport import Endpoint, Peer, UdpOutEndpoint, UdpPeer, open_endpoint
from sim_bridge.endpoint.vehicle import Vehicle, VehicleEvents

log = logging.getLogger("sim_bridge.endpoint")

MAV_CMD_USER_1 = 31010
VEHICLE_TICK_S = 0.05
HEARTBEAT_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 10.0
MAX_LOCKSTEP_ADVANCE_S = 3600.0
LOCKSTEP_FLUSH_BYTES = 16384  # during a lock-step advance, output leaves in batches of about this size
MAX_CHUNK_STEPS = 20  # physics steps between two socket polls in real-time / speed-up mode
MAX_REALTIME_LAG_S = 1.0  # wall seconds of backlog after which real-time mode drops the backlog
STATUSTEXT_LEN = 50
SCHED_LOOP_PERIOD_US = 2500  # ArduCopter's main loop, SCHED_LOOP_RATE 400 Hz (caps message rates at 320 Hz)
DEFAULT_HOME = GeoOrigin.from_degrees(-35.363262, 149.165237, 584.0)  # ArduPilot SITL's CMAC
# PARAM_REQUEST_LIST answers leave a per-link queue (GCS_MAVLINK::queued_param_send), paced in wall time:
# ArduPilot SITL sends about 2,200 PARAM_VALUE/s over TCP (221 per 0.1 s in the reference recording). The
# burst lets a whole list of ours (71) leave at once; a repeated request restarts the queue, so a flood of
# requests never multiplies the output.
PARAM_LIST_RATE_HZ = 2200.0
PARAM_LIST_BURST = 128
# MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: simulated seconds the rebooting vehicle is silent (SITL's process starts
# again: its links go quiet for about this long), and the param6/y value that forces a reboot when armed
# (GCS_MAVLINK::handle_preflight_reboot's magic_force_reboot_value)
REBOOT_SILENT_S = 1.0
MAGIC_FORCE_REBOOT = 20190226

# MAVFTP opcodes and errors (mavlink.io/en/services/ftp.html)
_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS, _FTP_OPEN_FILE_RO = 1, 2, 4
_FTP_ACK, _FTP_NAK = 128, 129
_FTP_ERR_UNKNOWN_COMMAND, _FTP_ERR_FILE_NOT_FOUND = 7, 10

# location-bearing commands whose COMMAND_LONG form carries degrees in param5/6 (relative altitude)
_LOCATION_COMMANDS = frozenset({mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_NAV_TAKEOFF,
                                mavlink.MAV_CMD_DO_SET_HOME})


@dataclass
class _Stream:
    interval_s: float
    next_due_s: float


@dataclass
class LinkState:
    """Per-channel state: the codec and this link's message rates (ArduPilot's rates are per link)."""

    channel: Channel
    streams: dict[int, _Stream] = field(default_factory=dict)
    param_next: int | None = None  # index of the next PARAM_VALUE of a requested list, None when idle
    param_tokens: float = float(PARAM_LIST_BURST)
    param_refilled_wall_s: float = 0.0
    active: bool = False  # has received MAVLink (ArduPilot's mavlink_active): forwarded HEARTBEATs go to it
    link_id: int = 0  # our link id in this link's signatures


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT in one shape (x/y as degrees * 1e7 when the command has a location)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int
    is_int: bool

    @property
    def p(self) -> tuple[float, ...]:
        """Shorthand: ``cmd.p[0]`` is param1."""
        return self.params


class Server:
    """The sim-bridge endpoint.

    :param sim: a ``BatchSim`` with n = 1 (the physics)
    :param listen: listen URLs (``tcp:…``, ``udpin:…``, ``udpout:…``)
    :param speedup: simulated seconds per wall second (ignored in lock-step)
    :param lockstep: advance only on MAV_CMD_USER_1
    :param home: start location (EKF origin and home once the EKF is ready)
    :param param_overrides: parameter values applied at start (core and endpoint names)
    :param boot: start-up milestone times
    :param signing_key: MAVLink 2 signing key (32 bytes) for every link, as ArduPilot's stored key; None
        starts unsigned (a SETUP_SIGNING may set one later)
    """

    def __init__(self, sim: Any, listen: Iterable[str], *, speedup: float = 1.0, lockstep: bool = False,
                 home: GeoOrigin = DEFAULT_HOME, param_overrides: dict[str, float] | None = None,
                 boot: BootSchedule | None = None, signing_key: bytes | None = None) -> None:
        if signing_key is not None and len(signing_key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes, got {len(signing_key)}")
        if not lockstep and not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        self.sim = sim
        self.listen_urls = list(listen)
        if not self.listen_urls:
            raise ValueError("at least one --listen URL is needed")
        self.speedup = float(speedup)
        self.lockstep = lockstep
        self.dt_s = float(sim.dt_s)
        self.links: dict[int, LinkState] = {}
        self.signing_key = signing_key
        self.signing_streams = SigningStreams()  # shared by all links, as GCS_MAVLINK::signing_streams
        self._signing_timestamp: int | None = None  # SETUP_SIGNING's initial_timestamp for links opened later
        self._links_opened = 0  # a link's signing link id: ArduPilot uses the channel number
        self.router: Router[LinkState] = Router()
        self.endpoints: list[Endpoint] = []
        self.selector = selectors.DefaultSelector()
        self._stopping = False
        self._statustext_id = 0
        self._ready = False  # parameter callbacks act only once construction is done
        self.params = ParamTable(sim, on_change=self._param_changed)
        self.vehicle = Vehicle(sim, self.params, home, VehicleEvents(self.statustext, self._broadcast_named), boot)
        self.mission = MissionServer(self.vehicle, self._send, self.statustext,
                                     TransferClock(lambda: self.sim.time_s, lockstep))
        if param_overrides:
            self.params.set_many(param_overrides)
        self._apply_wind(log_it=bool(param_overrides and WIND_PARAMS & set(param_overrides)))
        self._ready = True
        self._steps = int(round(sim.time_s / self.dt_s))
        self._next_tick_s = 0.0
        self._next_heartbeat_s = 0.0
        self._next_timesync_s = TIMESYNC_PERIOD_S
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._lag_warned = False
        self._after_ack: Any = None  # a reply that must follow the COMMAND_ACK (REQUEST_MESSAGE ...)
        self._reboot_done_s: float | None = None  # simulated time a reboot's silence ends, None when running
        self._log_limiter: RepeatLimiter | None = None
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_target_global,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_COUNT": self.mission.handle_count,
            "MISSION_ITEM_INT": lambda ls, m: self.mission.handle_item(ls, m, True),
            "MISSION_ITEM": lambda ls, m: self.mission.handle_item(ls, m, False),
            "MISSION_REQUEST_LIST": self.mission.handle_request_list,
            "MISSION_REQUEST_INT": lambda ls, m: self.mission.handle_request(ls, m, True),
            "MISSION_REQUEST": lambda ls, m: self.mission.handle_request(ls, m, False),
            "MISSION_CLEAR_ALL": self.mission.handle_clear_all,
            "MISSION_SET_CURRENT": self.mission.handle_set_current,
            "MISSION_ACK": self.mission.handle_ack,
            "TIMESYNC": self._on_timesync,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "SETUP_SIGNING": self._on_setup_signing,
        }

    # -- identity ------------------------------------------------------------------------------------------
    @property
    def sysid(self) -> int:
        return int(self.params.get("SYSID_THISMAV"))

    # -- sockets ---------------------------------------------------------------------------------------------
    def open(self) -> list[str]:
        """Bind every listen URL; returns the bound URLs (for the ready line).

        :raises ValueError: malformed URL; :raises OSError: an address cannot be bound
        """
        self._warm_up()
        if self._log_limiter is None:  # from here on a client's input can produce log lines: rate-limit them
            self._log_limiter = RepeatLimiter(log)
            log.addFilter(self._log_limiter)
        try:
            for url in self.listen_urls:
                ep = open_endpoint(url, self.selector, self._on_connect, self._on_data, self._on_disconnect)
                self.endpoints.append(ep)
        except (OSError, ValueError):
            self.close()
            raise
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.selector.register(self._wake_r, selectors.EVENT_READ, None)
        boot.boot_messages(self.vehicle)
        for ep in self.endpoints:
            if isinstance(ep, UdpOutEndpoint):
                ep.start()
        self._flush()
        return [ep.bound_url() for ep in self.endpoints]

    def _warm_up(self) -> None:
        """Run the compiled physics kernel once (and undo it), so that a numba (re)compilation happens before
        the sockets exist and never freezes a connected client."""
        snap = self.sim.snapshot()
        self.sim.step(1)
        self.sim.restore(snap)

    def close(self) -> None:
        for ep in self.endpoints:
            try:
                ep.close()
            except OSError:
                pass
        self.endpoints.clear()
        for s in (self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._wake_r = self._wake_w = None
        self.selector.close()
        if self._log_limiter is not None:
            self._log_limiter.flush(everything=True)  # say what was left out before going
            log.removeFilter(self._log_limiter)
            self._log_limiter = None

    def _housekeeping(self) -> None:
        """Once a wall second or so: forget idle UDP peers, time out mission transfers, log summaries."""
        for ep in self.endpoints:
            ep.housekeeping()
        self.mission.update()
        if self._log_limiter is not None:
            self._log_limiter.flush()

    def install_signal_handlers(self) -> None:
        """SIGINT/SIGTERM stop the loop cleanly (the wake-up socket interrupts a waiting select)."""
        assert self._wake_w is not None
        signal.set_wakeup_fd(self._wake_w.fileno(), warn_on_full_buffer=False)

        def stop(signum: int, _frame: Any) -> None:
            log.info("received %s: stopping", signal.Signals(signum).name)
            self._stopping = True

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)

    def stop(self) -> None:
        """Ask the loop to return (thread-safe enough: a flag and a wake-up byte)."""
        self._stopping = True
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _on_connect(self, peer: Peer) -> None:
        ls = LinkState(Channel(peer, self.sysid, datagrams=isinstance(peer, UdpPeer)), link_id=self._links_opened % 256)
        self._links_opened += 1
        if self.signing_key is not None:
            ls.channel.enable_signing(self.signing_key, ls.link_id, self.signing_streams, self._signing_timestamp)
        self.links[id(peer)] = ls
        # a HEARTBEAT right away, so a client sees the vehicle even while lock-stepped time stands still
        if self._reboot_done_s is None:
            ls.channel.send(telemetry.heartbeat(self.vehicle))

    def _on_disconnect(self, peer: Peer) -> None:
        ls = self.links.pop(id(peer), None)
        if ls is not None:
            self.router.forget_link(ls)
            self.mission.forget_channel(ls)

    def _on_data(self, peer: Peer, data: bytes) -> int:
        """Decode and act on what arrived; returns how many of its messages prove a MAVLink peer (valid CRC,
        and with signing on a verified signature): a udpin endpoint gives a new source a slot only for that."""
        ls = self.links.get(id(peer))
        if ls is None:
            return 0
        msgs = ls.channel.decode(data)
        for msg in msgs:
            if msg.get_msgId() not in NEVER_FORWARDED and self._reboot_done_s is None:
                ls.active = True
            self._dispatch(ls, msg)
        return sum(1 for m in msgs if m.get_signed()) if ls.channel.signing else len(msgs)

    def _poll(self, timeout_s: float) -> None:
        for key, events in self.selector.select(timeout=max(timeout_s, 0.0)):
            if key.data is None:
                try:
                    while key.fileobj.recv(64):  # type: ignore[union-attr]
                        pass
                except (BlockingIOError, InterruptedError, OSError):
                    pass
                continue
            endpoint, _peer = key.data
            try:
                endpoint.handle(key, events)
            except Exception:  # noqa: BLE001 - one client's bad input must not take the vehicle down
                log.exception("error while handling input on %s (ignored)", endpoint.url)
        self._send_param_lists()
        self._flush()

    def _flush(self, min_bytes: int = 0) -> None:
        """Write every peer's queued output of at least ``min_bytes`` (after each physics chunk in real time,
        after handling input, and in lock-step at the end of an advance or when much has piled up)."""
        for ep in self.endpoints:
            for peer in ep.all_peers():
                if peer.pending_bytes > min_bytes or (min_bytes == 0 and peer.pending_bytes):
                    peer.flush()

    # -- sending -----------------------------------------------------------------------------------------------
    def _send(self, ls: LinkState, msg: Any) -> None:
        ls.channel.send(msg)

    def _send_all(self, msg: Any) -> None:
        for ls in list(self.links.values()):
            ls.channel.send(msg)

    def statustext(self, severity: int, text: str, link: LinkState | None = None) -> None:
        """STATUSTEXT to every link, or to ``link`` only (MAVLink 2 chunking for texts over 50 characters)."""
        log.debug("STATUSTEXT %d %s", severity, text)
        send = self._send_all if link is None else link.channel.send
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            send(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            send(mavlink.MAVLink_statustext_message(severity, chunk, self._statustext_id, seq))

    def _broadcast_named(self, what: str) -> None:
        if what.startswith("MISSION_ITEM_REACHED:"):
            self._send_all(mavlink.MAVLink_mission_item_reached_message(int(what.split(":", 1)[1])))
            return
        builder = {"HEARTBEAT": telemetry.heartbeat, "HOME_POSITION": telemetry.home_position,
                   "GPS_GLOBAL_ORIGIN": telemetry.gps_global_origin,
                   "MISSION_CURRENT": telemetry.mission_current}[what]
        msg = builder(self.vehicle)
        if msg is not None:
            self._send_all(msg)

    def _ack(self, ls: LinkState, msg: Any, command: int, result: int) -> None:
        ls.channel.send(mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                            msg.get_srcComponent()))

    # -- parameters and wind ------------------------------------------------------------------------------------
    def _param_changed(self, name: str, value: float) -> None:
        if not self._ready:
            return
        if name in WIND_PARAMS:
            self._apply_wind(log_it=True)
        if name == "SYSID_THISMAV":
            for ls in self.links.values():
                ls.channel.set_system_id(int(value))

    def _apply_wind(self, log_it: bool) -> None:
        p = self.params
        force_n, speed_mps = p.get("SIM_WIND_FORCE"), p.get("SIM_WIND_SPD")
        heading = math.radians(p.get("SIM_WIND_DIR"))
        turb = p.get("SIM_WIND_TURB")
        if force_n > 0:
            self.sim.set_wind_speed(0, speed_mps=0.0, from_heading_rad=heading)
            self.sim.set_wind(0, force_n=force_n, from_heading_rad=heading)
            what = f"{force_n:g} N"
        else:
            self.sim.set_wind(0, force_n=0.0, from_heading_rad=heading)
            self.sim.set_wind_speed(0, speed_mps=speed_mps, from_heading_rad=heading)
            what = f"{speed_mps:g} m/s"
        self.sim.set_turbulence(0, intensity=turb)
        if log_it:
            log.info("wind: %s from %g deg, gusts %g rms", what, p.get("SIM_WIND_DIR"), turb)

    def _param_value(self, name: str, index: int) -> Any:
        return mavlink.MAVLink_param_value_message(name.encode(), self.params.get(name),
                                                   self.params.param_type(name), len(self.params), index)

    def _on_param_request_list(self, ls: LinkState, msg: Any) -> None:
        if ls.param_next is None:
            log.info("parameter list requested by sysid %d (%d parameters)", msg.get_srcSystem(), len(self.params))
            # ArduPilot sends the banner on every request; a repeat while the list is still going out gets
            # none here, so a flood of requests cannot turn into a flood of STATUSTEXTs
            for severity, text in boot.banner():
                self.statustext(severity, text, link=ls)
        ls.param_next = 0  # GCS_MAVLINK::handle_param_request_list starts the queue again

    def _send_param_lists(self) -> None:
        """Send what each link's parameter-list queue may send now (token bucket in wall time)."""
        now = time.monotonic()
        names = self.params.names
        for ls in self.links.values():
            if ls.param_next is None:
                continue
            elapsed = max(now - ls.param_refilled_wall_s, 0.0)
            ls.param_tokens = min(ls.param_tokens + elapsed * PARAM_LIST_RATE_HZ, float(PARAM_LIST_BURST))
            ls.param_refilled_wall_s = now
            end = min(len(names), ls.param_next + int(ls.param_tokens))
            for i in range(ls.param_next, end):
                ls.channel.send(self._param_value(names[i], i))
            ls.param_tokens -= end - ls.param_next
            ls.param_next = end if end < len(names) else None

    def _param_lists_pending(self) -> bool:
        return any(ls.param_next is not None for ls in self.links.values())

    def _on_param_request_read(self, ls: LinkState, msg: Any) -> None:
        if msg.param_index >= 0:
            if msg.param_index >= len(self.params):
                log.info("PARAM_REQUEST_READ index %d out of range (%d parameters)", msg.param_index,
                         len(self.params))
                return
            ls.channel.send(self._param_value(self.params.names[msg.param_index], msg.param_index))
            return
        name = _param_name(msg.param_id)
        if name not in self.params:
            log.info("PARAM_REQUEST_READ for unknown parameter %r", name)
            return
        ls.channel.send(self._param_value(name, 65535))

    def _on_param_set(self, ls: LinkState, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if name in self.params and not math.isfinite(msg.param_value):
            # GCS_MAVLINK::handle_param_set: a NaN or infinite value is dropped without an answer
            log.info("PARAM_SET %s = %r ignored (not finite)", name, msg.param_value)
            return
        if name not in self.params:
            log.info("PARAM_SET of unknown parameter %r ignored", name)
            self.statustext(SEV_WARNING, f"Param {name} unknown")
            return
        try:
            old = self.params.get(name)
            new = self.params.set(name, msg.param_value)
            if new != old:
                log.info("parameter %s = %g (was %g, set by sysid %d)", name, new, old, msg.get_srcSystem())
        except ParamError as exc:
            log.warning("PARAM_SET refused: %s", exc)
            self.statustext(SEV_WARNING, f"Param {name}: value refused")
        # ArduPilot answers with the stored value on every link (unchanged when refused)
        self._send_all(self._param_value(name, 65535))

    # -- message dispatch ---------------------------------------------------------------------------------------
    def _dispatch(self, ls: LinkState, msg: Any) -> None:
        """One routing decision per message (MAVLink_routing::check_and_forward, see ``routing.py``): the
        copies for other links leave on their own send path (a link that does not read drops and counts
        them), then the vehicle acts on the message if it is its own. While the vehicle reboots nothing is
        routed or answered, except the simulator's own lock-step advance (time must move to end the reboot)."""
        if self._reboot_done_s is not None:
            if msg.get_type() == "COMMAND_LONG" and msg.command == MAV_CMD_USER_1:
                self._on_command_long(ls, msg)
            return
        active = [link for link in self.links.values() if link.active]
        decision = self.router.check_and_forward(ls, msg, self.sysid, active)
        if decision.forward_to:
            frame = bytes(msg.get_msgbuf())
            for link in decision.forward_to:
                link.channel.forward(frame)
        if not decision.process_locally:
            if msg.get_type() in self._handlers:
                log.debug("%s for sysid %d compid %d not ours (forwarded to %d links)", msg.get_type(),
                          getattr(msg, "target_system", -1), getattr(msg, "target_component", -1),
                          len(decision.forward_to))
            return
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        try:
            handler(ls, msg)
        except Exception:  # noqa: BLE001 - a malformed but CRC-valid message must not stop the vehicle
            log.exception("error while handling %s from sysid %d (ignored)", msg.get_type(), msg.get_srcSystem())

    def _on_setup_signing(self, ls: LinkState, msg: Any) -> None:
        """GCS_MAVLINK::handle_setup_signing: refused while armed; otherwise the key (and initial timestamp)
        takes effect at once on every link, and an all-zero key with timestamp 0 turns signing off. With
        signing on, this message itself was accepted only because it was correctly signed."""
        if self.vehicle.armed:
            self.statustext(SEV_WARNING, "ERROR: Won't setup signing when armed", link=ls)
            return
        key = bytes(msg.secret_key)
        timestamp = int(msg.initial_timestamp)
        if timestamp == 0 and not any(key):
            self.signing_key = None
            for link in self.links.values():
                link.channel.disable_signing()
            log.info("signing disabled by SETUP_SIGNING from sysid %d", msg.get_srcSystem())
            return
        self.signing_key, self._signing_timestamp = key, timestamp
        for link in self.links.values():
            link.channel.enable_signing(key, link.link_id, self.signing_streams, timestamp)
        log.info("signing key set by SETUP_SIGNING from sysid %d", msg.get_srcSystem())

    def _on_heartbeat(self, ls: LinkState, msg: Any) -> None:
        self.vehicle.heartbeat_from(msg.get_srcSystem())

    def _on_ftp(self, ls: LinkState, msg: Any) -> None:
        """MAVFTP is not served: every request gets a NAK at once (FileNotFound for opens, as for a missing
        @PARAM/param.pck), so MAVProxy and QGC fall back to PARAM_REQUEST_LIST without waiting for timeouts."""
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
            reply_op, data = _FTP_ACK, b""
        else:
            reply_op = _FTP_NAK
            data = bytes([_FTP_ERR_FILE_NOT_FOUND if opcode == _FTP_OPEN_FILE_RO else _FTP_ERR_UNKNOWN_COMMAND])
        header = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply_op, len(data), opcode, 0, 0, 0)
        body = (header + data).ljust(251, b"\0")
        ls.channel.send(mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                                       msg.get_srcComponent(), list(body)))

    def _on_timesync(self, ls: LinkState, msg: Any) -> None:
        if msg.tc1 == 0:
            ls.channel.send(mavlink.MAVLink_timesync_message(int(round(self.vehicle.time_s * 1e9)), msg.ts1))

    def _on_set_mode(self, ls: LinkState, msg: Any) -> None:
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.vehicle.set_mode(int(msg.custom_mode), f"SET_MODE from sysid {msg.get_srcSystem()}")
        else:
            log.info("SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED ignored (base_mode %d)", msg.base_mode)

    def _on_target_local(self, ls: LinkState, msg: Any) -> None:
        self.vehicle.set_position_target_local(
            msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)

    def _on_target_global(self, ls: LinkState, msg: Any) -> None:
        guided.set_position_target_global(
            self.vehicle, msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int, msg.alt,
            (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)

    def _on_rc_override(self, ls: LinkState, msg: Any) -> None:
        """GCS_MAVLINK::handle_rc_channels_override: only from SYSID_MYGCS, dropped silently otherwise."""
        if msg.get_srcSystem() != int(self.params.get("SYSID_MYGCS")):
            log.debug("RC_CHANNELS_OVERRIDE from sysid %d ignored (SYSID_MYGCS is %d)", msg.get_srcSystem(),
                      int(self.params.get("SYSID_MYGCS")))
            return
        self.vehicle.rc_override([int(getattr(msg, f"chan{i}_raw", 0) or 0) for i in range(1, 19)])

    def _on_request_data_stream(self, ls: LinkState, msg: Any) -> None:
        rate_hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
            groups = list(telemetry.STREAM_GROUPS.values())
        elif msg.req_stream_id in telemetry.STREAM_GROUPS:
            groups = [telemetry.STREAM_GROUPS[msg.req_stream_id]]
        else:
            log.info("REQUEST_DATA_STREAM for unknown stream %d ignored", msg.req_stream_id)
            return
        for group in groups:
            for msg_id in group:
                self._set_interval(ls, msg_id, 1.0 / rate_hz if rate_hz > 0 else None)

    def _set_interval(self, ls: LinkState, msg_id: int, interval_s: float | None) -> None:
        if interval_s is None:
            ls.streams.pop(msg_id, None)
            return
        interval_s = max(interval_s, self.dt_s)
        now = self.sim.time_s
        old = ls.streams.get(msg_id)
        ls.streams[msg_id] = _Stream(interval_s, now + interval_s if old is None else min(old.next_due_s,
                                                                                          now + interval_s))

    # -- commands ---------------------------------------------------------------------------------------------------
    def _on_command_long(self, ls: LinkState, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if msg.command in _LOCATION_COMMANDS:
            # degrees in param5/6 -> degE7 as COMMAND_INT carries them; altitude relative to home
            lat = p[4] * 1e7 if math.isfinite(p[4]) else p[4]
            lon = p[5] * 1e7 if math.isfinite(p[5]) else p[5]
            p = (p[0], p[1], p[2], p[3], lat, lon, p[6])
        self._command(ls, msg, Command(msg.command, p, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, False))

    def _on_command_int(self, ls: LinkState, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(ls, msg, Command(msg.command, p, msg.frame, True))

    def _command(self, ls: LinkState, msg: Any, cmd: Command) -> None:
        handler = _COMMANDS.get(cmd.command)
        if handler is None:
            log.info("command %d from sysid %d not supported", cmd.command, msg.get_srcSystem())
            self._ack(ls, msg, cmd.command, UNSUPPORTED)
            return
        if cmd.command == MAV_CMD_USER_1:
            self._cmd_lockstep(ls, msg, cmd)  # acks itself, after simulating
            return
        result = handler(self, ls, msg, cmd)
        self._ack(ls, msg, cmd.command, result)
        post = self._after_ack
        if post is not None:
            self._after_ack = None
            post()

    def _cmd_arm_disarm(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        p1, p2 = cmd.p[0], cmd.p[1]
        if p1 == 1.0:
            return self.vehicle.arm(force=p2 == FORCE_ARM_MAGIC)
        if p1 == 0.0:
            return self.vehicle.disarm(force=p2 == FORCE_DISARM_MAGIC)
        return UNSUPPORTED

    def _cmd_flight_termination(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        if not cmd.p[0] > 0.5:
            return FAILED
        log.warning("flight termination commanded by sysid %d: motors stopped", msg.get_srcSystem())
        arming.terminate(self.vehicle)
        return ACCEPTED

    def _cmd_set_mode(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        if not math.isfinite(cmd.p[0]) or not math.isfinite(cmd.p[1]):
            return DENIED
        if int(cmd.p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            ok = self.vehicle.set_mode(int(cmd.p[1]), f"DO_SET_MODE from sysid {msg.get_srcSystem()}")
            return ACCEPTED if ok else FAILED
        return DENIED

    def _cmd_takeoff(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        # GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF: DENIED unless the frame is exactly
        # MAV_FRAME_GLOBAL_RELATIVE_ALT (3), not even its _INT twin (6); COMMAND_LONG is given frame 3
        # (mav_frame_for_command_long)
        if cmd.is_int and cmd.frame != mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT:
            return DENIED
        return self.vehicle.takeoff(float(cmd.p[6]))

    def _cmd_land(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        return self.vehicle.land_command()

    def _cmd_rtl(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        return ACCEPTED if self.vehicle.set_mode(Mode.RTL) else FAILED

    def _cmd_loiter_unlim(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        return ACCEPTED if self.vehicle.set_mode(Mode.LOITER) else FAILED

    def _cmd_condition_yaw(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        return self.vehicle.condition_yaw(cmd.p[0], cmd.p[1], cmd.p[2], cmd.p[3])

    def _cmd_reposition(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        flags = int(cmd.p[1]) if math.isfinite(cmd.p[1]) else 0
        change_mode = bool(flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        lat, lon = cmd.p[4], cmd.p[5]
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return DENIED
        # param4 (yaw) is ignored
        return navigation.reposition(self.vehicle, lat, lon, float(cmd.p[6]), cmd.frame, change_mode)

    def _cmd_set_home(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        if cmd.p[0] == 1.0:
            return boot.set_home(self.vehicle, True)
        if cmd.frame not in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT) and cmd.is_int:
            return DENIED
        lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            return DENIED
        return boot.set_home(self.vehicle, False, lat, lon, alt)

    def _cmd_mission_start(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START: first/last item (param1/2) other than 0 → DENIED;
        then set_mode(AUTO), which is allowed disarmed as for DO_SET_MODE (ModeAuto::init's checks run only
        when armed) → ACCEPTED and the mission starts unless already running; a refused mode change → FAILED."""
        if cmd.p[0] != 0.0 or cmd.p[1] != 0.0:
            return DENIED
        if not self.vehicle.set_mode(Mode.AUTO, f"MISSION_START from sysid {msg.get_srcSystem()}"):
            return FAILED
        if not self.vehicle.mission.active:
            self.vehicle.mission.start()
        return ACCEPTED

    def _cmd_change_speed(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """GCS_MAVLINK_Copter::handle_MAV_CMD_DO_CHANGE_SPEED: param2 (m/s) not > 0 → DENIED (Copter gives -1
        and -2 no "keep"/"default" meaning: they are refused too); param1 SPEED_TYPE 0/1 horizontal, 2 climb,
        3 descent, 4 (ENUM_END) DENIED, any other FAILED; then the mode's set_speed_*_cms (FAILED where the mode
        has none)."""
        speed = cmd.p[1]
        if not (math.isfinite(speed) and speed > 0.0):
            return DENIED
        if not math.isfinite(cmd.p[0]):
            return FAILED
        speed_type = int(cmd.p[0])
        if speed_type == mavlink.SPEED_TYPE_ENUM_END:
            return DENIED
        if speed_type not in (0, 1, 2, 3):
            return FAILED
        return navigation.change_speed(self.vehicle, speed_type, float(speed))

    def _cmd_pause_continue(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """GCS_MAVLINK_Copter::handle_command_pause_continue: (uint8_t)param1 0 pause, 1 resume, else DENIED;
        a mode that cannot → "Failed to pause" / "Failed to resume" and FAILED."""
        p1 = cmd.p[0]
        action = int(p1) & 0xFF if math.isfinite(p1) and 0 <= p1 < 256 else -1
        if action == 0:
            if navigation.pause(self.vehicle):
                return ACCEPTED
            ls.channel.send(mavlink.MAVLink_statustext_message(SEV_INFO, b"Failed to pause", 0, 0))
            return FAILED
        if action == 1:
            if navigation.resume(self.vehicle):
                return ACCEPTED
            ls.channel.send(mavlink.MAVLink_statustext_message(SEV_INFO, b"Failed to resume", 0, 0))
            return FAILED
        return DENIED

    def _cmd_set_mission_current(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        if not math.isfinite(cmd.p[0]):
            return DENIED
        return ACCEPTED if self.vehicle.mission.set_current(int(cmd.p[0])) else FAILED

    def _cmd_set_message_interval(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """GCS_MAVLINK::handle_command_set_message_interval / set_message_interval (GCS_Common.cpp).

        param3 (response target) non-zero → DENIED; an id with no ap_message → DENIED with SITL's STATUSTEXT;
        interval (int32 µs): 0 → the default rate (no stream has one here: off), -1 → off, other negative →
        DENIED, < 1000 → 1 ms, > 60 s → 60 s, else whole milliseconds; a rate above 0.8 × SCHED_LOOP_RATE
        (400 Hz: intervals of 2 ms and less) → DENIED with "Requested rate ... too fast"."""
        msg_id, interval_f = cmd.p[0], cmd.p[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_f)):
            return DENIED
        if cmd.p[2] != 0.0:
            return DENIED
        msg_id = int(msg_id)
        if msg_id not in telemetry.BUILDERS or msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.statustext(SEV_INFO, f"No ap_message for mavlink id ({msg_id})")
            return DENIED
        interval_us = int(max(min(interval_f, 2**31 - 1), -(2**31)))  # C's (int32_t) cast, saturated
        if interval_us == 0 or interval_us == -1:
            self._set_interval(ls, msg_id, None)
            return ACCEPTED
        if interval_us < 0:
            return DENIED
        if interval_us < 1000:
            interval_ms = 1
        elif interval_us > 60_000_000:
            interval_ms = 60_000
        else:
            interval_ms = interval_us // 1000
        # GCS_MAVLINK::cap_message_interval raises a too-short interval to loop period / 800 (as a uint16, so
        # 3 ms at 400 Hz); set_message_interval refuses a request the cap would lengthen: 3 ms passes, 2 ms not
        capped_ms = int(SCHED_LOOP_PERIOD_US / 800.0) if interval_ms * 800 < SCHED_LOOP_PERIOD_US else interval_ms
        if capped_ms > interval_ms:
            self.statustext(SEV_INFO, f"Requested rate for message ID {msg_id} too fast. Increase SCHED_LOOP_RATE")
            return DENIED
        self._set_interval(ls, msg_id, interval_ms * 1e-3)
        return ACCEPTED

    def _cmd_get_message_interval(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if msg_id not in telemetry.BUILDERS:
            return DENIED
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            interval_us = int(HEARTBEAT_PERIOD_S * 1e6)
        else:
            stream = ls.streams.get(msg_id)
            interval_us = -1 if stream is None else int(round(stream.interval_s * 1e6))
        self._after_ack = lambda: ls.channel.send(mavlink.MAVLink_message_interval_message(msg_id, interval_us))
        return ACCEPTED

    def _cmd_request_message(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None:
            return FAILED
        built = builder(self.vehicle)
        if built is not None:
            self._after_ack = lambda: ls.channel.send(built)
        return ACCEPTED

    def _cmd_get_home_position(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """MAV_CMD_GET_HOME_POSITION (410, deprecated but still sent by MAVProxy every few seconds while it has
        no home): GCS_MAVLINK::handle_command_get_home_position sends HOME_POSITION and GPS_GLOBAL_ORIGIN,
        then the ACK says ACCEPTED; FAILED while home is not set."""
        home, origin = telemetry.home_position(self.vehicle), telemetry.gps_global_origin(self.vehicle)
        if home is None:
            return FAILED
        ls.channel.send(home)
        if origin is not None:
            ls.channel.send(origin)
        return ACCEPTED

    def _cmd_autopilot_capabilities(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        built = telemetry.autopilot_version(self.vehicle)
        self._after_ack = lambda: ls.channel.send(built)
        return ACCEPTED

    def _cmd_reboot(self, ls: LinkState, msg: Any, cmd: Command) -> int:
        """GCS_MAVLINK::handle_preflight_reboot (4.6): armed → FAILED, no STATUSTEXT, unless param6 (COMMAND_INT
        y) is 20190226; param1 other than 1 (reboot) or 3 (reboot to the bootloader: SITL just reboots) →
        UNSUPPORTED (a shutdown, 2, included); else the ACK ACCEPTED goes to the sender and the vehicle
        reboots (``_reboot``)."""
        forced = math.isfinite(cmd.p[5]) and int(cmd.p[5]) == MAGIC_FORCE_REBOOT
        if self.vehicle.armed and not forced:
            return FAILED
        if cmd.p[0] not in (1.0, 3.0):
            return UNSUPPORTED
        sysid = msg.get_srcSystem()
        self._after_ack = lambda: self._reboot(sysid)
        return ACCEPTED

    def _reboot(self, by_sysid: int) -> None:
        """The vehicle reboots: its ACK leaves first, then every link is silent for REBOOT_SILENT_S simulated
        seconds (no HEARTBEAT, no telemetry, input dropped); the autopilot's RAM is gone: its clock, home,
        streams, parameter-list queues, mission transfers, routes (Vehicle.reboot has the vehicle's part).
        Parameters and the stored mission persist. The process and its sockets stay up."""
        log.warning("reboot commanded by sysid %d: the vehicle restarts (links silent for %.1f s)", by_sysid,
                    REBOOT_SILENT_S)
        self._flush()  # the ACK (and anything queued before it) goes out before the silence
        boot.reboot(self.vehicle)
        self.router = Router()
        for ls in self.links.values():
            ls.active = False
            ls.streams.clear()
            ls.param_next = None
            self.mission.forget_channel(ls, "the vehicle rebooted")
        self._reboot_done_s = self.sim.time_s + REBOOT_SILENT_S

    def _finish_reboot(self, now_s: float) -> None:
        self._reboot_done_s = None
        self._next_tick_s = now_s
        self._next_heartbeat_s = now_s
        self._next_timesync_s = now_s + TIMESYNC_PERIOD_S
        log.info("reboot complete: autopilot clock at %.1f s", self.vehicle.time_s)
        boot.boot_messages(self.vehicle)

    def _cmd_lockstep(self, ls: LinkState, msg: Any, cmd: Command) -> None:
        seconds = cmd.p[0]
        if not self.lockstep:
            log.info("MAV_CMD_USER_1 (lock-step advance) refused: sim-bridge runs without --lockstep")
            self._ack(ls, msg, cmd.command, UNSUPPORTED)
            return
        if not math.isfinite(seconds) or seconds < 0 or seconds > MAX_LOCKSTEP_ADVANCE_S:
            log.warning("lock-step advance of %r s refused (0..%g s)", seconds, MAX_LOCKSTEP_ADVANCE_S)
            self._ack(ls, msg, cmd.command, DENIED)
            return
        self._run_until(self._steps + int(round(seconds / self.dt_s)))
        self._ack(ls, msg, cmd.command, ACCEPTED if not self._stopping else FAILED)

    # -- time ---------------------------------------------------------------------------------------------------------
    def _next_event_s(self) -> float:
        if self._reboot_done_s is not None:
            return self._reboot_done_s
        t = min(self._next_tick_s, self._next_heartbeat_s, self._next_timesync_s)
        for ls in self.links.values():
            for s in ls.streams.values():
                if s.next_due_s < t:
                    t = s.next_due_s
        return t

    def _run_until(self, target_steps: int) -> None:
        """Simulate up to step ``target_steps``, sending telemetry as it falls due."""
        eps = 1e-9
        while self._steps < target_steps and not self._stopping:
            now_s = self._steps * self.dt_s
            self._service_events(now_s)
            next_s = self._next_event_s()
            k = max(1, int(math.ceil((next_s - now_s) / self.dt_s - eps)))
            k = min(k, target_steps - self._steps)
            self.sim.step(k)
            self._steps += k
            self._flush(LOCKSTEP_FLUSH_BYTES if self.lockstep else 0)
        if not self._stopping:
            self._service_events(self._steps * self.dt_s)
        self._flush()

    def _service_events(self, now_s: float) -> None:
        eps = 1e-9
        if self._reboot_done_s is not None:
            if now_s + eps < self._reboot_done_s:
                return
            self._finish_reboot(now_s)
        v = self.vehicle
        if now_s + eps >= self._next_tick_s:
            v.update()
            self.mission.update()
            self._next_tick_s = now_s + VEHICLE_TICK_S
        if now_s + eps >= self._next_heartbeat_s:
            self._send_all(telemetry.heartbeat(v))
            self._next_heartbeat_s += HEARTBEAT_PERIOD_S
            if self._next_heartbeat_s <= now_s:
                self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
        if now_s + eps >= self._next_timesync_s:
            self._send_all(telemetry.timesync_request(v))
            self._next_timesync_s = now_s + TIMESYNC_PERIOD_S
        cache: dict[int, Any] = {}
        for ls in list(self.links.values()):
            for msg_id, s in ls.streams.items():
                if now_s + eps < s.next_due_s:
                    continue
                s.next_due_s += s.interval_s
                if s.next_due_s <= now_s:
                    s.next_due_s = now_s + s.interval_s
                if msg_id not in cache:
                    cache[msg_id] = telemetry.BUILDERS[msg_id](v)
                built = cache[msg_id]
                if built is not None:
                    ls.channel.send(built)

    def _announce_to_silent_udpout(self) -> None:
        """Lock-step only: a udpout peer that has not spoken yet may have missed our first HEARTBEAT and
        cannot reach us before it hears one; repeat it (about twice a wall second) until it answers."""
        for ep in self.endpoints:
            if isinstance(ep, UdpOutEndpoint) and not ep.heard and self._reboot_done_s is None:
                ls = self.links.get(id(ep.peer))
                if ls is not None:
                    ls.channel.send(telemetry.heartbeat(self.vehicle))
                    ep.peer.flush()

    def run(self) -> None:
        """Serve until stop() or a signal."""
        if self.lockstep:
            log.info("lock-step: simulated time advances only on MAV_CMD_USER_1 (param1 = seconds)")
            self._service_events(self._steps * self.dt_s)
            while not self._stopping:
                self._poll(0.005 if self._param_lists_pending() else 0.5)
                self._housekeeping()
                self._announce_to_silent_udpout()
            return
        log.info("running at %gx real time", self.speedup)
        wall0 = time.monotonic()
        steps0 = self._steps
        last_housekeeping = wall0
        while not self._stopping:
            now = time.monotonic()
            target = steps0 + int((now - wall0) * self.speedup / self.dt_s)
            behind_steps = target - self._steps
            if behind_steps > 0:
                if behind_steps * self.dt_s > MAX_REALTIME_LAG_S * self.speedup:
                    if not self._lag_warned:
                        log.warning("cannot keep up with %gx real time; running as fast as possible", self.speedup)
                        self._lag_warned = True
                    wall0, steps0 = now, self._steps
                    target = self._steps + MAX_CHUNK_STEPS
                # bounded chunk: about 5 ms of wall time at the nominal speed-up, never more than
                # MAX_CHUNK_STEPS, so the sockets are polled often whatever the speed-up
                chunk = min(MAX_CHUNK_STEPS, max(1, int(0.005 * self.speedup / self.dt_s) + 1))
                chunk_end = min(target, self._steps + chunk)
                self._run_until(chunk_end)
                self._poll(0.0)
            else:
                wait_s = ((self._steps + 1 - steps0) * self.dt_s / self.speedup) - (now - wall0)
                self._poll(min(max(wait_s, 0.0), 0.05))
            if now - last_housekeeping > 1.0:
                last_housekeeping = now
                self._housekeeping()


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


_COMMANDS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: Server._cmd_arm_disarm,
    mavlink.MAV_CMD_DO_SET_MODE: Server._cmd_set_mode,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION: Server._cmd_flight_termination,
    mavlink.MAV_CMD_NAV_TAKEOFF: Server._cmd_takeoff,
    mavlink.MAV_CMD_NAV_LAND: Server._cmd_land,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: Server._cmd_rtl,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: Server._cmd_loiter_unlim,
    mavlink.MAV_CMD_DO_REPOSITION: Server._cmd_reposition,
    mavlink.MAV_CMD_CONDITION_YAW: Server._cmd_condition_yaw,
    mavlink.MAV_CMD_DO_SET_HOME: Server._cmd_set_home,
    mavlink.MAV_CMD_MISSION_START: Server._cmd_mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: Server._cmd_set_mission_current,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: Server._cmd_change_speed,
    mavlink.MAV_CMD_DO_PAUSE_CONTINUE: Server._cmd_pause_continue,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: Server._cmd_set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: Server._cmd_get_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: Server._cmd_request_message,
    mavlink.MAV_CMD_GET_HOME_POSITION: Server._cmd_get_home_position,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Server._cmd_autopilot_capabilities,
    mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: Server._cmd_reboot,
    MAV_CMD_USER_1: Server._cmd_lockstep,
}
