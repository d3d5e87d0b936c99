"""`supervisor run`: wires link, telemetry, vehicle, executor, control socket and sd_notify into one asyncio
process. Logs go to stdout (journald). SIGTERM/SIGINT stop commanding, log, and exit 0.

Imports only numpy, pymavlink, yaml and this project's daemon modules — never torch, SB3, gymnasium,
numba or sim_bridge (a test checks ``sys.modules``).
"""

from __future__ import annotations

import asyncio
import gc
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any

from supervisor.config import Config
from supervisor.control import REQUESTS as CONTROL_REQUESTS
from supervisor.control import ControlError, ControlServer
from supervisor.flight import Executor, load_policy
from supervisor.link import LinkError, MavLink, load_signing_key
from supervisor.notify import Notifier
from supervisor.policy import NumpyPolicy
from supervisor.telemetry import Telemetry
from supervisor.vehicle import CommandError, Vehicle

log = logging.getLogger("supervisor.daemon")


# how soon a message rate the autopilot refused (or never acknowledged) is asked for again
STREAM_RETRY_S = 10.0
STREAM_RETRY_UNANSWERED_S = 2.0


class StartupError(RuntimeError):
    """The daemon cannot start (bad policy, key, socket...); the message is the one line the CLI prints."""


def setup_logging(level: str = "info") -> None:
    """Plain lines on stdout; journald adds the time stamp, so we add only a relative one when on a TTY."""
    fmt = "%(levelname)s %(name)s: %(message)s"
    if sys.stdout.isatty():
        fmt = "%(asctime)s " + fmt
    logging.basicConfig(level=getattr(logging, level.upper()), format=fmt, stream=sys.stdout, force=True)


