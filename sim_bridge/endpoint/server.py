"""The endpoint process: sockets, the dispatch of each message to its room, and what goes out to the links.

One thread, one ``selectors`` loop; the time loop is ``timeloop.py``, commands ``commands.py``, parameters
``param_protocol.py``, the other messages ``messages.py``, reboot and lock-step ``lockstep_reboot.py``, missions
``mission_server.py``, the vehicle ``vehicle.py``.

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
from collections.abc import Iterable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.signing import KEY_LEN, SigningStreams
from sim_bridge.endpoint import boot, commands, messages, param_protocol, telemetry, timeloop
from sim_bridge.endpoint.boot import BootSchedule
from sim_bridge.endpoint.codec import Channel
from sim_bridge.endpoint.geo import GeoOrigin
from sim_bridge.endpoint.links import LinkState, Stream
from sim_bridge.endpoint.lockstep_reboot import MAV_CMD_USER_1
from sim_bridge.endpoint.lograte import RepeatLimiter
from sim_bridge.endpoint.mission_server import MissionServer
from sim_bridge.endpoint.mission_transfer import TransferClock
from sim_bridge.endpoint.params import WIND_PARAMS, ParamTable
from sim_bridge.endpoint.routing import NEVER_FORWARDED, Router
from sim_bridge.endpoint.timeloop import TIMESYNC_PERIOD_S
from sim_bridge.endpoint.transport import Endpoint, Peer, UdpOutEndpoint, UdpPeer, open_endpoint
from sim_bridge.endpoint.vehicle import Vehicle, VehicleEvents

log = logging.getLogger("sim_bridge.endpoint")

STATUSTEXT_LEN = 50
DEFAULT_HOME = GeoOrigin.from_degrees(-35.363262, 149.165237, 584.0)  # ArduPilot SITL's CMAC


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
        self.signing_timestamp: int | None = None  # SETUP_SIGNING's initial_timestamp for links opened later
        self._links_opened = 0  # a link's signing link id: ArduPilot uses the channel number
        self.router: Router[LinkState] = Router()
        self.endpoints: list[Endpoint] = []
        self.selector = selectors.DefaultSelector()
        self.stopping = False
        self._statustext_id = 0
        self.ready = False  # parameter callbacks act only once construction is done
        self.params = ParamTable(sim, on_change=lambda name, value: param_protocol.param_changed(self, name, value))
        self.vehicle = Vehicle(sim, self.params, home, VehicleEvents(self.statustext, self.broadcast_named), boot)
        self.mission = MissionServer(self.vehicle, self.send, self.statustext,
                                     TransferClock(lambda: self.sim.time_s, lockstep))
        if param_overrides:
            self.params.set_many(param_overrides)
        param_protocol.apply_wind(self, log_it=bool(param_overrides and WIND_PARAMS & set(param_overrides)))
        self.ready = True
        self.steps = int(round(sim.time_s / self.dt_s))
        self.next_tick_s = 0.0
        self.next_heartbeat_s = 0.0
        self.next_timesync_s = TIMESYNC_PERIOD_S
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self.lag_warned = False
        self.after_ack: Any = None  # a reply that must follow the COMMAND_ACK (REQUEST_MESSAGE ...)
        self.reboot_done_s: float | None = None  # simulated time a reboot's silence ends, None when running
        self._log_limiter: RepeatLimiter | None = None
        self._handlers = messages.handler_table(self)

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
        self.flush()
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

    def housekeeping(self) -> None:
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
            self.stopping = True

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)

    def stop(self) -> None:
        """Ask the loop to return (thread-safe enough: a flag and a wake-up byte)."""
        self.stopping = True
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _on_connect(self, peer: Peer) -> None:
        ls = LinkState(Channel(peer, self.sysid, datagrams=isinstance(peer, UdpPeer)), link_id=self._links_opened % 256)
        self._links_opened += 1
        if self.signing_key is not None:
            ls.channel.enable_signing(self.signing_key, ls.link_id, self.signing_streams, self.signing_timestamp)
        self.links[id(peer)] = ls
        # a HEARTBEAT right away, so a client sees the vehicle even while lock-stepped time stands still
        if self.reboot_done_s is None:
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
            if msg.get_msgId() not in NEVER_FORWARDED and self.reboot_done_s is None:
                ls.active = True
            self.dispatch(ls, msg)
        return sum(1 for m in msgs if m.get_signed()) if ls.channel.signing else len(msgs)

    def poll(self, timeout_s: float) -> None:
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
        param_protocol.send_param_lists(self)
        self.flush()

    def flush(self, min_bytes: int = 0) -> None:
        """Write every peer's queued output of at least ``min_bytes`` (after each physics chunk in real time,
        after handling input, and in lock-step at the end of an advance or when much has piled up)."""
        for ep in self.endpoints:
            for peer in ep.all_peers():
                if peer.pending_bytes > min_bytes or (min_bytes == 0 and peer.pending_bytes):
                    peer.flush()

    # -- sending -----------------------------------------------------------------------------------------------
    def send(self, ls: LinkState, msg: Any) -> None:
        ls.channel.send(msg)

    def send_all(self, msg: Any) -> None:
        for ls in list(self.links.values()):
            ls.channel.send(msg)

    def statustext(self, severity: int, text: str, link: LinkState | None = None) -> None:
        """STATUSTEXT to every link, or to ``link`` only (MAVLink 2 chunking for texts over 50 characters)."""
        log.debug("STATUSTEXT %d %s", severity, text)
        send = self.send_all if link is None else link.channel.send
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            send(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            send(mavlink.MAVLink_statustext_message(severity, chunk, self._statustext_id, seq))

    def broadcast_named(self, what: str) -> None:
        if what.startswith("MISSION_ITEM_REACHED:"):
            self.send_all(mavlink.MAVLink_mission_item_reached_message(int(what.split(":", 1)[1])))
            return
        builder = {"HEARTBEAT": telemetry.heartbeat, "HOME_POSITION": telemetry.home_position,
                   "GPS_GLOBAL_ORIGIN": telemetry.gps_global_origin,
                   "MISSION_CURRENT": telemetry.mission_current}[what]
        msg = builder(self.vehicle)
        if msg is not None:
            self.send_all(msg)

    def ack(self, ls: LinkState, msg: Any, command: int, result: int) -> None:
        ls.channel.send(mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                            msg.get_srcComponent()))

    # -- parameters and wind ------------------------------------------------------------------------------------

    # -- message dispatch ---------------------------------------------------------------------------------------
    def dispatch(self, ls: LinkState, msg: Any) -> None:
        """One routing decision per message (MAVLink_routing::check_and_forward, see ``routing.py``): the
        copies for other links leave on their own send path (a link that does not read drops and counts
        them), then the vehicle acts on the message if it is its own. While the vehicle reboots nothing is
        routed or answered, except the simulator's own lock-step advance (time must move to end the reboot)."""
        if self.reboot_done_s is not None:
            if msg.get_type() == "COMMAND_LONG" and msg.command == MAV_CMD_USER_1:
                commands.on_command_long(self, ls, msg)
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

    def set_interval(self, ls: LinkState, msg_id: int, interval_s: float | None) -> None:
        if interval_s is None:
            ls.streams.pop(msg_id, None)
            return
        interval_s = max(interval_s, self.dt_s)
        now = self.sim.time_s
        old = ls.streams.get(msg_id)
        ls.streams[msg_id] = Stream(interval_s, now + interval_s if old is None else min(old.next_due_s,
                                                                                          now + interval_s))

    # -- commands ---------------------------------------------------------------------------------------------------

    # -- time ---------------------------------------------------------------------------------------------------------

    def run(self) -> None:
        """Serve until stop() or a signal (``timeloop.run``)."""
        timeloop.run(self)
