"""Benchmark of the mission package: leg planning and file reading, each against a baseline in this process.

Run: ``python -m mission.bench``. Prints figures only; nothing here is asserted.
- legs: :func:`mission.legs.plan_legs` on the Langley path vs a plain-Python version of the same algorithm
  (lists and ``math``, no Leg objects) — what a minimal implementation would cost.
- YAML: :func:`mission.formats.loads_mission` (line marks, schema, model) on a 10 000-item file vs
  ``yaml.load`` with libyaml of the same text (parsing only) — the price of validation and line numbers.
- refusal of a 100 000-item file, and reading 10 000 items as ``.waypoints`` and as QGC ``.plan``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

import numpy as np
import yaml

from mission.formats import dumps_mission, loads_mission
from mission.legs import plan_legs
from mission.model import ItemKind, Mission, MissionError, MissionItem, Origin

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


def main() -> None:
    pts = np.array(LANGLEY_NED_M, dtype=float)
    n_legs = len(plan_legs(pts, 20.0))
    ours = _best_of(lambda: [plan_legs(pts, 20.0) for _ in range(50)], 5) / 50
    base = _best_of(lambda: [_plain_python_legs(LANGLEY_NED_M, 20.0) for _ in range(50)], 5) / 50
    print(f"legs: Langley path -> {n_legs} legs in {ours * 1e6:.0f} us ({n_legs / ours:,.0f} legs/s); "
          f"plain-Python baseline {base * 1e6:.0f} us; ratio {ours / base:.1f}x")

    items = [MissionItem.from_local_ned(ItemKind.WAYPOINT, (float(i % 100), float(i // 100), -10.0))
             for i in range(10_000)]
    mission = Mission(items=items, origin=Origin(-35.3632621, 149.1652374, 584.09))
    text = dumps_mission(mission, "yaml")
    ours = _best_of(lambda: loads_mission(text, "bench.yaml"), 3)
    base = _best_of(lambda: yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)), 3)
    print(f"yaml: 10 000 items ({len(text) / 1e6:.2f} MB) read and validated in {ours:.2f} s; "
          f"libyaml parse only {base:.2f} s; ratio {ours / base:.1f}x")

    wpl = dumps_mission(mission, "waypoints")
    t = _best_of(lambda: loads_mission(wpl, "bench.waypoints"), 3)
    print(f"waypoints: 10 000 items ({len(wpl) / 1e6:.2f} MB) read in {t:.2f} s")
    plan = json.dumps({"fileType": "Plan", "version": 1, "mission": {
        "version": 2, "plannedHomePosition": [-35.3632621, 149.1652374, 584.09],
        "items": [{"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                   "params": [0, 0, 0, None, -35.3632621 + i * 1e-6, 149.1652374, 10]} for i in range(10_000)]}})
    t = _best_of(lambda: loads_mission(plan, "bench.plan"), 3)
    print(f"plan: 10 000 items ({len(plan) / 1e6:.2f} MB) read in {t:.2f} s")

    huge = "version: 1\nitems:\n" + "  - {type: waypoint, north_m: 1, east_m: 2, alt_m: 10}\n" * 100_000

    def refuse() -> None:
        try:
            loads_mission(huge, "huge.yaml")
        except MissionError:
            return
        raise AssertionError("a 100 000-item mission was accepted")

    t = _best_of(refuse, 3)
    print(f"refusal: 100 000-item YAML ({len(huge) / 1e6:.1f} MB) refused in {t:.2f} s "
          f"(after reading the first 10 000 items)")


if __name__ == "__main__":
    main()
