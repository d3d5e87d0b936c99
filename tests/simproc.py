"""A real `sim-bridge` process for tests, on free loopback ports, plus deadline-bound wait helpers.

Usage::

    from tests.simproc import SimBridge, recv_match_deadline

    with SimBridge(lockstep=True, seed=1) as sim:
        conn = sim.connect()                       # has already seen the vehicle's HEARTBEAT
        msgs = sim.advance(conn, 2.0)              # lock-step: simulate 2 s; the telemetry of those 2 s
        hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]

Every wait has a deadline; every timeout error names what was awaited and carries the tail of the
sim-bridge stderr log, so a failing test says why.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from tests.forkproc import ForkedMain, exec_wanted

REPO_ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = "127.0.0.1"
READY_PREFIX = "sim-bridge ready"
MAV_CMD_USER_1 = 31010  # lock-step: param1 = simulated seconds to advance
_LOG_TAIL_CHARS = 4000


def _warm_sim_bridge() -> None:
    """Load every kernel a starting sim-bridge loads (from numba's on-disk cache), once per test process."""
    import sim_bridge.endpoint.server  # noqa: F401
    from sim_bridge.core import BatchSim

    sim = BatchSim(1)
    sim.reset(airborne=True)
    sim.step(2)


class SimBridgeError(AssertionError):
    """The sim-bridge process did not do what a test waited for (carries its stderr tail)."""


def free_port(kind: str = "tcp") -> int:
    """A port on 127.0.0.1 that is free right now for the given socket kind.

    :param kind: "tcp" or "udp".
    """
    sock_type = socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, sock_type) as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str, poll_s: float = 0.02) -> Any:
    """Poll ``predicate`` until it returns something truthy; return that value.

    :param predicate: called repeatedly; exceptions propagate.
    :param timeout_s: deadline in wall seconds.
    :param what: description of the awaited condition, used in the timeout message.
    :param poll_s: pause between polls (the wait is bounded by the deadline, never open-ended).
    :raises TimeoutError: naming ``what`` when the deadline passes.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise TimeoutError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        time.sleep(poll_s)


def _log_tail_for(conn: Any) -> str:
    sim = getattr(conn, "_simbridge", None)
    return sim.log_tail() if sim is not None else ""


def recv_match_deadline(
    conn: Any,
    type: str | Sequence[str],  # noqa: A002 - mirrors pymavlink's recv_match(type=...)
    timeout_s: float,
    condition: Callable[[Any], bool] | None = None,
) -> Any:
    """The next message of ``type`` (name or list of names) for which ``condition(msg)`` holds.

    :param conn: a pymavlink connection.
    :param type: message type name(s), e.g. "COMMAND_ACK" or ["MISSION_REQUEST", "MISSION_REQUEST_INT"].
    :param timeout_s: deadline in wall seconds.
    :param condition: optional predicate on the message; non-matching messages are skipped.
    :raises SimBridgeError: on timeout, naming the type, the last non-matching message of that type and
        the sim-bridge log tail (when the connection came from :meth:`SimBridge.connect`).
    """
    types = [type] if isinstance(type, str) else list(type)
    deadline = time.monotonic() + timeout_s
    last_rejected = None
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        msg = conn.recv_match(type=types, blocking=True, timeout=min(remaining, 0.2))
        if msg is None:
            continue
        if condition is None or condition(msg):
            return msg
        last_rejected = msg
    detail = f"; last {types} seen that did not match: {last_rejected}" if last_rejected is not None else ""
    tail = _log_tail_for(conn)
    raise SimBridgeError(
        f"timed out after {timeout_s:.1f} s waiting for {types}"
        + (" matching the condition" if condition is not None else "")
        + detail
        + (f"\n--- sim-bridge stderr (tail) ---\n{tail}" if tail else "")
    )


def _mavutil() -> Any:
    """pymavlink's mavutil with MAVLink 2 and the ardupilotmega dialect selected."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    if mavutil.current_dialect != "ardupilotmega" or "v20" not in mavutil.mavlink.__name__:
        mavutil.set_dialect("ardupilotmega")
    return mavutil


def _resolve_listen(spec: str) -> str:
    """A full listen URL: "tcp" / "udpin" / "udpout" get a free loopback port, full URLs pass through."""
    if ":" in spec:
        return spec
    if spec not in ("tcp", "udpin", "udpout"):
        raise ValueError(f"listen kind must be tcp, udpin, udpout or a full URL, got {spec!r}")
    return f"{spec}:{LOOPBACK}:{free_port('tcp' if spec == 'tcp' else 'udp')}"