class Daemon:
    """:param config: the validated configuration.
    :param no_policy: fly the plain legs even when a policy is configured.
    :param notifier: sd_notify sender (default: from the environment)."""

    def __init__(self, config: Config, no_policy: bool = False, notifier: Notifier | None = None) -> None:
        self.config = config
        self.no_policy = no_policy
        self.notifier = notifier or Notifier()
        self.policy: NumpyPolicy | None = None
        self.contract = config.contract()
        self._stop = asyncio.Event()
        self._stop_reason = ""
        self._tasks: list[asyncio.Task[Any]] = []
        self._streams_requested_at = 0.0
        self._streams_ok = False
        self.started_at = time.monotonic()

    # -- start-up checks that refuse with a clear message --------------------------------------------------
    def load_static(self) -> None:
        """Policy and signing key: problems here stop the daemon before it touches the link."""
        from supervisor.policy import ContractError

        path = self.config.policy["path"]
        if path and not self.no_policy:
            try:
                self.policy = load_policy(path, self.config)
            except ContractError as exc:
                raise StartupError(f"policy refused: {exc}") from None
            self.contract = self.policy.contract
            # the gains themselves are compared with the autopilot's at preflight, which lists those that differ
            gains = self.policy.metadata.gains
            log.info("policy %s loaded: box %.1f m, scaling %.3f, f_RL %.2f Hz, %s", path,
                     self.contract.bounding_box_m, self.contract.scaling_factor, 1.0 / self.contract.action_period_s,
                     f"{len(gains)} trained gains (compared at preflight)" if gains else "no trained gains recorded")
        elif path:
            log.info("policy %s ignored (--no-policy): flying the plain legs", path)
        else:
            log.info("no policy configured: flying the plain legs (PID-only baseline)")
        self.signing_key = None
        key_file = self.config.link["signing_key_file"]
        if key_file:
            try:
                self.signing_key = load_signing_key(key_file)
            except LinkError as exc:
                raise StartupError(f"signing refused: {exc}") from None

    # -- run ------------------------------------------------------------------------------------------------
    async def run(self) -> int:
        self.load_static()
        # the I/O thread hands each datagram to this loop; a short GIL switch interval bounds that hand-over
        sys.setswitchinterval(0.0005)
        loop = asyncio.get_running_loop()
        lcfg = self.config.link
        self.telemetry = Telemetry(target_system=lcfg["target_system"], target_component=lcfg["target_component"])
        try:
            self.link = MavLink(lcfg["url"], source_system=lcfg["sysid"], signing_key=self.signing_key,
                                reconnect_after_s=lcfg["reconnect_after_s"],
                                max_backoff_s=lcfg["reconnect_max_backoff_s"],
                                autopilot=(lcfg["target_system"], lcfg["target_component"]))
        except LinkError as exc:
            raise StartupError(f"link refused: {exc}") from None
        fcfg = self.config.flight
        self.vehicle = Vehicle(self.link, self.telemetry, command_timeout_s=fcfg["command_timeout_s"],
                               command_retries=fcfg["command_retries"])
        self.executor = Executor(self.config, self.vehicle, None if self.no_policy else self.policy, self.contract,
                                 mission_loader=self.download_mission, on_state=self.notifier.status)
        self.vehicle.add_listener(self._log_statustext)
        self.control = ControlServer(self.config.control["socket"], self.handle_request, requests=CONTROL_REQUESTS)
        try:
            await self.control.start()
        except ControlError as exc:  # names the socket itself
            raise StartupError(f"control socket {exc}") from None
        except (OSError, RuntimeError) as exc:
            raise StartupError(f"control socket {self.config.control['socket']}: {exc}") from None
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self.request_stop, sig.name)
        # SIGHUP's default would kill the daemon mid-flight without stopping cleanly (and systemd would not
        # restart it): the configuration is read once, so say how to load a new one instead
        loop.add_signal_handler(signal.SIGHUP, lambda: log.warning(
            "SIGHUP ignored: the configuration is read at start; restart the service (on the ground) to reload"))
        self.link.start(self.vehicle.dispatch, loop)
        log.info("supervisor running: link %s (sysid %d, compid %d%s), control %s", lcfg["url"], lcfg["sysid"],
                 self.link.source_component, ", signed" if self.signing_key else "",
                 self.config.control["socket"])
        self._tasks = [loop.create_task(self._heartbeat_loop(), name="heartbeat"),
                       loop.create_task(self._streams_loop(), name="streams"),
                       loop.create_task(self._watchdog_loop(), name="watchdog")]
        # everything built so far lives as long as the daemon: keep the cyclic GC from rescanning it mid-flight
        gc.collect()
        gc.freeze()
        self.ready_after_s = time.monotonic() - self.started_at
        self.notifier.ready("waiting for the autopilot")
        print(f"supervisor ready after {self.ready_after_s:.3f} s", flush=True)
        await self._stop.wait()
        await self._shutdown()
        return 0

    @staticmethod
    def _log_statustext(msg: Any, _t_rx: float) -> None:
        if msg.get_type() == "STATUSTEXT":
            level = logging.WARNING if msg.severity <= 4 else logging.INFO
            log.log(level, "autopilot: %s", msg.text)

    def request_stop(self, reason: str = "stop requested") -> None:
        if not self._stop.is_set():
            log.info("%s: stopping", reason)
            self._stop_reason = reason
            self._stop.set()

    async def _shutdown(self) -> None:
        self.notifier.stopping()
        await self.executor.shutdown(self._stop_reason or "stop")
        pending = set(self._tasks)
        while pending:  # cancel until they are gone (a cancel racing a completion can be absorbed)
            for task in pending:
                task.cancel()
            _, pending = await asyncio.wait(pending, timeout=0.5)
        await self.control.close()
        self.link.close()
        self.notifier.close()
        log.info("supervisor stopped (%s); commanding stopped, %d setpoints sent in total",
                 self._stop_reason or "stop", self.vehicle.setpoints_sent)

    # -- background loops -----------------------------------------------------------------------------------
    async def _heartbeat_loop(self) -> None:
        while True:
            self.vehicle.send_heartbeat()
            await asyncio.sleep(1.0)

    async def _streams_loop(self) -> None:
        """Ask for the message rates the daemon needs whenever the autopilot (re)appears, and check the ACKs.

        Each message is asked for on its own: one the autopilot refuses does not keep the others from being
        asked, is named in the log once (not at every retry), and is asked again after ``STREAM_RETRY_S`` (a
        command that went unanswered after ``STREAM_RETRY_UNANSWERED_S``)."""
        t = self.telemetry
        rate = self.config.link["telemetry_rate_hz"]
        hb_timeout = self.config.link["heartbeat_timeout_s"]
        # MISSION_CURRENT's total tells the executor when the mission on the autopilot is cleared or replaced,
        # POSITION_TARGET_LOCAL_NED (sent in GUIDED only) when another controller changed the GUIDED target:
        # at the telemetry rate, so its report comes before our next setpoint would overwrite it
        # RC_CHANNELS tells preflight whether a pilot's throttle stick could hold a LOITER
        streams = {"LOCAL_POSITION_NED": rate, "ATTITUDE": rate, "EXTENDED_SYS_STATE": 2.0, "HOME_POSITION": 0.5,
                   "MISSION_CURRENT": 2.0, "POSITION_TARGET_LOCAL_NED": rate, "RC_CHANNELS": 2.0}
        retry_at: dict[str, float] = {}  # message -> when to ask (again); absent = set
        logged: dict[str, str] = {}  # message -> the refusal already logged
        seen_alive = False
        while True:
            alive = t.heartbeat_fresh(hb_timeout)
            now = time.monotonic()
            if alive and (not seen_alive
                          or (not t.state_fresh(2.0) and now - self._streams_requested_at > 5.0)):
                retry_at = dict.fromkeys(streams, 0.0)  # the autopilot (re)appeared: ask for everything
                self._streams_ok = False  # (status said "ok" from the last autopilot until these are answered)
            seen_alive = alive
            due = [name for name, at in retry_at.items() if at <= now] if alive else []
            if due:
                self._streams_requested_at = now
                for name in due:
                    try:
                        await self.vehicle.set_message_interval(name, streams[name])
                    except CommandError as exc:
                        unanswered = "no COMMAND_ACK" in str(exc)
                        retry_at[name] = time.monotonic() + (STREAM_RETRY_UNANSWERED_S if unanswered
                                                             else STREAM_RETRY_S)
                        if logged.get(name) != str(exc):
                            logged[name] = str(exc)
                            log.warning("message rate refused: %s (asked again every %.0f s)", exc,
                                        STREAM_RETRY_UNANSWERED_S if unanswered else STREAM_RETRY_S)
                        continue
                    del retry_at[name]
                    if logged.pop(name, None) is not None:
                        log.info("message rate for %s now accepted", name)
                self._streams_ok = not retry_at
                if self._streams_ok:
                    log.info("message rates set: LOCAL_POSITION_NED and ATTITUDE at %.0f Hz", rate)
            await asyncio.sleep(0.25)

    async def _watchdog_loop(self) -> None:
        interval = self.notifier.watchdog_interval_s or 5.0
        hb_timeout_s = self.config.link["heartbeat_timeout_s"]
        last_status = ""
        while True:
            # the loop itself answering is what the watchdog proves; a hung loop stops these pings
            self.notifier.watchdog()
            st = self.executor.status()
            line = (f"{st['state']} leg {st['leg']}/{st['legs']}, mode {st['mode']}, "
                    f"link {'ok' if st['link_age_s'] is not None and st['link_age_s'] < hb_timeout_s else 'down'}")
            if line != last_status:
                self.notifier.status(line)
                last_status = line
            await asyncio.sleep(min(interval, 1.0))

    # -- mission --------------------------------------------------------------------------------------------
    async def download_mission(self, timeout_s: float) -> Any:
        """The autopilot's mission (``Vehicle.download_mission``: on the event loop, no thread; cancelling this
        ends the transfer at once), giving up after ``timeout_s``."""
        mission = await self.vehicle.download_mission(timeout_s)
        log.info("mission downloaded: %d items", len(mission.items))
        return mission

    # -- control socket -------------------------------------------------------------------------------------
    async def handle_request(self, request: dict[str, Any]) -> dict[str, Any]:
        cmd = request["cmd"]
        ex = self.executor
        if cmd == "status":
            st = ex.status()
            st["link"] = {"url": self.link.url, "connected": self.link.stats.connected,
                          "rx_messages": self.link.stats.rx_messages, "rx_bad": self.link.stats.rx_bad,
                          "rx_rejected_unsigned": self.link.stats.rx_rejected_unsigned,
                          "rx_foreign": self.link.stats.rx_foreign, "rx_unpinned": self.link.stats.rx_unpinned,
                          "peer": self.link.stats.peer or None,
                          "reconnects": max(self.link.stats.connects - 1, 0),
                          "last_error": self.link.stats.last_error, "streams_ok": self._streams_ok,
                          "streams_refused": dict(self.vehicle.interval_errors)}
            st["events"] = list(ex.events[-5:])
            return {"ok": True, "status": st}
        if cmd == "fly":
            try:
                # a JSON bool: the control server refuses anything else (check_request)
                return {"ok": True, "message": ex.request_fly(no_policy=request.get("no_policy", False) is True)}
            except RuntimeError as exc:
                return {"ok": False, "error": str(exc)}
        try:
            if cmd == "abort":
                return {"ok": True, "message": await ex.request_abort(str(request.get("reason") or "operator abort"))}
            if cmd == "land":
                return {"ok": True, "message": await ex.request_land()}
        except CommandError as exc:  # the autopilot refused (or never acknowledged) the mode asked for
            return {"ok": False, "error": str(exc)}
        return {"ok": False, "error": f"unknown command {cmd!r} (expected status, fly, abort or land)"}


def run(config: Config, no_policy: bool = False) -> int:
    """Run the daemon until SIGTERM/SIGINT. Returns the process exit code."""
    setup_logging(config.log["level"])
    Path(config.log["flight_dir"]).mkdir(parents=True, exist_ok=True)
    daemon = Daemon(config, no_policy=no_policy)
    try:
        return asyncio.run(daemon.run())
    except StartupError as exc:  # one line, on stderr (journald keeps it too): not a log line as well
        print(f"supervisor: {exc}", file=sys.stderr)
        return 2
