"""Per-flight log: one JSON object per line, flushed as written (a crash keeps what was flown).

Record kinds (field ``kind``): ``start`` (config, policy, mission legs), ``telemetry`` (position, velocity,
attitude, mode), ``setpoint`` (leg, observation, action, offset, setpoint, whether the guard intervened),
``event`` (state changes, errors, overrides), ``end`` (outcome and summary). Every record has ``t`` (wall
seconds since the flight started) and ``boot_s`` (autopilot time). ``read_log`` returns them back.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f" and np.all(np.isfinite(value)):
            return np.round(value.astype(np.float64), 6).tolist()  # the common case, without recursion
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, float | np.floating):
        f = float(value)
        return round(f, 6) if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


class FlightLog:
    """:param directory: where flight logs go (created if missing).
    :param name: file name stem; default ``flight-<UTC time>``."""

    def __init__(self, directory: str | Path, name: str | None = None) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        stem = name or time.strftime("flight-%Y%m%dT%H%M%SZ", time.gmtime())
        path = self.directory / f"{stem}.jsonl"
        n = 1
        while path.exists():
            n += 1
            path = self.directory / f"{stem}-{n}.jsonl"
        self.path = path
        self._fh = open(path, "w", encoding="utf-8")  # noqa: SIM115 - lives as long as the flight
        self._t0 = time.monotonic()
        #: time.monotonic() at t = 0 (CLOCK_MONOTONIC is system-wide: other processes can line up with it)
        self.monotonic_t0 = self._t0

    def write(self, kind: str, boot_s: float | None = None, **fields: Any) -> None:
        if self._fh.closed:
            return
        record = {"t": round(time.monotonic() - self._t0, 4), "boot_s": boot_s, "kind": kind}
        record.update(_jsonable(fields))
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """All records of a flight log; a torn last line (crash mid-write) is skipped, other bad lines raise."""
    records = []
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                break
            raise ValueError(f"{path}: line {i + 1} is not JSON ({exc.msg})") from None
    return records
