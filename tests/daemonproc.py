"""A real `supervisor run` process for tests: writes its YAML config, waits for its ready line, talks to it
through the real control socket, and on exit sends SIGTERM and checks a clean exit 0 within a deadline."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from tests.forkproc import ForkedMain, exec_wanted, run_main

REPO_ROOT = Path(__file__).resolve().parent.parent
READY_PREFIX = "supervisor ready"
DEFAULT_COMMAND = (sys.executable, "-m", "supervisor.cli")
# the telemetry deadline (flight.telemetry_timeout_s, wall seconds) of test flights whose subject is not a lost
# link: on a loaded 2-core CI machine, four workers beside a sim-bridge at 10x, a process can be starved for over
# a second, which a 1 s deadline calls a lost link. Tests about a lost link keep a short deadline and a longer cut.
CALM_TIMEOUT_S = 3.0


def square_mission_items(side_m: float = 10.0, alt_m: float = 10.0, home: tuple[float, float, float] | None = None,
                         takeoff: bool = False) -> list[Any]:
    """The paper's square as MISSION_ITEM_INT items (seq 0 = home), built with the mission package."""
    from mission.mavlink_items import mission_to_wire
    from mission.model import ItemKind, Mission, MissionItem, Origin

    origin = Origin(*(home or (47.397742, 8.545594, 488.0)))
    items = [MissionItem(ItemKind.TAKEOFF, alt_m=alt_m)] if takeoff else []
    for n, e in ((side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)):
        items.append(MissionItem(ItemKind.WAYPOINT, ned_m=(n, e, -alt_m)))
    return mission_to_wire(Mission(items=items, origin=origin), home=origin)


class DaemonProc:
    """:param config: configuration sections (dicts) merged over test defaults (socket, flight dir in tmp).
    :param args: extra `supervisor run` arguments, e.g. ``["--no-policy"]``."""

    def __init__(self, config: dict[str, dict[str, Any]], args: list[str] | None = None,
                 workdir: str | Path | None = None, ready_timeout_s: float = 10.0) -> None:
        self._tmp = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="rlsup-")
            workdir = self._tmp.name
        self.workdir = Path(workdir)
        self.socket = str(self.workdir / "control.sock")
        self.flight_dir = self.workdir / "flights"
        merged: dict[str, dict[str, Any]] = {"control": {"socket": self.socket},
                                             "log": {"flight_dir": str(self.flight_dir), "level": "info"}}
        for section, body in config.items():
            merged.setdefault(section, {}).update(body)
        self.config_path = self.workdir / "config.yaml"
        self.config_path.write_text(yaml.safe_dump(merged))
        self.args = args or []
        self.ready_timeout_s = ready_timeout_s
        self.lines: list[str] = []
        self.proc: subprocess.Popen[str] | None = None
        self.returncode: int | None = None
        self.command = list(DEFAULT_COMMAND)  # what runs `run --config ...` (a test may wrap it: then by exec)

    def start(self) -> DaemonProc:
        argv = ["run", "--config", str(self.config_path), *self.args]
        if tuple(self.command) == DEFAULT_COMMAND and not exec_wanted():  # forked from this warm process: forkproc.py
            read_fd, write_fd = os.pipe()
            try:
                self.proc = ForkedMain("supervisor.cli:main", argv, stdout_fd=write_fd,  # type: ignore[assignment]
                                       program="supervisor")
            finally:
                os.close(write_fd)
            self.proc.stdout = open(read_fd, errors="replace")  # noqa: SIM115 - read by _pump until EOF
        else:
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            self.proc = subprocess.Popen([*self.command, *argv], cwd=REPO_ROOT, stdout=subprocess.PIPE,
                                         stderr=subprocess.STDOUT, text=True, env=env)
        self._ready = threading.Event()
        threading.Thread(target=self._pump, daemon=True).start()
        if not self._ready.wait(self.ready_timeout_s):
            self.stop(check=False)
            raise AssertionError(f"supervisor not ready within {self.ready_timeout_s} s:\n{self.log_tail()}")
        return self

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith(READY_PREFIX):
                self._ready.set()
        self._ready.set()

    def log_tail(self, n: int = 60) -> str:
        return "\n".join(self.lines[-n:])

    def has_line(self, text: str) -> bool:
        """Whether a line holding ``text`` has been read so far (for a line that must not be there)."""
        return any(text in line for line in self.lines)

    def wait_line(self, text: str, timeout_s: float = 5.0) -> None:
        """Until a line holding ``text`` is read. A status answer can come before the log line the daemon
        writes with it: the status is set first, and the line still has the pipe and the reading thread to pass.

        :raises AssertionError: with the log's tail, when no such line comes within ``timeout_s``
        """
        deadline = time.monotonic() + timeout_s
        while not self.has_line(text):
            if time.monotonic() >= deadline:
                raise AssertionError(f"no log line holding {text!r} within {timeout_s} s:\n{self.log_tail()}")
            time.sleep(0.02)

    def control(self, cmd: str, **fields: Any) -> dict[str, Any]:
        from supervisor.control import request

        return request(self.socket, cmd, **fields)

    def status(self) -> dict[str, Any]:
        return self.control("status")["status"]

    def wait_status(self, predicate: Any, timeout_s: float, what: str) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            st = self.status()
            if predicate(st):
                return st
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; last status {st}\n{self.log_tail()}")

    def flight_logs(self) -> list[Path]:
        return sorted(self.flight_dir.glob("*.jsonl"))

    def stop(self, check: bool = True, timeout_s: float = 10.0) -> int:
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.returncode = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.returncode = self.proc.wait(5)
            if check:
                raise AssertionError(f"supervisor did not exit within {timeout_s} s of SIGTERM\n"
                                     f"{self.log_tail()}") from None
        if check and self.returncode != 0:
            raise AssertionError(f"supervisor exited {self.returncode} after SIGTERM\n{self.log_tail()}")
        return self.returncode

    def __enter__(self) -> DaemonProc:
        return self.start()

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        try:
            self.stop(check=exc_type is None)
        finally:
            if self._tmp is not None:
                self._tmp.cleanup()


