"""Benchmark of the mission package: leg planning and file reading, each against a baseline in this process.

Run: ``python -m mission.tools.bench``. Prints figures only; nothing here is asserted.
- legs: :func:`mission.legs.plan_legs` on the Langley path vs a plain-Python version of the same algorithm
  (lists and ``math``, no Leg objects) — what a minimal implementation would cost.
- YAML: :func:`mission.formats.loads_mission` (line marks, schema, model) on a 10 000-item file vs
  ``yaml.load`` with libyaml of the same text (parsing only) — the price of validation and line numbers.
- refusal of a 100 000-item file, and reading 10 000 items as ``.waypoints`` and as QGC ``.plan``.
- transfers under loss (``--loss``, or ``--only loss``): the square mission uploaded and downloaded against a real
  ``sim-bridge`` process through a seeded loopback relay dropping 0, 20, 30 and 40 % of the datagrams each way,
  with the CLI's settings (1.5 s per try, 5 retries, 60 s + 1 s per item), each trial a fresh client as a
  ``mission upload`` run is: success rate and mean time, beside the same client with a fixed retry count (the
  client before issue 17: it gave up after 6 unanswered tries in a row, within 10 s + 1 s per item).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from mission.formats import dumps_mission, loads_mission
from mission.legs import plan_legs
from mission.model import ItemKind, Mission, MissionError, MissionItem, Origin
from mission.tools.lossy_relay import LossyRelay

LANGLEY_NED_M = [(0, 0, -30), (164.015, -0.019, -30), (165.642, 111.535, -30), (127.334, 165.736, -30),
                 (-187.282, 170.332, -45), (-192.031, 106.307, -45), (115.899, 100.864, -30),
                 (114.819, 26.809, -30), (-21.460, 32.605, -30)]


def _plain_python_legs(points: list[tuple[float, float, float]], box_m: float) -> list[tuple]:
    legs = []
    previous = points[0]
    for point in points[1:]:
        d = [b - a for a, b in zip(previous, point, strict=True)]
        length = math.sqrt(sum(v * v for v in d))
        n = max(math.ceil(length / box_m - 1e-9), 1)
        start = previous
        for k in range(1, n + 1):
            target = point if k == n else tuple(s + k / n * v for s, v in zip(start, d, strict=True))
            legs.append((previous, target, length / n))
            previous = target
    return legs


def _best_of(func: Callable[[], object], repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t)
    return best


def _start_sim_bridge(port: int) -> subprocess.Popen[str]:
    """A ``sim-bridge`` process listening on udpin:127.0.0.1:port, once it says it is ready (30 s at most)."""
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge.cli", "--listen", f"udpin:127.0.0.1:{port}"],
                            cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    ready = threading.Event()

    def pump() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("sim-bridge ready"):
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    if not ready.wait(30.0) or proc.poll() is not None:
        proc.kill()
        raise RuntimeError("sim-bridge did not start")
    return proc


def _timed_transfer(kind: str, port: int, items: list, adaptive: bool, item_timeout_s: float,
                    retries: int) -> tuple[bool, float, str]:
    """One upload or download through 127.0.0.1:port with a fresh client: (succeeded, seconds, why not)."""
    from pymavlink import mavutil

    from mission.transfer import MissionClient, MissionTransferError

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    client = MissionClient(conn, 1, 1, item_timeout_s=item_timeout_s, retries=retries,
                           deadline_s=None if adaptive else 10.0 + len(items), adaptive=adaptive)
    start = time.monotonic()
    try:
        if kind == "upload":
            client.upload_items(items)
        else:
            got = client.download_items()
            if len(got) != len(items):
                raise MissionTransferError(f"{len(got)} items, {len(items)} uploaded")
        return True, time.monotonic() - start, ""
    except MissionTransferError as exc:
        return False, time.monotonic() - start, str(exc).split(" (")[0]
    finally:
        conn.close()


def bench_loss(drops: tuple[float, ...] = (0.0, 0.2, 0.3, 0.4), trials: int = 5, item_timeout_s: float = 1.5,
               retries: int = 5, seed: int = 1, say: Callable[..., None] = print) -> list[dict[str, object]]:
    """Upload then download the square mission ``trials`` times per loss level and client; prints one row each.

    :param drops: fractions of datagrams dropped each way
    :param trials: transfers of each kind per level and client
    :param item_timeout_s: the client's wait per try (the CLI's 1.5 s)
    :param retries: the client's ``retries`` (the CLI's 5)
    :param seed: seed of the relay's first level (each level and client get their own)
    :param say: where the rows are printed as they come
    """
    os.environ.setdefault("MAVLINK20", "1")
    from mission.formats import load_mission
    from mission.mavlink_items import mission_to_wire

    home = Origin(-35.363262, 149.165237, 584.0)  # sim-bridge's default home
    items = mission_to_wire(load_mission(Path(__file__).parents[1] / "examples" / "square.yaml"), home=home)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    sim = _start_sim_bridge(port)
    rows: list[dict[str, object]] = []
    try:
        for level, drop in enumerate(drops):
            for adaptive in (True, False):
                relay = LossyRelay(port, drop=drop, seed=seed + 10 * level + int(adaptive))
                relay.start()
                outcome: dict[str, list[tuple[bool, float, str]]] = {"upload": [], "download": []}

                try:
                    # downloads of a mission stored without loss (what a failed upload leaves would count against
                    # them), then the uploads; a new MISSION_COUNT from us restarts an upload the vehicle still waits
                    # on, so a failed upload does not hold up the next one
                    ok, _, why = _timed_transfer("upload", port, items, adaptive, item_timeout_s, retries)
                    if not ok:
                        raise RuntimeError(f"the loss-free upload before the downloads failed: {why}")
                    for kind in ("download", "upload"):
                        outcome[kind] = [_timed_transfer(kind, relay.port, items, adaptive, item_timeout_s, retries)
                                         for _ in range(trials)]
                finally:
                    relay.close()
                row: dict[str, object] = {"drop": drop, "adaptive": adaptive}
                parts = []
                for kind, results in outcome.items():
                    good = [t for ok, t, _ in results if ok]
                    row[f"{kind}_ok"], row[f"{kind}_mean_s"] = len(good), (sum(good) / len(good) if good else None)
                    mean = f", mean {sum(good) / len(good):.1f} s" if good else ""
                    parts.append(f"{kind} {len(good)}/{len(results)} ok{mean}")
                    failures = [why for ok, _, why in results if not ok]
                    if failures:
                        parts[-1] += f" (e.g. {failures[0]})"
                rows.append(row)
                client_name = "adaptive" if adaptive else f"fixed {retries + 1} tries, 10 s + 1 s/item (before)"
                say(f"loss {drop:.0%} each way, {client_name}: {'; '.join(parts)}", flush=True)
    finally:
        sim.terminate()
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
    return rows


MARKDOWN_INTRO = """\
Leg planning and file reading, each against a baseline run in the same process: `plan_legs` on the Langley path
against a plain-Python version of the same loop that builds tuples instead of `Leg` objects (what a minimal
implementation would cost); reading a 10 000-item YAML file (line marks, schema check, model) against libyaml merely
parsing the same text (the price of validation and line numbers; the ratio is highest on a quiet machine, where
libyaml's own parse is fastest); reading 10 000 items as `.waypoints` and QGC `.plan`; refusing a 100 000-item
file. Best of several repetitions, wall time."""

LOSS_INTRO = """\
**Lossy links**: the square mission against a real `sim-bridge` through a seeded relay dropping the given share of
datagrams each way, with the CLI's settings (1.5 s per try, 5 retries), each transfer a fresh client as a `mission
upload` run is; "fixed count" is the same client giving up after 6 unanswered tries in a row within 10 s + 1 s per
item (the client before issue 17)."""

LOSS_NOTES = """\
Before the vehicle has answered anything there is no answer rate to go on, so at MISSION_COUNT only `--retries` + 1
tries are allowed (a vehicle that ignores the mission protocol fails as fast as before); raise `--retries` on a
radio known to be bad."""


def _outcome(rows: list[dict[str, object]], drop: object, adaptive: bool, kind: str, trials: int) -> str:
    for row in rows:
        if row["drop"] == drop and row["adaptive"] == adaptive:
            mean = row[f"{kind}_mean_s"]
            return f"{row[f'{kind}_ok']}/{trials}" + (f", {mean:.1f} s" if mean is not None else "")
    return "—"


def markdown(files: dict[str, float] | None, loss: list[dict[str, object]] | None, run, trials: int = 5) -> str:
    """The bench as one markdown section; ``files`` from :func:`bench_files`, ``loss`` from :func:`bench_loss`."""
    from mission.tools.benchreport import ratio, section, table

    parts = [MARKDOWN_INTRO]
    if files:
        f = files
        parts.append(table(["measurement", "this run", "baseline (same process)", "ratio"], [
            [f"Langley path → {f['legs']:.0f} legs", f"{f['legs_s'] * 1e6:.0f} µs",
             f"plain-Python loop {f['legs_base_s'] * 1e6:.0f} µs", ratio(f["legs_s"], f["legs_base_s"])],
            [f"10 000-item YAML ({f['yaml_mb']:.2f} MB) read and validated", f"{f['yaml_s']:.2f} s",
             f"libyaml parse only {f['yaml_base_s']:.2f} s", ratio(f["yaml_s"], f["yaml_base_s"])],
            [f"10 000 items as `.waypoints` ({f['waypoints_mb']:.2f} MB)", f"{f['waypoints_s']:.2f} s",
             f"libyaml parse of the YAML {f['yaml_base_s']:.2f} s", ratio(f["waypoints_s"], f["yaml_base_s"])],
            [f"10 000 items as `.plan` ({f['plan_mb']:.2f} MB)", f"{f['plan_s']:.2f} s",
             f"libyaml parse of the YAML {f['yaml_base_s']:.2f} s", ratio(f["plan_s"], f["yaml_base_s"])],
            [f"100 000-item YAML ({f['huge_mb']:.1f} MB) refused", f"{f['refuse_s']:.2f} s", "", ""],
        ]))
    if loss:
        drops = sorted({row["drop"] for row in loss})  # type: ignore[type-var]
        parts.append(LOSS_INTRO + f" Uploads and downloads ok of {trials} each per row, and their mean time.")
        parts.append(table(["loss each way", "upload", "download", "fixed count: upload", "fixed count: download"],
                           [[f"{d:.0%}", *(_outcome(loss, d, a, k, trials) for a in (True, False)
                                           for k in ("upload", "download"))] for d in drops]))
        parts.append(LOSS_NOTES)
    return section("Missions (`python -m mission.tools.bench`)", run, *parts)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m mission.tools.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--loss", action="store_true", help="also time transfers at 0/20/30/40 %% loss (minutes)")
    parser.add_argument("--only", choices=["files", "loss"], help="run only the file/leg figures or the loss ones")
    parser.add_argument("--trials", type=int, default=5, help="transfers of each kind per loss level (default 5)")
    parser.add_argument("--repeats", type=int, help="file figures: the best of this many runs (default 5 for the "
                        "legs, 3 for the files; 1 checks the bench quickly)")
    parser.add_argument("--markdown", action="store_true", help="print one markdown section (docs/benchmarks.md)")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be >= 1")
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be >= 1")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # so the sim-bridge child is stopped on the way out
    from mission.tools.benchreport import RunInfo

    run = RunInfo.now()
    say = (lambda *a, **k: None) if args.markdown else print
    files = loss = None
    if args.only != "loss":
        files = bench_files(say, args.repeats)
    if args.loss or args.only == "loss":
        loss = bench_loss(trials=args.trials, say=say)
    if args.markdown:
        print(markdown(files, loss, run, args.trials), end="")


def bench_files(say: Callable[..., None] = print, repeats: int | None = None) -> dict[str, float]:
    """The leg and file figures (seconds, MB); printed through ``say`` as they come. Each is the best of
    ``repeats`` runs (default: 5 for the legs, 3 for the files; 1 for a quick check of the bench itself)."""
    fig: dict[str, float] = {}
    leg_repeats, file_repeats = (5, 3) if repeats is None else (repeats, repeats)
    pts = np.array(LANGLEY_NED_M, dtype=float)
    n_legs = len(plan_legs(pts, 20.0))
    ours = _best_of(lambda: [plan_legs(pts, 20.0) for _ in range(50)], leg_repeats) / 50
    base = _best_of(lambda: [_plain_python_legs(LANGLEY_NED_M, 20.0) for _ in range(50)], leg_repeats) / 50
    fig.update(legs=n_legs, legs_s=ours, legs_base_s=base)
    say(f"legs: Langley path -> {n_legs} legs in {ours * 1e6:.0f} us ({n_legs / ours:,.0f} legs/s); "
        f"plain-Python baseline {base * 1e6:.0f} us; ratio {ours / base:.1f}x")

    items = [MissionItem.from_local_ned(ItemKind.WAYPOINT, (float(i % 100), float(i // 100), -10.0))
             for i in range(10_000)]
    mission = Mission(items=items, origin=Origin(-35.3632621, 149.1652374, 584.09))
    text = dumps_mission(mission, "yaml")
    ours = _best_of(lambda: loads_mission(text, "bench.yaml"), file_repeats)
    base = _best_of(lambda: yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)), file_repeats)
    fig.update(yaml_mb=len(text) / 1e6, yaml_s=ours, yaml_base_s=base)
    say(f"yaml: 10 000 items ({len(text) / 1e6:.2f} MB) read and validated in {ours:.2f} s; "
        f"libyaml parse only {base:.2f} s; ratio {ours / base:.1f}x")

    wpl = dumps_mission(mission, "waypoints")
    t = _best_of(lambda: loads_mission(wpl, "bench.waypoints"), file_repeats)
    fig.update(waypoints_mb=len(wpl) / 1e6, waypoints_s=t)
    say(f"waypoints: 10 000 items ({len(wpl) / 1e6:.2f} MB) read in {t:.2f} s")
    plan = json.dumps({"fileType": "Plan", "version": 1, "mission": {
        "version": 2, "plannedHomePosition": [-35.3632621, 149.1652374, 584.09],
        "items": [{"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                   "params": [0, 0, 0, None, -35.3632621 + i * 1e-6, 149.1652374, 10]} for i in range(10_000)]}})
    t = _best_of(lambda: loads_mission(plan, "bench.plan"), file_repeats)
    fig.update(plan_mb=len(plan) / 1e6, plan_s=t)
    say(f"plan: 10 000 items ({len(plan) / 1e6:.2f} MB) read in {t:.2f} s")

    huge = "version: 1\nitems:\n" + "  - {type: waypoint, north_m: 1, east_m: 2, alt_m: 10}\n" * 100_000

    def refuse() -> None:
        try:
            loads_mission(huge, "huge.yaml")
        except MissionError:
            return
        raise AssertionError("a 100 000-item mission was accepted")

    t = _best_of(refuse, file_repeats)
    fig.update(huge_mb=len(huge) / 1e6, refuse_s=t)
    say(f"refusal: 100 000-item YAML ({len(huge) / 1e6:.1f} MB) refused in {t:.2f} s "
        f"(after reading the first 10 000 items)")
    return fig


if __name__ == "__main__":
    main()
