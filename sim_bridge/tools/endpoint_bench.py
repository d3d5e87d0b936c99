"""Benchmark of the MAVLink endpoint: the real-time factor a real ``sim-bridge`` process sustains.

    python -m sim_bridge.tools.endpoint_bench [--sim-s 60] [--telemetry-hz 50] [--setpoint-hz 10]

Measured with one pymavlink client over loopback TCP that streams SET_POSITION_TARGET_LOCAL_NED at the
setpoint rate and receives ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT at the telemetry rate (all
rates in simulated time), hovering in GUIDED at 10 m:

- lock-step: the client advances time in setpoint periods (MAV_CMD_USER_1) and waits for each ACK;
- free-running: ``--speedup`` far above what the machine can do, so the endpoint runs as fast as it can
  while the client keeps sending setpoints every simulated setpoint period.

Baseline, in this process: the bare ``BatchSim(1)`` stepping one physics step per call (what the endpoint
does at most between events) and ten per call. Figures are real-time factors (simulated s per wall s).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np

GOAL_RTF = 50.0
MASK_POSITION = 0x0DF8
MAV_CMD_USER_1 = 31010


def baseline_rtf(sim_s: float, steps_per_call: int) -> float:
    """Real-time factor of a bare hovering BatchSim(1)."""
    from sim_bridge.core import BatchSim

    sim = BatchSim(1, seed=0)
    sim.reset(0, position_ned_m=np.array([0.0, 0.0, -10.0]), airborne=True)
    sim.step(10)  # compile / warm
    n_calls = max(1, int(sim_s / sim.dt_s / steps_per_call))
    t0 = time.perf_counter()
    for _ in range(n_calls):
        sim.step(steps_per_call)
    wall = time.perf_counter() - t0
    return n_calls * steps_per_call * sim.dt_s / wall


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Process:
    """A real sim-bridge process on a free loopback port."""

    def __init__(self, *args: str) -> None:
        self.port = _free_port()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "sim_bridge.cli", "--listen", f"tcp:127.0.0.1:{self.port}",
                                      *args], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, env=env)
        deadline = time.monotonic() + 60.0
        assert self.proc.stderr is not None
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline().decode(errors="replace")
            if line.startswith("sim-bridge ready"):
                return
            if not line and self.proc.poll() is not None:
                raise RuntimeError(f"sim-bridge exited with {self.proc.returncode} before it was ready")
        raise RuntimeError("sim-bridge did not print its ready line within 60 s")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _connect(port: int) -> Any:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    if conn.wait_heartbeat(timeout=20) is None:
        raise RuntimeError("no HEARTBEAT from sim-bridge")
    return conn


def _command(conn: Any, command: int, *params: float, timeout_s: float = 30.0) -> Any:
    values = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, command, 0, *values)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
        if msg is not None and msg.command == command:
            return msg
    raise RuntimeError(f"no COMMAND_ACK for command {command}")


def _prepare(conn: Any, telemetry_hz: float, lockstep: bool) -> None:
    """Telemetry streams, GUIDED, arm once the position estimate is ready, take off to 10 m."""
    for msg_id in (30, 32, 33):  # ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT
        _command(conn, 511, msg_id, 1e6 / telemetry_hz)
    _command(conn, 176, 1, 4)
    # free-running, ten simulated seconds pass in a blink: no auto-disarm between ARM and NAV_TAKEOFF
    conn.mav.param_set_send(1, 1, b"DISARM_DELAY", 0.0, 2)
    for _ in range(200):
        if lockstep:
            _command(conn, MAV_CMD_USER_1, 0.5)
        else:
            time.sleep(0.05)
        if _command(conn, 400, 1).result == 0:
            break
    else:
        raise RuntimeError("sim-bridge never allowed arming")
    if _command(conn, 22, 0, 0, 0, 0, 0, 0, 10).result != 0:
        raise RuntimeError("take-off refused")
    if lockstep:
        _command(conn, MAV_CMD_USER_1, 12.0)
    else:
        time.sleep(0.5)


def _setpoint(conn: Any, k: int) -> None:
    # a small moving hover target, as a policy's shifted setpoints are
    conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_POSITION, 0.5 * np.sin(0.05 * k),
                                                0.5 * np.cos(0.05 * k), -10.0, 0, 0, 0, 0, 0, 0, 0, 0)


def lockstep_rtf(sim_s: float, telemetry_hz: float, setpoint_hz: float) -> tuple[float, int]:
    """Real-time factor with lock-step advances of one setpoint period; returns (rtf, telemetry messages)."""
    proc = _Process("--lockstep")
    try:
        conn = _connect(proc.port)
        _prepare(conn, telemetry_hz, lockstep=True)
        period = 1.0 / setpoint_hz
        n = int(sim_s / period)
        received = 0
        t0 = time.perf_counter()
        for k in range(n):
            _setpoint(conn, k)
            conn.mav.command_long_send(1, 1, MAV_CMD_USER_1, 0, period, 0, 0, 0, 0, 0, 0)
            while True:
                msg = conn.recv_match(blocking=True, timeout=10.0)
                if msg is None:
                    raise RuntimeError("sim-bridge stopped answering")
                if msg.get_type() == "COMMAND_ACK" and msg.command == MAV_CMD_USER_1:
                    break
                received += 1
        wall = time.perf_counter() - t0
        conn.close()
        return n * period / wall, received
    finally:
        proc.stop()


def free_running_rtf(wall_s: float, telemetry_hz: float, setpoint_hz: float) -> tuple[float, int]:
    """Real-time factor of ``--speedup 100000`` (as fast as it goes) with the client keeping up."""
    proc = _Process("--speedup", "100000")
    try:
        conn = _connect(proc.port)
        _prepare(conn, telemetry_hz, lockstep=False)
        period_ms = 1000.0 / setpoint_hz
        first_ms = last_ms = None
        last_setpoint_ms = -1e9
        received = k = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < wall_s:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
            if msg is None:
                continue
            received += 1
            last_ms = msg.time_boot_ms
            if first_ms is None:
                first_ms, t0 = last_ms, time.perf_counter()
            if last_ms - last_setpoint_ms >= period_ms:
                _setpoint(conn, k)
                k += 1
                last_setpoint_ms = last_ms
        wall = time.perf_counter() - t0
        conn.close()
        if first_ms is None or last_ms is None:
            raise RuntimeError("no telemetry in free-running mode")
        return (last_ms - first_ms) / 1000.0 / wall, received
    finally:
        proc.stop()


MARKDOWN_INTRO = """\
A real `sim-bridge` process and one pymavlink client over loopback TCP, hovering in GUIDED: the client sends
SET_POSITION_TARGET_LOCAL_NED at the setpoint rate and receives ATTITUDE, LOCAL_POSITION_NED and
GLOBAL_POSITION_INT at the telemetry rate (simulated rates). Two modes: lock-step (the client advances one setpoint
period per MAV_CMD_USER_1 and waits for each ACK: the round trip is in the figure) and free-running (`--speedup`
far beyond the machine, so the endpoint runs as fast as it can while the client keeps sending). The baseline is the
bare `BatchSim(1)` stepping in the benchmark process. Figures are real-time factors (simulated s per wall s)."""

MARKDOWN_NOTES = """\
The lock-step figure includes the client's round trip per setpoint period and depends most on the machine's
load. The endpoint runs at a few % of the bare physics rate: per simulated second it encodes and sends ~150
telemetry messages, runs the mode logic at 20 Hz and polls its sockets; in lock-step the client/server ping-pong
(one wake-up each way per period) adds to that. Output leaves in one send per physics chunk (lock-step: per 16 KB
or per advance) and the vehicle state is read once per simulated instant (with one send per message the lock-step
figure was about a quarter lower)."""


def markdown(fig: dict[str, float], run, args: argparse.Namespace) -> str:
    """The bench as one markdown section: real-time factors against the bare-BatchSim baseline."""
    from mission.tools.benchreport import ratio, section, table

    base1 = fig["base1"]
    rows = [
        ["**baseline**: bare BatchSim(1), 1 step per call", f"{base1:,.0f}×", "1", ""],
        ["bare BatchSim(1), 10 steps per call", f"{fig['base10']:,.0f}×", ratio(fig["base10"], base1, 2), ""],
        [f"endpoint, lock-step, {args.sim_s:g} s simulated ({fig['lockstep_msgs']} telemetry messages)",
         f"{fig['lockstep']:,.1f}×", ratio(fig["lockstep"], base1, 3),
         "met" if fig["lockstep"] >= GOAL_RTF else "NOT met"],
        [f"endpoint, free-running, {args.wall_s:g} s wall ({fig['free_msgs']} ATTITUDE received)",
         f"{fig['free']:,.1f}×", ratio(fig["free"], base1, 3), "met" if fig["free"] >= GOAL_RTF else "NOT met"],
    ]
    settings = (f"Setpoints at {args.setpoint_hz:g} Hz, telemetry at {args.telemetry_hz:g} Hz per message "
                f"(simulated).")
    return section("MAVLink endpoint (`python -m sim_bridge.tools.endpoint_bench`)", run,
                   MARKDOWN_INTRO + " " + settings,
                   table(["run", "real-time factor", "vs 1-step baseline", f"goal ≥ {GOAL_RTF:g}×"], rows),
                   MARKDOWN_NOTES)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim_bridge.tools.endpoint_bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--sim-s", type=float, default=60.0, help="simulated seconds per lock-step run (default 60)")
    p.add_argument("--wall-s", type=float, default=5.0, help="wall seconds of the free-running run (default 5)")
    p.add_argument("--telemetry-hz", type=float, default=50.0, help="simulated telemetry rate (default 50)")
    p.add_argument("--setpoint-hz", type=float, default=10.0, help="simulated setpoint rate (default 10)")
    p.add_argument("--markdown", action="store_true", help="print one markdown section (docs/benchmarks.md)")
    args = p.parse_args(argv)
    from mission.tools.benchreport import RunInfo

    run = RunInfo.now()
    say = (lambda *a, **k: None) if args.markdown else print
    say(f"sim-bridge endpoint benchmark: one client, setpoints at {args.setpoint_hz:g} Hz, ATTITUDE + "
        f"LOCAL_POSITION_NED + GLOBAL_POSITION_INT at {args.telemetry_hz:g} Hz (simulated), hover in GUIDED")
    base1 = baseline_rtf(min(args.sim_s, 30.0), 1)
    base10 = baseline_rtf(min(args.sim_s, 30.0), 10)
    say(f"  baseline  bare BatchSim(1), 1 step per call : {base1:9.1f} x real time")
    say(f"  baseline  bare BatchSim(1), 10 steps per call: {base10:9.1f} x real time")
    ls, ls_msgs = lockstep_rtf(args.sim_s, args.telemetry_hz, args.setpoint_hz)
    say(f"  endpoint  lock-step ({args.sim_s:g} s simulated)     : {ls:9.1f} x real time  "
        f"({ls / base1:.2f} of the 1-step baseline; {ls_msgs} telemetry messages)")
    fr, fr_msgs = free_running_rtf(args.wall_s, args.telemetry_hz, args.setpoint_hz)
    say(f"  endpoint  free-running ({args.wall_s:g} s wall)        : {fr:9.1f} x real time  "
        f"({fr / base1:.2f} of the 1-step baseline; {fr_msgs} ATTITUDE received)")
    best = max(ls, fr)
    say(f"  goal >= {GOAL_RTF:g}x: {'met' if best >= GOAL_RTF else 'NOT met'} (best {best:.1f}x)")
    if args.markdown:
        fig = {"base1": base1, "base10": base10, "lockstep": ls, "lockstep_msgs": ls_msgs, "free": fr,
               "free_msgs": fr_msgs}
        print(markdown(fig, run, args), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