def run_cli(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    """`supervisor ARGS` to completion (forked from this warm process: tests/forkproc.py)."""
    return run_main("supervisor.cli:main", args, timeout_s=timeout_s, program="supervisor",
                    exec_command=DEFAULT_COMMAND)


class UdpRelay:
    """A loopback UDP relay between the daemon and sim-bridge that the test controls: it counts what passes
    (decoded per datagram), can drop everything for a while (a blackout), and can inject datagrams.

    The daemon connects with ``udpout:127.0.0.1:<relay.port>``; the relay forwards to ``upstream_port``
    (a sim-bridge ``udpin`` endpoint).
    """

    def __init__(self, upstream_port: int) -> None:
        import socket

        from supervisor.link import mavlink2

        self._mavlink2 = mavlink2
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.down.bind(("127.0.0.1", 0))
        self.down.settimeout(0.05)
        self.port = self.down.getsockname()[1]
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.up.settimeout(0.05)
        for sock in (self.down, self.up):  # a test counts what passes: a loaded machine that stalls a pump for
            # a moment must not lose datagrams here (the default ~200 KB holds ~0.1 s of telemetry at 10x)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.upstream = ("127.0.0.1", upstream_port)
        self.daemon_addr: tuple[str, int] | None = None
        self.drop_until = 0.0
        self.drop_to_daemon: set[str] = set()  # message types withheld from the daemon (e.g. LOCAL_POSITION_NED)
        self.to_sim: list[tuple[float, Any]] = []  # (wall, message) forwarded daemon -> sim
        self.to_daemon: list[tuple[float, Any]] = []  # (wall, message) forwarded sim -> daemon
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._pump, args=(self.down, True), daemon=True),
                         threading.Thread(target=self._pump, args=(self.up, False), daemon=True)]

    @property
    def url_for_daemon(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def __enter__(self) -> UdpRelay:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self.down.close()
        self.up.close()

    def blackout(self, seconds: float) -> float:
        """Drop everything both ways for ``seconds``; returns the monotonic time it ends."""
        self.drop_until = time.monotonic() + seconds
        return self.drop_until

    def inject_to_daemon(self, data: bytes) -> None:
        if self.daemon_addr is not None:
            self.down.sendto(data, self.daemon_addr)

    def _pump(self, sock: Any, from_daemon: bool) -> None:
        codec = self._mavlink2.MAVLink(None)
        codec.robust_parsing = True
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            if from_daemon:
                self.daemon_addr = addr
            if now < self.drop_until:
                continue
            codec.buf, codec.buf_index = bytearray(), 0
            msgs = [m for m in (codec.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            withheld = self.drop_to_daemon
            if not from_daemon and withheld and any(m.get_type() in withheld for m in msgs):
                msgs = [m for m in msgs if m.get_type() not in withheld]
                data = b"".join(bytes(m.get_msgbuf()) for m in msgs)
            with self._lock:
                (self.to_sim if from_daemon else self.to_daemon).extend((now, m) for m in msgs)
            data = self._rewrite(data, msgs, from_daemon)
            if from_daemon and data:
                self.up.sendto(data, self.upstream)
            elif self.daemon_addr is not None and data:
                self.down.sendto(data, self.daemon_addr)

    def _rewrite(self, data: bytes, msgs: list[Any], from_daemon: bool) -> bytes:
        """What a test's relay forwards of one datagram (already recorded as ``msgs``): a subclass may drop,
        change or delay messages (b"" forwards nothing). This one forwards it as it is."""
        return data

    def sent_to_sim(self, kind: str, after: float = 0.0) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.to_sim if m.get_type() == kind and t > after]

    def first_to_daemon(self, predicate: Any, after: float = 0.0) -> float | None:
        with self._lock:
            return next((t for t, m in self.to_daemon if t > after and predicate(m)), None)

    def count_to_daemon(self, predicate: Any, after: float = 0.0) -> int:
        with self._lock:
            return sum(1 for t, m in self.to_daemon if t > after and predicate(m))

    def autopilot_s_to_daemon(self, after: float) -> float:
        """Autopilot seconds of telemetry forwarded to the daemon since the wall time ``after``: the span of
        LOCAL_POSITION_NED time_boot_ms. Waiting for it (not sleeping) gives the daemon a known number of
        chances to command, at any speed-up: a setpoint is due every 0.31 s of autopilot time."""
        with self._lock:
            boots = [m.time_boot_ms for t, m in self.to_daemon if t > after and m.get_type() == "LOCAL_POSITION_NED"]
        return (boots[-1] - boots[0]) / 1000.0 if len(boots) >= 2 else 0.0


def mission_upload(path: str | Path, url: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """The real `mission upload FILE --connect URL` CLI."""
    return run_main("mission.cli:main", ["upload", str(path), "--connect", url], timeout_s=timeout_s,
                    program="mission", exec_command=[sys.executable, "-m", "mission.cli"])


def start_flight(sim: Any, mission: str | Path, d: DaemonProc, *fly_args: str, until_leg: int | None = None) -> None:
    """Upload ``mission`` through the simulator's second endpoint with the real CLI, wait until the daemon has
    telemetry, start the flight with the real `supervisor fly`; with ``until_leg``, wait until it flies that leg.

    :param sim: the SimBridge (its endpoint 1 is the ground station's)
    :param fly_args: further `supervisor fly` arguments
    """
    res = mission_upload(mission, sim.client_url(1))
    assert res.returncode == 0, res.stderr
    d.wait_status(lambda s: s["position_age_s"] is not None, 20, "telemetry at the daemon")
    res = run_cli("fly", "--socket", d.socket, "--no-wait", *fly_args)  # the tests wait for what they need
    assert res.returncode == 0, res.stderr + res.stdout
    if until_leg is not None:
        d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= until_leg, 40, f"flying leg {until_leg}")
