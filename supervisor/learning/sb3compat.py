"""Using stable-baselines3 quietly: no legacy-gym banner, no stray log folder."""

from __future__ import annotations

import sys


def hide_legacy_gym() -> None:
    """The legacy `gym` package (installed as a dependency of a dev tool) prints a deprecation banner when
    stable-baselines3 probes for it. SB3 needs only gymnasium; unless legacy gym is already loaded, hide it
    from that probe (SB3 treats the ImportError as "not installed"). Call before the first SB3 import."""
    if "gym" not in sys.modules:
        sys.modules["gym"] = None  # type: ignore[assignment]


def folderless_logger(model: object, verbose: int) -> None:
    """Without a tensorboard folder, SB3 gives each ``learn()`` a logger of its own, made with a new empty folder
    /tmp/SB3-<date-time> that nothing writes to or removes (one per training run, per tune trial, per test).
    Give ``model`` a logger that writes to stdout when ``verbose`` and to nowhere otherwise, with no folder;
    SB3 then keeps it for every ``learn()``."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose else []))  # type: ignore[attr-defined]
