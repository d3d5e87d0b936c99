"""Rate limiting of the endpoint's log: a client that repeats itself cannot flood the operator's log.

Every log line of a kind (its level and its format string: never the values filled in, so a line naming a
new link, port or parameter each time is still one kind) may appear ``burst`` times per ``window_s`` wall
seconds; beyond that, lines of the kind are counted, and when the window ends one summary line says how
many were left out and repeats the last of them (which, for the malformed-data lines, carries the running
count of what was dropped). ArduPilot does the same for its own noisy reports
(MAVLink_routing::warn_about_message_for_other_component: once per 10 s).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

REPEAT_BURST = 3
REPEAT_WINDOW_S = 10.0
_SUMMARY_ATTR = "sim_bridge_repeat_summary"


@dataclass
class _Kind:
    window_start_s: float
    passed: int = 0
    suppressed: int = 0
    last: logging.LogRecord | None = None


class RepeatLimiter(logging.Filter):
    """A ``logging.Filter`` for one logger: at most ``burst`` lines of a kind per ``window_s``, then a summary.

    :param logger: the logger it filters (summaries are logged there)
    :param burst: lines of one kind let through per window (>= 1)
    :param window_s: the window in wall seconds (> 0)
    :param clock: monotonic time source (a test may pass its own)
    """

    def __init__(self, logger: logging.Logger, burst: int = REPEAT_BURST, window_s: float = REPEAT_WINDOW_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        if burst < 1 or not window_s > 0:
            raise ValueError(f"burst must be >= 1 and window_s > 0, got burst={burst!r}, window_s={window_s!r}")
        self.logger = logger
        self.burst = int(burst)
        self.window_s = float(window_s)
        self.clock = clock
        self._kinds: dict[tuple[int, str], _Kind] = {}

    @staticmethod
    def _key(record: logging.LogRecord) -> tuple[int, str]:
        # the kind, not the line: a spray from ever new source ports must not make every line new
        return (record.levelno, str(record.msg))

    def filter(self, record: logging.LogRecord) -> bool:
        if getattr(record, _SUMMARY_ATTR, False):
            return True
        now = self.clock()
        key = self._key(record)
        kind = self._kinds.get(key)
        if kind is None or now - kind.window_start_s >= self.window_s:
            if kind is not None:
                self._summarise(kind, now)
            kind = self._kinds[key] = _Kind(now)
        if kind.passed < self.burst:
            kind.passed += 1
            return True
        kind.suppressed += 1
        kind.last = record
        return False

    def flush(self, everything: bool = False) -> None:
        """Log the summary of every kind whose window has ended (``everything``: of every kind, e.g. at exit)."""
        now = self.clock()
        for key, kind in list(self._kinds.items()):
            if everything or now - kind.window_start_s >= self.window_s:
                self._summarise(kind, now)
                del self._kinds[key]

    def _summarise(self, kind: _Kind, now: float) -> None:
        if not kind.suppressed or kind.last is None:
            return
        self.logger.log(kind.last.levelno, "%d more like this in the last %.0f s, not shown; the last: %s",
                        kind.suppressed, max(now - kind.window_start_s, 0.0), kind.last.getMessage(),
                        extra={_SUMMARY_ATTR: True})
        kind.suppressed = 0
        kind.last = None
