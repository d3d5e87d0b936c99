"""Wind conditions for training and evaluation episodes, written as the CLI spells them.

A spec is one or more comma-separated alternatives, each ``F@H`` with F the force in newtons and H the
heading in degrees clockwise from north that the wind comes FROM (as ArduPilot's SIM_WIND_DIR); either part
may be a range ``lo-hi`` drawn uniformly. Each episode picks one alternative uniformly, then draws inside it.

    "0" / "none"      no wind
    "5@90"            5 N from the east
    "0-5@0-360"       any magnitude up to 5 N from any heading
    "0,5@90"          half the episodes calm, half 5 N from the east
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindAlternative:
    force_n: tuple[float, float]
    from_heading_deg: tuple[float, float]

    @property
    def is_fixed(self) -> bool:
        return self.force_n[0] == self.force_n[1] and self.from_heading_deg[0] == self.from_heading_deg[1]


@dataclass(frozen=True)
class WindSpec:
    """A set of wind conditions, with optional gusts (rms force in N, the simulator's Dryden-type model)."""

    alternatives: tuple[WindAlternative, ...]
    gusts_rms_n: float = 0.0
    text: str = "0"

    @classmethod
    def parse(cls, text: str, gusts_rms_n: float = 0.0) -> WindSpec:
        """Parse ``text`` (see the module doc); raises ValueError naming the bad part."""
        if not isinstance(text, str) or not text.strip():
            raise ValueError(f"wind spec {text!r}: expected e.g. '5@90', '0-5@0-360' or 'none'")
        if not (math.isfinite(gusts_rms_n) and gusts_rms_n >= 0):
            raise ValueError(f"gusts {gusts_rms_n!r}: expected an rms force >= 0 N")
        alts = []
        for part in text.replace(" ", "").split(","):
            if part.lower() in ("none", "0", "calm"):
                alts.append(WindAlternative((0.0, 0.0), (0.0, 0.0)))
                continue
            force_text, sep, heading_text = part.partition("@")
            if not sep:
                raise ValueError(f"wind spec part {part!r}: expected FORCE_N@FROM_HEADING_DEG, e.g. 5@90")
            force = _range(force_text, part, "force (N)")
            heading = _range(heading_text, part, "heading (deg)")
            if force[0] < 0:
                raise ValueError(f"wind spec part {part!r}: force must be >= 0 N")
            alts.append(WindAlternative(force, heading))
        return cls(tuple(alts), float(gusts_rms_n), text)

    @property
    def is_fixed(self) -> bool:
        return len(self.alternatives) == 1 and self.alternatives[0].is_fixed

    def sample(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n draws: (force_n, from_heading_rad), each (n,)."""
        which = rng.integers(0, len(self.alternatives), size=n)
        u = rng.random((n, 2))
        force = np.empty(n)
        heading = np.empty(n)
        for i, k in enumerate(which):
            alt = self.alternatives[k]
            force[i] = alt.force_n[0] + u[i, 0] * (alt.force_n[1] - alt.force_n[0])
            heading[i] = alt.from_heading_deg[0] + u[i, 1] * (alt.from_heading_deg[1] - alt.from_heading_deg[0])
        return force, np.radians(heading)

    def to_dict(self) -> dict:
        """For policy metadata."""
        return {
            "spec": self.text,
            "alternatives": [
                {"force_n": list(a.force_n), "from_heading_deg": list(a.from_heading_deg)} for a in self.alternatives
            ],
            "gusts_rms_n": self.gusts_rms_n,
        }


def _range(text: str, part: str, what: str) -> tuple[float, float]:
    try:
        if "-" in text[1:]:
            cut = text.index("-", 1)
            lo, hi = float(text[:cut]), float(text[cut + 1:])
        else:
            lo = hi = float(text)
    except ValueError:
        raise ValueError(f"wind spec part {part!r}: {what} {text!r} is not a number or LO-HI range") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        raise ValueError(f"wind spec part {part!r}: {what} range {text!r} must be finite with lo <= hi")
    return lo, hi
