"""`python -m supervisor.tools.bench`: the daemon's figures, each beside a baseline measured in the same process.

* policy inference (observation + MLP 12-64-64-3) per call, vs one bare numpy matmul of the same input;
* telemetry-to-setpoint latency p50/p99: a relay between sim-bridge and the daemon timestamps each
  LOCAL_POSITION_NED it hands the daemon and the SET_POSITION_TARGET_LOCAL_NED that answers it; baseline:
  the same relay's round trip through a bare UDP echo thread (loopback + relay cost);
* CPU use while flying at 10 Hz, vs the same daemon idle (link up, not flying);
* RSS of the flying daemon, vs a bare `python -c` that imports numpy;
* cold start to READY (the sd_notify READY=1 datagram), vs `python -c pass`.

Goals: p99 <= 2 ms, inference <= 50 us, start <= 1.5 s, RSS <= 80 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
LOOPBACK = "127.0.0.1"
SQUARE = REPO / "mission" / "examples" / "square.yaml"


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def make_bench_policy(path: Path, steps_u: int) -> Path:
    from supervisor.config import validate
    from supervisor.policy import NumpyPolicy, PolicyMetadata

    rng = np.random.default_rng(0)
    sizes = [12, 64, 64, 3]  # SB3 MlpPolicy's default actor
    weights = [rng.normal(0, 0.05, (sizes[i + 1], sizes[i])) for i in range(3)]
    biases = [np.zeros(sizes[i + 1]) for i in range(3)]
    NumpyPolicy(weights, biases, "tanh", PolicyMetadata(contract=validate({"policy": {"steps_u": steps_u}}).contract(),
                                                            command="bench")).save(path)
    return path


# --- inference ----------------------------------------------------------------------------------------------


def bench_inference(n: int = 20000) -> dict[str, float]:
    from supervisor.policy import NumpyPolicy, build_observation

    with tempfile.TemporaryDirectory() as tmp:
        policy = NumpyPolicy.load(make_bench_policy(Path(tmp) / "p.npz", 31))
    c = policy.contract
    pos, vel, eul, rates, tgt = (np.array([1.0, 2.0, -10.0]), np.array([0.5, 0.1, 0.0]), np.array([0.01, 0.02, 0.3]),
                                 np.zeros(3), np.array([5.0, 2.0, -10.0]))
    obs = build_observation(pos, vel, eul, rates, tgt, c)
    w0 = policy.weights[0]

    def timed(fn: Any) -> float:
        for _ in range(200):
            fn()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - t0) / n * 1e6

    return {
        "act_us": timed(lambda: policy.act(obs)),
        "observation_us": timed(lambda: build_observation(pos, vel, eul, rates, tgt, c)),
        "obs_plus_act_us": timed(lambda: policy.act(build_observation(pos, vel, eul, rates, tgt, c))),
        "baseline_matmul_us": timed(lambda: w0 @ obs),
    }


# --- processes ------------------------------------------------------------------------------------------------


class Child:
    def __init__(self, args: list[str], env: dict[str, str] | None = None, nice: int = 0) -> None:
        self.lines: list[str] = []
        self.ready = threading.Event()
        self.proc = subprocess.Popen([sys.executable, *args], cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1", **(env or {})),
                                     preexec_fn=(lambda: os.nice(nice)) if nice else None)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if "ready" in line:
                self.ready.set()

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        if not self.ready.wait(timeout_s):
            raise RuntimeError("child not ready:\n" + "\n".join(self.lines[-20:]))

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def rss_mb(self) -> float:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)


class TimingRelay:
    """UDP relay daemon <-> sim that timestamps LOCAL_POSITION_NED going down and setpoints coming up."""

    def __init__(self, upstream_port: int) -> None:
        from supervisor.link import mavlink2

        self._mavlink2 = mavlink2
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.down.bind((LOOPBACK, 0))
        self.down.settimeout(0.05)
        self.port = self.down.getsockname()[1]
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind((LOOPBACK, 0))
        self.up.settimeout(0.05)
        self.upstream = (LOOPBACK, upstream_port)
        self.daemon: tuple[str, int] | None = None
        self.last_position_t: float | None = None
        self.latencies_us: list[float] = []
        self.setpoints = 0
        self.positions = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._pump, daemon=True)]
        for t in self._threads:
            t.start()

    def _pump(self) -> None:
        """One thread, select() over both sockets: no GIL hand-overs inside the relay distort the figure."""
        import select

        codec = self._mavlink2.MAVLink(None)
        codec.robust_parsing = True
        while not self._stop.is_set():
            readable, _, _ = select.select([self.down, self.up], [], [], 0.05)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                now = time.perf_counter()
                from_daemon = sock is self.down
                if from_daemon:
                    self.daemon = addr
                    self.up.sendto(data, self.upstream)
                elif self.daemon is not None:
                    self.down.sendto(data, self.daemon)
                    now = time.perf_counter()
                codec.buf, codec.buf_index = bytearray(), 0
                for m in codec.parse_buffer(data) or []:
                    kind = m.get_type()
                    if not from_daemon and kind == "LOCAL_POSITION_NED":
                        self.last_position_t = now
                        self.positions += 1
                    elif from_daemon and kind == "SET_POSITION_TARGET_LOCAL_NED":
                        self.setpoints += 1
                        if self.last_position_t is not None:
                            self.latencies_us.append((now - self.last_position_t) * 1e6)
                            self.last_position_t = None

    def echo_baseline_us(self, n: int = 500) -> list[float]:
        """Round trip relay -> echo thread -> relay over loopback: what the relay itself costs."""
        echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        echo.bind((LOOPBACK, 0))
        echo.settimeout(1.0)
        stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                try:
                    data, addr = echo.recvfrom(2048)
                    echo.sendto(data, addr)
                except (TimeoutError, OSError):
                    pass

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.settimeout(1.0)
        out = []
        payload = bytes(60)
        for _ in range(n):
            t0 = time.perf_counter()
            probe.sendto(payload, echo.getsockname())
            probe.recvfrom(2048)
            out.append((time.perf_counter() - t0) * 1e6)
        stop.set()
        thread.join(2)
        echo.close()
        probe.close()
        return out

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.down.close()
        self.up.close()


def _status(sock: str) -> dict[str, Any]:
    from supervisor.control import request

    return request(sock, "status")["status"]


def _wait(pred: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise RuntimeError(f"bench: timed out waiting for {what}")
        time.sleep(0.05)


def fly_and_measure(speedup: float, steps_u: int, window_s: float, label: str,
                    telemetry_hz: float = 20.0, nice: int = 0) -> dict[str, Any]:
    """Start sim-bridge + relay + daemon with a bench policy, fly the square, measure during ``window_s``."""
    work = Path(tempfile.mkdtemp(prefix="rlsup-bench-"))
    policy = make_bench_policy(work / "policy.npz", steps_u)
    udp, tcp = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    sim = Child(["-m", "sim_bridge.cli", "--listen", f"udpin:{LOOPBACK}:{udp}", "--listen", f"tcp:{LOOPBACK}:{tcp}",
                 "--speedup", str(speedup), "--seed", "1"])
    relay = daemon = None
    try:
        sim.wait_ready(180.0)  # a fresh checkout compiles the simulator kernels first
        relay = TimingRelay(udp)
        sock = str(work / "control.sock")
        cfg = {"link": {"url": f"udpout:{LOOPBACK}:{relay.port}", "telemetry_rate_hz": telemetry_hz},
               "policy": {"path": str(policy), "steps_u": steps_u},
               "flight": {"takeoff": True, "leg_timeout_s": 600.0},
               "control": {"socket": sock}, "log": {"flight_dir": str(work / "flights"), "level": "warning"}}
        (work / "c.yaml").write_text(json.dumps(cfg))
        daemon = Child(["-m", "supervisor.cli", "run", "--config", str(work / "c.yaml")], nice=nice)
        daemon.wait_ready()
        deadline = time.monotonic() + 60
        while True:  # the simulated vehicle has a home only once its position estimate is ready
            res = subprocess.run([sys.executable, "-m", "mission.cli", "upload", str(SQUARE), "--connect",
                                  f"tcp:{LOOPBACK}:{tcp}", "--quiet"], cwd=REPO, capture_output=True, text=True,
                                 timeout=60)
            if res.returncode == 0:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"mission upload failed: {res.stderr.strip()}")
            time.sleep(0.5)
        _wait(lambda: _status(sock)["position_age_s"] is not None, 30, "telemetry")
        time.sleep(1.0)
        idle_cpu0, t0 = daemon.cpu_s(), time.monotonic()
        time.sleep(min(window_s, 3.0))
        idle_cpu = (daemon.cpu_s() - idle_cpu0) / (time.monotonic() - t0)
        from supervisor.control import request

        request(sock, "fly")
        _wait(lambda: _status(sock)["state"] == "flying", 60, "flying")
        relay.latencies_us.clear()
        relay.positions = 0
        n0, cpu0, t0 = relay.setpoints, daemon.cpu_s(), time.monotonic()
        time.sleep(window_s)
        elapsed = time.monotonic() - t0
        cpu = (daemon.cpu_s() - cpu0) / elapsed
        from supervisor.flightlog import read_log

        records = [r for f in sorted((work / "flights").glob("*.jsonl")) for r in read_log(f)
                   if r["kind"] == "setpoint" and r.get("latency_us") is not None]
        inside = [r["latency_us"] for r in records]
        compute = [r["compute_us"] for r in records]
        positions = relay.positions
        result = {"label": label, "inside_us": inside, "compute_us": compute, "position_rate_hz": positions / elapsed,
                  "setpoint_rate_hz": (relay.setpoints - n0) / elapsed, "cpu_flying": cpu,
                  "cpu_idle": idle_cpu, "rss_mb": daemon.rss_mb(), "latencies_us": list(relay.latencies_us),
                  "echo_us": relay.echo_baseline_us(), "state": _status(sock)["state"]}
        return result
    finally:
        if daemon is not None:
            daemon.stop()
        if relay is not None:
            relay.close()
        sim.stop()


def bench_cold_start(runs: int = 5) -> dict[str, float]:
    """Process start to the READY=1 datagram, through a real NOTIFY_SOCKET."""
    work = Path(tempfile.mkdtemp(prefix="rlsup-bench-start-"))
    port = _free_port(socket.SOCK_DGRAM)
    cfg = {"link": {"url": f"udpout:{LOOPBACK}:{port}"}, "control": {"socket": str(work / "c.sock")},
           "log": {"flight_dir": str(work / "f"), "level": "warning"}}
    (work / "c.yaml").write_text(json.dumps(cfg))
    notify = str(work / "notify.sock")
    times, base = [], []
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as ns:
        ns.bind(notify)
        ns.settimeout(10)
        for _ in range(runs):
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "run", "--config", str(work / "c.yaml")],
                                    cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    env=dict(os.environ, NOTIFY_SOCKET=notify))
            while True:
                msg = ns.recv(4096)
                if msg.startswith(b"READY=1"):
                    times.append(time.perf_counter() - t0)
                    break
            proc.terminate()
            proc.wait(10)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"], check=True)
            base.append(time.perf_counter() - t0)
    return {"ready_s": float(np.median(times)), "ready_max_s": float(np.max(times)),
            "python_pass_s": float(np.median(base))}


def bare_rss_mb() -> float:
    out = subprocess.run([sys.executable, "-c", "import numpy, pathlib\nfor l in pathlib.Path('/proc/self/status')"
                          ".read_text().splitlines():\n    print(l.split()[1]) if l.startswith('VmRSS') else None"],
                         capture_output=True, text=True, check=True)
    return int(out.stdout.strip()) / 1024


MARKDOWN_INTRO = """\
Real processes over loopback: sim-bridge, a timing relay (one thread, `select()` over both sockets) and
`supervisor run` with a 12-64-64-3 tanh policy (the shape of SB3's default actor). Latency is measured at the
relay, from handing the daemon a LOCAL_POSITION_NED to receiving the SET_POSITION_TARGET_LOCAL_NED that answers it
(50 Hz telemetry, a setpoint on each), and inside the daemon from its flight log. Run as root, the latency run is
repeated with the systemd unit's `Nice=-10`. The simulator and the relay share the machine's cores with the
daemon."""

MARKDOWN_NOTES = """\
The pieces of the setpoint path timed one by one in a hot loop take about 0.05 ms; in the daemon, which sleeps
between telemetry messages, the same code takes several times that (cold caches after each wake-up), and the tails
are waits for a core: under load from other jobs the p99 at the relay rises to several ms. On a companion
computer, keep the daemon's `Nice=-10` and do not run heavy jobs beside it. UDP links are read by the event loop
itself (no thread hand-over on this path), the setpoint is sent straight from the loop, and the flight log is
written after the send; the target check's TIMESYNC probe goes out after the setpoint, so it is not in the
latency."""


def _ms(us: float) -> str:
    return f"{us / 1000:.2f}"


def markdown(fig: dict, run) -> str:
    """The bench as one markdown section; ``fig`` as :func:`measure` returns it."""
    from mission.tools.benchreport import ratio, section, table

    inf, start, lat = fig["inference"], fig["start"], fig["latency"]
    echo = f"the relay's bare UDP echo round trip {_ms(lat['e50'])} / {_ms(lat['e99'])} ms"
    rows = [
        ["policy inference (`act`)", f"{inf['act_us']:.1f} µs; observation + act {inf['obs_plus_act_us']:.1f} µs",
         f"one 64×12 numpy matmul {inf['baseline_matmul_us']:.2f} µs",
         ratio(inf["act_us"], inf["baseline_matmul_us"]), "≤ 50 µs: " + ("met" if inf["act_us"] <= 50 else "NOT met")],
        ["cold start to `READY=1` (real NOTIFY_SOCKET)",
         f"median {start['ready_s']:.2f} s, max {start['ready_max_s']:.2f} s",
         f"`python -c pass` {start['python_pass_s']:.3f} s", ratio(start["ready_s"], start["python_pass_s"]),
         "≤ 1.5 s: " + ("met" if start["ready_max_s"] <= 1.5 else "NOT met")],
    ]
    niced = fig.get("niced")
    if niced:
        rows.append(["telemetry → setpoint at the relay, p50 / p99, `Nice=-10` (as the unit runs it)",
                     f"{_ms(niced['p50'])} / {_ms(niced['p99'])} ms", echo, ratio(niced["p99"], lat["e99"]),
                     "p99 ≤ 2 ms: " + ("met" if niced["p99"] <= 2000 else "NOT met")])
    rows.append([f"telemetry → setpoint at the relay, p50 / p99, nice 0 (n = {lat['n']})",
                 f"{_ms(lat['p50'])} / {_ms(lat['p99'])} ms", echo, ratio(lat["p99"], lat["e99"]),
                 "p99 ≤ 2 ms: " + ("met" if lat["p99"] <= 2000 else "NOT met")])
    if lat.get("i50") is not None:
        rows += [["… inside the daemon: socket read → send, p50 / p99", f"{_ms(lat['i50'])} / {_ms(lat['i99'])} ms",
                  "", "", ""],
                 ["… of which observation + policy + guard + encode + `sendto`",
                  f"{_ms(lat['c50'])} / {_ms(lat['c99'])} ms", "", "", ""]]
    cpu = fig["cpu"]
    rows += [
        [f"CPU flying at {cpu['setpoint_rate_hz']:.0f} Hz setpoints (20 Hz telemetry, real time)",
         f"{cpu['cpu_flying'] * 100:.1f} % of one core", f"the same daemon idle {cpu['cpu_idle'] * 100:.1f} %",
         ratio(cpu["cpu_flying"], cpu["cpu_idle"]), ""],
        ["RSS of the flying daemon", f"{cpu['rss_mb']:.1f} MB", f"bare python + numpy {fig['bare_rss_mb']:.1f} MB",
         ratio(cpu["rss_mb"], fig["bare_rss_mb"]), "≤ 80 MB: " + ("met" if cpu["rss_mb"] <= 80 else "NOT met")],
    ]
    return section("The daemon (`python -m supervisor.tools.bench`)", run, MARKDOWN_INTRO,
                   table(["figure", "this run", "baseline (same process)", "ratio", "goal"], rows), MARKDOWN_NOTES)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m supervisor.tools.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--markdown", action="store_true", help="print one markdown section (docs/benchmarks.md)")
    args = ap.parse_args(argv)
    from mission.tools.benchreport import RunInfo

    run = RunInfo.now()
    say = (lambda *a, **k: None) if args.markdown else print
    fig: dict[str, Any] = {}
    say("supervisor.tools.bench — daemon figures (each with a baseline from this process)\n", flush=True)
    inf = fig["inference"] = bench_inference()
    say(f"policy inference (12-64-64-3 tanh MLP, numpy): act {inf['act_us']:.1f} us, observation "
        f"{inf['observation_us']:.1f} us, both {inf['obs_plus_act_us']:.1f} us per setpoint; baseline one "
        f"64x12 matmul {inf['baseline_matmul_us']:.2f} us (ratio {inf['act_us'] / inf['baseline_matmul_us']:.1f}x)"
        f"   goal <= 50 us: {'met' if inf['act_us'] <= 50 else 'NOT met'}", flush=True)
    start = fig["start"] = bench_cold_start()
    say(f"cold start to READY=1: median {start['ready_s']:.3f} s (max {start['ready_max_s']:.3f} s); baseline "
        f"`python -c pass` {start['python_pass_s']:.3f} s   goal <= 1.5 s: "
        f"{'met' if start['ready_max_s'] <= 1.5 else 'NOT met'}", flush=True)
    sys.setswitchinterval(0.0005)
    lat = fly_and_measure(speedup=1.0, steps_u=1, window_s=10.0, label="latency", telemetry_hz=50.0)
    sample = np.array(lat["latencies_us"])
    echo = np.array(lat["echo_us"])
    p50, p99 = np.percentile(sample, [50, 99]) if len(sample) else (np.nan, np.nan)
    e50, e99 = np.percentile(echo, [50, 99])
    fig["latency"] = {"n": len(sample), "p50": float(p50), "p99": float(p99), "e50": float(e50), "e99": float(e99)}
    say(f"telemetry -> setpoint latency (LOCAL_POSITION_NED out of the relay to SET_POSITION_TARGET back, "
        f"n={len(sample)}, {lat['setpoint_rate_hz']:.0f} setpoints/s): p50 {p50 / 1000:.3f} ms, p99 "
        f"{p99 / 1000:.3f} ms (50 Hz telemetry, a setpoint on each); baseline bare UDP echo round trip "
        f"p50 {e50 / 1000:.3f} ms, p99 {e99 / 1000:.3f} ms"
        f"   goal p99 <= 2 ms: {'met' if p99 <= 2000 else 'NOT met'}", flush=True)
    if os.geteuid() == 0:  # the systemd unit runs the daemon at Nice=-10; measure that too when we may
        niced = fly_and_measure(speedup=1.0, steps_u=1, window_s=10.0, label="latency", telemetry_hz=50.0, nice=-10)
        n50, n99 = np.percentile(np.array(niced["latencies_us"]), [50, 99])
        fig["niced"] = {"p50": float(n50), "p99": float(n99)}
        say(f"  with the unit's Nice=-10: p50 {n50 / 1000:.3f} ms, p99 {n99 / 1000:.3f} ms   goal p99 <= 2 ms: "
            f"{'met' if n99 <= 2000 else 'NOT met'}", flush=True)
    inside = np.array(lat["inside_us"])
    if len(inside):
        i50, i99 = np.percentile(inside, [50, 99])
        c50, c99 = np.percentile(np.array(lat["compute_us"]), [50, 99])
        fig["latency"].update(i50=float(i50), i99=float(i99), c50=float(c50), c99=float(c99))
        say(f"  inside the daemon (from its flight log, n={len(inside)}): socket read to send p50 "
            f"{i50 / 1000:.3f} ms, p99 {i99 / 1000:.3f} ms; of which observation+policy+guard+encode+sendto p50 "
            f"{c50 / 1000:.3f} ms, p99 {c99 / 1000:.3f} ms", flush=True)
    cpu = fig["cpu"] = fly_and_measure(speedup=1.0, steps_u=10, window_s=10.0, label="cpu")
    say(f"CPU while flying at {cpu['setpoint_rate_hz']:.1f} Hz setpoints (20 Hz telemetry, real time): "
        f"{cpu['cpu_flying'] * 100:.1f} % of one core; baseline the same daemon idle {cpu['cpu_idle'] * 100:.1f} %",
        flush=True)
    bare = fig["bare_rss_mb"] = bare_rss_mb()
    say(f"RSS of the flying daemon: {cpu['rss_mb']:.1f} MB; baseline bare python + numpy {bare:.1f} MB "
        f"(daemon adds {cpu['rss_mb'] - bare:.1f} MB)   goal <= 80 MB: "
        f"{'met' if cpu['rss_mb'] <= 80 else 'NOT met'}", flush=True)
    if args.markdown:
        print(markdown(fig, run), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
