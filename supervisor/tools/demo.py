"""`make demo` / `python -m supervisor.tools.demo`: the whole product on one machine, over loopback.

For each run (the shipped `evolved` policy, then the PID-only baseline with ``--no-policy``): start `sim-bridge`
with 5 N wind from the east at a speed-up, start `supervisor run`, upload the square mission with
`mission upload`, start the flight with `supervisor fly`, wait for it to finish, print a summary and write
the flight plot. Real processes and real sockets, exactly as an operator would run them.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
POLICY = Path(__file__).resolve().parents[1] / "policies" / "td3_v2.npz"  # the best shipped (docs/results.md)
LOOPBACK = "127.0.0.1"


class DemoError(RuntimeError):
    pass


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


class Proc:
    """A child process whose output lines are kept; ``wait_line`` waits (with a deadline) for a prefix."""

    def __init__(self, name: str, args: list[str], stream: str = "stderr") -> None:
        self.name = name
        self.lines: list[str] = []
        self._event = threading.Event()
        self._want = ""
        kw: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT}
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, *args], cwd=REPO, text=True, env=env, **kw)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if self._want and line.startswith(self._want):
                self._event.set()
        self._event.set()

    def wait_line(self, prefix: str, timeout_s: float) -> None:
        self._want = prefix
        if any(line.startswith(prefix) for line in self.lines):
            return
        self._event.wait(timeout_s)
        if not any(line.startswith(prefix) for line in self.lines):
            tail = "\n".join(self.lines[-15:])
            raise DemoError(f"{self.name} did not print {prefix!r} within {timeout_s:.0f} s:\n{tail}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(5)


def _cli(*args: str, timeout_s: float = 60.0) -> str:
    res = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    if res.returncode != 0:
        raise DemoError(f"{' '.join(args[:3])} failed ({res.returncode}): {res.stderr.strip() or res.stdout.strip()}")
    return res.stdout


def fly_once(label: str, policy: Path | None, out_dir: Path, speedup: float, wind: str) -> dict[str, Any]:
    """One complete run; returns the flight summary (see supervisor.plot.summarize)."""
    from supervisor.control import request
    from supervisor.flightlog import read_log
    from supervisor.plot import summarize

    work = Path(tempfile.mkdtemp(prefix=f"rlsup-demo-{label}-"))
    udp_port, tcp_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    sim = Proc("sim-bridge", ["-m", "sim_bridge.cli", "--listen", f"udpin:{LOOPBACK}:{udp_port}",
                              "--listen", f"tcp:{LOOPBACK}:{tcp_port}", "--wind", wind, "--speedup", str(speedup),
                              "--seed", "1"])
    daemon = None
    try:
        sim.wait_line("sim-bridge ready", 180)  # a fresh checkout compiles the simulator kernels first
        policy_cfg: dict[str, Any] = {"path": str(policy) if policy else None}
        if policy:
            # fly the policy with the contract it was trained with (the daemon refuses any other)
            from supervisor.policy import NumpyPolicy

            contract = NumpyPolicy.load(policy).contract
            policy_cfg.update(bounding_box_m=contract.bounding_box_m, scaling_factor=contract.scaling_factor,
                              steps_u=contract.steps_u)
        config = {"link": {"url": f"udpout:{LOOPBACK}:{udp_port}"},
                  "policy": policy_cfg,
                  "flight": {"takeoff": True, "end_action": "hold"},
                  "control": {"socket": str(work / "control.sock")},
                  "log": {"flight_dir": str(work / "flights"), "level": "warning"}}
        (work / "config.yaml").write_text(json.dumps(config))
        args = ["-m", "supervisor.cli", "run", "--config", str(work / "config.yaml")]
        daemon = Proc("supervisor", args + ([] if policy else ["--no-policy"]))
        daemon.wait_line("supervisor ready", 30)
        print(f"[{label}] sim-bridge (wind {wind} N@deg, {speedup:g}x) and supervisor running; uploading "
              f"{SQUARE.relative_to(REPO)}", flush=True)
        _cli("-m", "mission.cli", "upload", str(SQUARE), "--connect", f"tcp:{LOOPBACK}:{tcp_port}", "--quiet")
        sock = str(work / "control.sock")
        deadline = time.monotonic() + 30
        while True:
            st = request(sock, "status")["status"]
            if st["position_age_s"] is not None:
                break
            if time.monotonic() > deadline:
                raise DemoError(f"no telemetry at the daemon within 30 s: {st}")
            time.sleep(0.2)
        # --no-wait: this loop follows the flight itself, leg by leg
        print(f"[{label}] {_cli('-m', 'supervisor.cli', 'fly', '--socket', sock, '--no-wait').strip()}", flush=True)
        t0 = time.monotonic()
        last_leg = -1
        while True:
            st = request(sock, "status")["status"]
            if st["leg"] != last_leg and st["state"] == "flying":
                print(f"[{label}]   leg {st['leg']}/{st['legs']}", flush=True)
                last_leg = st["leg"]
            if st["state"] == "idle" and st["flights"] >= 1:
                break
            if time.monotonic() - t0 > 120:
                raise DemoError(f"flight not finished within 120 s: {st}")
            time.sleep(0.05)
        logs = sorted((work / "flights").glob("*.jsonl"))
        if not logs:
            raise DemoError("the daemon wrote no flight log")
        summary = summarize(read_log(logs[-1]))
        summary["wall_s"] = time.monotonic() - t0
        out_dir.mkdir(parents=True, exist_ok=True)
        png = out_dir / f"flight-{label}.png"
        force, _, heading = wind.partition("@")
        _cli("-m", "supervisor.cli", "plot", str(logs[-1]), "-o", str(png), "--mission", SQUARE.stem,
             "--wind", f"{force} N from {heading or 0}° (sim-bridge)")
        log_copy = out_dir / f"flight-{label}.jsonl"
        log_copy.write_bytes(logs[-1].read_bytes())
        summary["plot"] = str(png)
        summary["log"] = str(log_copy)
        if st["last_outcome"] != "completed":
            summary["error"] = st["last_error"]
        summary["reports"] = list(st.get("events") or [])
        return summary
    finally:
        if daemon is not None:
            daemon.stop()
        sim.stop()


def _print_summary(label: str, s: dict[str, Any]) -> None:
    from supervisor.plot import describe_lines
    from supervisor.report_format import aligned

    for text in s.get("reports", []):
        print(f"[{label}] daemon reported: {text[:300]}", flush=True)
    # describe_lines has the error line when there is one; the widths of both blocks agree by padding to one
    lines = describe_lines(s).splitlines() + aligned([("wall time", f"{s['wall_s']:.1f} s"),
                                                      ("plot", str(s["plot"]))]).splitlines()
    width = max(line.index(":") for line in lines)
    for line in lines:
        name, value = line.split(":", 1)
        print(f"[{label}]   {name + ':':<{width + 1}} {value.strip()}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m supervisor.tools.demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", default="demo-output", help="directory for plots and logs (default %(default)s)")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulator speed-up (default %(default)s)")
    parser.add_argument("--wind", default="5@90", help="wind FORCE_N@FROM_HEADING_DEG (default %(default)s)")
    parser.add_argument("--policy", default=str(POLICY),
                        help="policy file, flown with the contract it holds (default the shipped td3_v2.npz)")
    args = parser.parse_args(argv)
    out = Path(args.output)
    started = time.monotonic()
    runs: list[tuple[str, Path | None]] = []
    policy = Path(args.policy)
    if policy.exists():
        runs.append(("policy", policy))
    else:
        print(f"NOTE: the wind policy {policy} is missing (not trained/shipped yet): running only the "
              "--no-policy half of the demo", flush=True)
    runs.append(("no-policy", None))
    results = {}
    try:
        for label, pol in runs:
            results[label] = fly_once(label, pol, out, args.speedup, args.wind)
            _print_summary(label, results[label])
    except DemoError as exc:
        print(f"demo failed: {exc}", file=sys.stderr)
        return 1
    if "policy" in results:
        a, b = results["policy"], results["no-policy"]
        if a.get("path_deviation_mean_m") and b.get("path_deviation_mean_m"):
            ratio = a["path_deviation_mean_m"] / b["path_deviation_mean_m"]
            print(f"mean path deviation: policy {a['path_deviation_mean_m']:.3f} m vs PID-only "
                  f"{b['path_deviation_mean_m']:.3f} m (policy / PID-only = {ratio:.2f}; below 1 means the policy "
                  "helped)")
    print(f"demo finished in {time.monotonic() - started:.1f} s; plots in {out}/")
    return 0 if all(r["outcome"] == "completed" for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
