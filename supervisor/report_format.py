"""Numbers for people: a summary dict (the daemon's end-of-flight summary, `supervisor plot`'s, a status reply) as
``name: value unit`` lines, aligned, with the digits that mean something, or as one log line.

The unit comes from the key's suffix (the project's naming rule): ``latency_p50_us`` 2637.83 reads
``latency p50: 2.64 ms``, ``path_deviation_mean_m`` 0.1429 reads ``path deviation mean: 0.14 m``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

# key suffix -> (unit shown, factor, decimals): centimetres for distances, tenths of a second for times,
# microsecond latencies as milliseconds
_UNITS = (("_us", "ms", 1e-3, 2), ("_mps", "m/s", 1.0, 2), ("_rad", "°", 180.0 / math.pi, 1),
          ("_m", "m", 1.0, 2), ("_s", "s", 1.0, 1), ("_hz", "Hz", 1.0, 1))


def quantity(key: str, value: Any) -> tuple[str, str]:
    """``(name, "value unit")`` for one summary entry: the unit suffix dropped from the name, underscores as
    spaces, None as ``-``."""
    suffix, unit, factor, decimals = next((u for u in _UNITS if key.endswith(u[0])), ("", "", 1.0, None))
    name = key[: len(key) - len(suffix)]
    name = name.replace("_", " ")
    if value is None or value == "":
        return name, "-"
    if isinstance(value, bool):
        return name, "yes" if value else "no"
    if isinstance(value, int):
        return name, f"{value}{' ' + unit if unit else ''}"
    if isinstance(value, float):
        if not math.isfinite(value):
            return name, "-"
        if decimals is None:  # no unit (a ratio, a reward): hundredths, or 3 digits when smaller than that
            decimals = 2 if value == 0 or abs(value) >= 0.01 else None
        text = f"{value * factor:.{decimals}f}" if decimals is not None else f"{value:.3g}"
        return name, f"{text}{' ' + unit if unit else ''}"
    return name, str(value)


def aligned(pairs: Iterable[tuple[str, str]]) -> str:
    """``name: value`` lines, the values in one column."""
    pairs = list(pairs)
    width = max((len(name) for name, _ in pairs), default=0) + 1
    return "\n".join(f"{name + ':':<{width}} {value}" for name, value in pairs)


def summary_lines(summary: Mapping[str, Any], skip: Iterable[str] = ()) -> str:
    """A summary dict as aligned ``name: value unit`` lines (nested values and ``skip`` keys left out)."""
    left_out = set(skip)
    return aligned(quantity(k, v) for k, v in summary.items()
                   if k not in left_out and not isinstance(v, (Mapping, list, tuple)))


def summary_inline(summary: Mapping[str, Any], skip: Iterable[str] = ()) -> str:
    """The same on one line, for a log: ``name value unit, name value unit, …`` (what is None left out)."""
    left_out = set(skip)
    return ", ".join(" ".join(quantity(k, v)) for k, v in summary.items()
                     if k not in left_out and v is not None and not isinstance(v, (Mapping, list, tuple)))
