"""Per-flight log: one JSON object per line, flushed as written (a crash keeps what was flown).

Record kinds (field ``kind``): ``start`` (config, policy, mission legs), ``telemetry`` (position, velocity,
attitude, mode), ``setpoint`` (leg, observation, action, offset, setpoint, whether the guard intervened),
``event`` (state changes, errors, overrides), ``end`` (outcome and summary). Every record has ``t`` (wall
seconds since the flight started) and ``boot_s`` (autopilot time). ``read_log`` returns them back.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("supervisor.flightlog")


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
        self.failed = ""  # why writing stopped, if it did
        self._t0 = time.monotonic()
        #: time.monotonic() at t = 0 (CLOCK_MONOTONIC is system-wide: other processes can line up with it)
        self.monotonic_t0 = self._t0

    def write(self, kind: str, boot_s: float | None = None, **fields: Any) -> None:
        """Append one record. A write that fails (a full SD card) is logged once and ends the log, never the
        flight: the flight log must not be what stops a vehicle being commanded or its end action."""
        if self._fh.closed or self.failed:
            return
        record = {"t": round(time.monotonic() - self._t0, 4), "boot_s": boot_s, "kind": kind}
        record.update(_jsonable(fields))
        try:
            self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
            self._fh.flush()
        except OSError as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            log.error("flight log %s: writing failed (%s); no more records this flight", self.path, self.failed)

    def close(self) -> None:
        if not self._fh.closed:
            try:
                self._fh.close()
            except OSError as exc:  # the last flush of a full disk
                log.error("flight log %s: closing failed (%s)", self.path, exc)


def prune(directory: str | Path, at_most: int) -> list[Path]:
    """Remove the oldest flight logs (by name: ``flight-<UTC>``) so that at most ``at_most`` remain.
    Returns what was removed. A file that cannot be removed is logged and left (it never stops a flight)."""
    def order(path: Path) -> tuple[str, int]:  # flight-<UTC>.jsonl, then flight-<UTC>-2.jsonl ... in one second
        base, dash, n = path.stem.rpartition("-")
        return (base, int(n)) if dash and n.isdigit() and base.startswith("flight-") else (path.stem, 1)

    logs = sorted(Path(directory).glob("flight-*.jsonl"), key=order)
    removed = []
    for path in logs[:max(len(logs) - max(at_most, 0), 0)]:
        try:
            path.unlink()
            removed.append(path)
        except OSError as exc:
            log.warning("flight log %s: cannot remove (%s)", path, exc)
    return removed


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """All records of a flight log; a torn last line (crash mid-write) is skipped, other bad lines raise."""
    records = []
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                break
            raise ValueError(f"{path}: line {i + 1} is not JSON ({exc.msg})") from None
        if not isinstance(record, dict) or not isinstance(record.get("kind"), str):
            raise ValueError(f"{path}: line {i + 1} is not a flight log record (a JSON object with a 'kind'): "
                             "not a supervisor flight log?")
        records.append(record)
    return records
