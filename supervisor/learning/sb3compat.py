"""Importing stable-baselines3 quietly."""

from __future__ import annotations

import sys


def hide_legacy_gym() -> None:
    """The legacy `gym` package (installed as a dependency of a dev tool) prints a deprecation banner when
    stable-baselines3 probes for it. SB3 needs only gymnasium; unless legacy gym is already loaded, hide it
    from that probe (SB3 treats the ImportError as "not installed"). Call before the first SB3 import."""
    if "gym" not in sys.modules:
        sys.modules["gym"] = None  # type: ignore[assignment]
