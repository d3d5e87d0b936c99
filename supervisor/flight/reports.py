"""What the flight core says: the daemon log, the last reports for `supervisor status`, the flight log's records.

A setpoint's repeating report (a policy failing at every setpoint) is throttled here; the flight's summary too.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.legs import Leg
from supervisor.flightlog import FlightLog
from supervisor.telemetry import Telemetry, mode_name

if TYPE_CHECKING:
    from supervisor.config import Config
    from supervisor.policy import Contract, NumpyPolicy

# the name the daemon's log lines carry (journald filters and the process tests read it): the flight core's
# one logger, kept from when it was one module
log = logging.getLogger("supervisor.executor")

# a setpoint report (policy fallback, guard intervention) said again within this many wall seconds is counted,
# not logged: a policy failing at every setpoint would write 3 warnings a second and push every other report
# out of `supervisor status`
REPEAT_REPORT_S = 10.0
# reports kept for `supervisor status`
KEEP_EVENTS = 20


class Reports:
    """The daemon-lifetime report channel: ``events`` (the latest reports), and the current flight's log."""

    def __init__(self, telemetry: Telemetry) -> None:
        self.telemetry = telemetry
        self.events: list[str] = []
        self.flight_log: FlightLog | None = None
        self._repeats: dict[str, list[Any]] = {}  # report kind -> [texts not logged since, when last logged]
        self._telemetry_count = 0

    def report(self, text: str, level: int = logging.WARNING) -> None:
        log.log(level, "%s", text)
        self.events.append(text)
        del self.events[:-KEEP_EVENTS]
        self.event("report", text=text)

    def event(self, what: str, **fields: Any) -> None:
        if self.flight_log is not None:
            self.flight_log.write("event", self.telemetry.boot_ms / 1000.0, event=what, **fields)

    def report_repeating(self, text: str) -> None:
        """A setpoint's report: logged the first time its kind (the text without its numbers) comes up, then
        at most once per ``REPEAT_REPORT_S`` with the count of those not logged in between."""
        kind = re.sub(r"-?\d[\d.e+-]*", "#", text)
        now = time.monotonic()
        seen = self._repeats.get(kind)
        if seen is not None and now - seen[1] < REPEAT_REPORT_S:
            seen[0] += 1
            return
        more = f" ({seen[0]} more like this in the last {now - seen[1]:.0f} s)" if seen and seen[0] else ""
        self._repeats[kind] = [0, now]
        self.report(text + more, logging.WARNING)

    def flush_repeats(self) -> None:
        """At the flight's end: how many of each repeating report were not logged since the last one."""
        for kind, (count, _at) in self._repeats.items():
            if count:
                self.report(f"{count} more like this since it was last logged: {kind}", logging.WARNING)
        self._repeats.clear()

    def log_telemetry(self, leg_index: int, every: int) -> None:
        """The flight log's telemetry record (every ``every``-th sample), written after the setpoint went out
        (off the latency path)."""
        if self.flight_log is None:
            return
        self._telemetry_count += 1
        if self._telemetry_count % every:
            return
        t = self.telemetry
        self.flight_log.write("telemetry", t.position_boot_ms / 1000.0, leg=leg_index,
                              position_ned_m=t.position_ned_m, velocity_ned_mps=t.velocity_ned_mps,
                              euler_rad=t.euler_rad, rates_body_radps=t.rates_body_radps, mode=mode_name(t.mode))


def write_start(flight_log: FlightLog, t: Telemetry, policy: NumpyPolicy | None, contract: Contract, config: Config,
                legs: Sequence[Leg], home_ned_m: np.ndarray) -> None:
    """The flight log's start record: what flies (policy file and hash, contract, configuration) and the
    legs as planned from where the legs begin."""
    flight_log.write("start", t.boot_ms / 1000.0, policy=policy.identity() if policy is not None else None,
                     monotonic_t0=flight_log.monotonic_t0, contract=contract.to_dict(), config=config.to_dict(),
                     legs=[{"index": lg.index, "start_ned_m": lg.start_ned_m, "target_ned_m": lg.target_ned_m,
                            "item_seq": lg.item_seq, "is_item_end": lg.is_item_end,
                            "corridor_half_width_m": lg.corridor_half_width_m,
                            "acceptance_radius_m": lg.acceptance_radius_m} for lg in legs],
                     position_ned_m=t.position_ned_m, home_ned_m=home_ned_m)


def flight_summary(flight_log: FlightLog | None, flight: int, outcome: str, legs: int, leg_index: int,
                   latencies_us: list[float]) -> dict[str, Any]:
    """The end record's summary: legs flown, setpoint latency, and the flight judged from its log."""
    lat = np.array(latencies_us) if latencies_us else np.array([np.nan])
    return {"legs_flown": max(leg_index, 0) if outcome != "completed" else legs,
            "legs": legs, "setpoints": len(latencies_us),
            "latency_p50_us": float(np.nanpercentile(lat, 50)) if latencies_us else None,
            "latency_p99_us": float(np.nanpercentile(lat, 99)) if latencies_us else None,
            **_judged(flight_log, flight, outcome)}


def _judged(flight_log: FlightLog | None, flight: int, outcome: str) -> dict[str, Any]:
    """The flight judged by supervisor.metrics from the log it has just written (path deviation, leg-line
    XTE, waypoints, time): the numbers `supervisor plot` gives for that log, by construction. Empty when
    there is no log to judge (it could not be written)."""
    from supervisor.flightlog import read_log
    from supervisor.metrics import judge_flight_log

    if flight_log is None or flight_log.failed:
        return {}
    try:
        judged = judge_flight_log(read_log(flight_log.path), outcome=outcome)
    except Exception as exc:  # the summary runs as the flight ends: never let it stop the end being recorded
        log.warning("flight %d: cannot judge the flight log %s (%s: %s)", flight, flight_log.path,
                    type(exc).__name__, exc)
        return {}
    if judged is None:
        return {}
    out = judged.metrics.as_dict()
    del out["outcome"]  # the end record's own
    return out