def client_url_for(listen_url: str) -> str:
    """The URL a client uses to reach a sim-bridge listening on ``listen_url``.

    tcp server → tcp client; sim udpin (it listens) → client udpout; sim udpout (it sends) → client udpin.
    """
    scheme, _, rest = listen_url.partition(":")
    mapping = {"tcp": "tcp", "tcpin": "tcp", "udpin": "udpout", "udp": "udpout", "udpout": "udpin"}
    if scheme not in mapping:
        raise ValueError(f"cannot derive a client URL for {listen_url!r}")
    return f"{mapping[scheme]}:{rest}"


class SimBridge:
    """A real ``sim-bridge`` process as a context manager.

    :param extra_args: further command-line arguments, e.g. ``"--params", "x.parm"``.
    :param listen: listen URL(s) or kinds ("tcp", "udpin", "udpout"; a free loopback port is chosen);
        default one TCP server.
    :param speedup: ``--speedup X`` (simulated time runs X times wall time).
    :param lockstep: ``--lockstep`` (time advances only on MAV_CMD_USER_1, see :meth:`advance`).
    :param seed: ``--seed N``.
    :param wind: ``--wind`` value, e.g. ``"5@90"`` (5 N from 90 deg).
    :param signing_key: 32 bytes: written to a mode-0600 key file passed as ``--signing-key`` (the vehicle
        then refuses unsigned messages; connect with ``connect(signing_key=...)``).
    :param ready_timeout_s: deadline for the ``sim-bridge ready`` line.
    :param stop_timeout_s: deadline for a clean exit 0 after SIGTERM.
    :param exec: start the process by exec (``python -m sim_bridge.cli``) rather than forked from this warm test
        process (tests/forkproc.py).
    """

    def __init__(
        self,
        *extra_args: str,
        listen: str | Iterable[str] | None = None,
        speedup: float | None = None,
        lockstep: bool = False,
        seed: int = 0,
        wind: str | None = None,
        signing_key: bytes | None = None,
        ready_timeout_s: float = 30.0,
        stop_timeout_s: float = 20.0,
        exec: bool = False,
    ) -> None:
        if speedup is not None and lockstep:
            raise ValueError("choose speedup or lockstep, not both")
        specs = ["tcp"] if listen is None else ([listen] if isinstance(listen, str) else list(listen))
        if not specs:
            raise ValueError("at least one listen endpoint is needed")
        self.endpoints: list[str] = [_resolve_listen(s) for s in specs]
        self.extra_args = [str(a) for a in extra_args]
        self.speedup = speedup
        self.lockstep = lockstep
        self.seed = seed
        self.wind = wind
        self.signing_key = signing_key
        self._key_dir: Any = None
        self.ready_timeout_s = ready_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.exec = exec
        self.proc: subprocess.Popen[bytes] | None = None
        self.ready_line: str | None = None
        self.returncode: int | None = None
        self._log_file: Any = None
        self.log_path: Path | None = None
        self._connections: list[Any] = []

    # --- process ---------------------------------------------------------------------------------------
    def command(self) -> list[str]:
        """The full command line the process is started with."""
        cmd = [sys.executable, "-m", "sim_bridge.cli"]
        for url in self.endpoints:
            cmd += ["--listen", url]
        if self.speedup is not None:
            cmd += ["--speedup", repr(float(self.speedup))]
        if self.lockstep:
            cmd += ["--lockstep"]
        cmd += ["--seed", str(self.seed)]
        if self.wind is not None:
            cmd += ["--wind", self.wind]
        if self.signing_key is not None:
            cmd += ["--signing-key", str(self._key_path())]
        return cmd + self.extra_args

    def _key_path(self) -> Path:
        if self._key_dir is None:
            self._key_dir = tempfile.TemporaryDirectory(prefix="sim-bridge-key-")
        path = Path(self._key_dir.name) / "signing.key"
        if not path.exists():
            assert self.signing_key is not None
            path.write_bytes(self.signing_key)
            path.chmod(0o600)
        return path

    def start(self) -> SimBridge:
        """Start the process and wait (deadline) for its ``sim-bridge ready`` line on stderr."""
        if self.proc is not None:
            raise RuntimeError("already started")
        self._log_file = tempfile.NamedTemporaryFile(prefix="sim-bridge-", suffix=".log", delete=False)
        self.log_path = Path(self._log_file.name)
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        if self.exec or exec_wanted():
            self.proc = subprocess.Popen(
                self.command(),
                cwd=REPO_ROOT,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=self._log_file,
                stderr=self._log_file,
            )
        else:
            self.proc = ForkedMain("sim_bridge.cli:main", self.command()[3:],  # type: ignore[assignment]
                                   stdout_fd=self._log_file.fileno(), warm=_warm_sim_bridge, program="sim-bridge")
        deadline = time.monotonic() + self.ready_timeout_s
        while True:
            line = self._find_ready_line()
            if line is not None:
                self.ready_line = line
                return self
            if self.proc.poll() is not None:
                self.returncode = self.proc.returncode
                raise SimBridgeError(
                    f"sim-bridge exited with code {self.proc.returncode} before printing '{READY_PREFIX}'\n"
                    f"command: {' '.join(self.command())}\n--- sim-bridge stderr (tail) ---\n{self.log_tail()}"
                )
            if time.monotonic() >= deadline:
                self._kill()
                raise SimBridgeError(
                    f"sim-bridge did not print '{READY_PREFIX}' within {self.ready_timeout_s:.0f} s\n"
                    f"command: {' '.join(self.command())}\n--- sim-bridge stderr (tail) ---\n{self.log_tail()}"
                )
            time.sleep(0.02)

    def _find_ready_line(self) -> str | None:
        for line in self.log_text().splitlines():
            if line.startswith(READY_PREFIX):
                return line
        return None

    def log_text(self) -> str:
        """Everything the process wrote to stdout/stderr so far."""
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")

    def log_tail(self, chars: int = _LOG_TAIL_CHARS) -> str:
        """The last ``chars`` characters of the process log."""
        return self.log_text()[-chars:]

    def alive(self) -> bool:
        """True while the process runs."""
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> int:
        """Close client connections, SIGTERM the process and require exit code 0 within the deadline."""
        for conn in self._connections:
            try:
                conn.close()
            except OSError:
                pass
        self._connections.clear()
        if self.proc is None:
            return 0
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(timeout=self.stop_timeout_s)
                except subprocess.TimeoutExpired:
                    self._kill()
                    raise SimBridgeError(
                        f"sim-bridge did not exit within {self.stop_timeout_s:.0f} s of SIGTERM\n"
                        f"--- sim-bridge stderr (tail) ---\n{self.log_tail()}"
                    ) from None
            self.returncode = self.proc.returncode
            if self.returncode != 0:
                raise SimBridgeError(
                    f"sim-bridge exited with code {self.returncode} (expected a clean 0 on SIGTERM); log "
                    f"{self.log_path}\n--- sim-bridge stderr (tail) ---\n{self.log_tail()}"
                )
            return self.returncode
        finally:
            if self._log_file is not None:
                self._log_file.close()
            if self._key_dir is not None:
                self._key_dir.cleanup()
                self._key_dir = None

    def _kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)

    def __enter__(self) -> SimBridge:
        return self.start()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            # the test already failed: stop, but do not mask its error with a shutdown complaint; keep the log
            try:
                self.stop()
            except SimBridgeError as err:
                sys.stderr.write(f"(while handling a test failure) {err}\n")
            sys.stderr.write(f"sim-bridge log kept at {self.log_path}\n")
            return
        self.stop()  # raises (and keeps the log) unless the process exited cleanly
        self.discard_log()

    def discard_log(self) -> None:
        """Delete the process log (after a clean run; failing runs keep theirs for inspection)."""
        if self.log_path is not None:
            self.log_path.unlink(missing_ok=True)

    # --- clients ---------------------------------------------------------------------------------------
    def client_url(self, i: int = 0) -> str:
        """The URL a client uses to reach endpoint ``i``."""
        return client_url_for(self.endpoints[i])

    def connect(
        self,
        i: int = 0,
        source_system: int = 255,
        source_component: int = 190,
        timeout_s: float = 30.0,
        send_heartbeat: bool = True,
        mav_type: int = 6,
        signing_key: bytes | None = None,
    ) -> Any:
        """A pymavlink connection to endpoint ``i`` that has already seen the vehicle's HEARTBEAT.

        :param timeout_s: generous, because a cold numba cache compiles the physics on the first steps.
        :param send_heartbeat: send our own HEARTBEAT while waiting (needed for the sim to learn the
            address of a udpout client; also what a GCS does).
        :param mav_type: the MAV_TYPE of those heartbeats: 6 GCS, 18 ONBOARD_CONTROLLER for a companion.
        :param signing_key: sign what this connection sends with this key (link id 1)
        :raises SimBridgeError: when no vehicle HEARTBEAT arrives within ``timeout_s``.
        """
        mavutil = _mavutil()
        url = self.client_url(i)
        conn = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component, dialect="ardupilotmega"
        )
        conn._simbridge = self
        self._connections.append(conn)
        if signing_key is not None:
            conn.setup_signing(signing_key, sign_outgoing=True, link_id=1)
        start = time.monotonic()
        deadline = start + timeout_s
        next_hb = 0.0
        nudged = False
        while time.monotonic() < deadline:
            if send_heartbeat and time.monotonic() >= next_hb:
                send_gcs_heartbeat(conn, mav_type)
                next_hb = time.monotonic() + 0.5
            if self.lockstep and not nudged and time.monotonic() - start > 1.0:
                # frozen simulated time may mean no HEARTBEAT is due: a zero-length step changes no state
                conn.mav.command_long_send(1, 1, MAV_CMD_USER_1, 0, 0.0, 0, 0, 0, 0, 0, 0)
                nudged = True
            if self.proc is not None and self.proc.poll() is not None:
                break
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if msg is not None and msg.get_srcComponent() == 1:
                conn.target_system = msg.get_srcSystem()
                conn.target_component = 1
                return conn
        raise SimBridgeError(
            f"no vehicle HEARTBEAT on {url} within {timeout_s:.0f} s (process alive: {self.alive()})\n"
            f"--- sim-bridge stderr (tail) ---\n{self.log_tail()}"
        )

    def advance(self, conn: Any, sim_s: float, timeout_s: float | None = None) -> list[Any]:
        """Lock-step: simulate ``sim_s`` seconds (MAV_CMD_USER_1); the messages received, its ACK last."""
        return advance(conn, sim_s, timeout_s)


def send_gcs_heartbeat(conn: Any, mav_type: int = 6) -> None:
    """One HEARTBEAT as a ground station (type 6 GCS) or companion (18) sends it, autopilot INVALID."""
    mavutil = _mavutil()
    conn.mav.heartbeat_send(mav_type, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def command_long(
    conn: Any,
    command: int,
    params: Sequence[float] = (),
    timeout_s: float = 5.0,
    target_system: int | None = None,
    target_component: int = 1,
) -> Any:
    """Send COMMAND_LONG and return its COMMAND_ACK (matched by command id), raising on timeout.

    :param params: up to seven parameters; missing ones are 0.
    """
    values = [float(p) for p in params] + [0.0] * (7 - len(params))
    conn.mav.command_long_send(
        conn.target_system if target_system is None else target_system, target_component, command, 0, *values
    )
    return recv_match_deadline(conn, "COMMAND_ACK", timeout_s, condition=lambda m: m.command == command)


def advance(conn: Any, sim_s: float, timeout_s: float | None = None) -> list[Any]:
    """Lock-step: ask sim-bridge to simulate ``sim_s`` seconds and wait for COMMAND_ACK ACCEPTED.

    :param timeout_s: wall deadline; default 10 s + 1 s per simulated second (a slow machine is shared).
    :returns: every message received until the ACK (the step's telemetry, which sim-bridge sends before
        its ACK), the ACK last.
    :raises SimBridgeError: when the ACK is missing or not ACCEPTED.
    """
    limit = 10.0 + float(sim_s) if timeout_s is None else timeout_s
    values = [float(sim_s)] + [0.0] * 6
    conn.mav.command_long_send(conn.target_system, 1, MAV_CMD_USER_1, 0, *values)
    received: list[Any] = []
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=min(0.2, max(deadline - time.monotonic(), 0.001)))
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        received.append(msg)
        if msg.get_type() == "COMMAND_ACK" and msg.command == MAV_CMD_USER_1:
            if msg.result != 0:
                raise SimBridgeError(f"lock-step advance of {sim_s} s answered with result {msg.result}, not ACCEPTED")
            return received
    tail = _log_tail_for(conn)
    raise SimBridgeError(
        f"no COMMAND_ACK for the lock-step advance (MAV_CMD_USER_1, {sim_s} s) within {limit:.1f} s"
        + (f"\n--- sim-bridge stderr (tail) ---\n{tail}" if tail else "")
    )
