"""Pictures of a mission: top view (east right, north up) and altitude profile, with the legs marked."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from mission.formats import write_atomic
from mission.legs import Leg
from mission.model import Mission, MissionError


def plot_mission(mission: Mission, legs: Sequence[Leg], output: str | os.PathLike[str], title: str = "mission",
                 box_m: float | None = None) -> None:
    """Draw the mission's legs to a PNG, written atomically.

    :param mission: the mission (for the title and frame note)
    :param legs: its legs, from :func:`mission.legs.mission_legs`
    :param output: the image file to write
    :param title: figure title
    :param box_m: the bounding box the legs were planned with (m); default the mission's own
    :raises MissionError: nothing to draw, or the file cannot be written
    """
    if not legs:
        raise MissionError("the mission has no legs to plot (it needs at least two path points)")
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib import pyplot as plt

    starts = np.array([leg.start_ned_m for leg in legs])
    targets = np.array([leg.target_ned_m for leg in legs])
    ends = np.array([leg.is_item_end for leg in legs])
    path = np.vstack([starts[:1], targets])
    distance = np.concatenate([[0.0], np.cumsum([leg.length_m for leg in legs])])

    fig, (top, profile) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.1, 1]})
    top.plot(path[:, 1], path[:, 0], "-", color="tab:blue", lw=1.2, label="legs")
    top.plot(targets[~ends, 1], targets[~ends, 0], "o", ms=3, color="tab:orange", label="intermediate targets")
    top.plot(targets[ends, 1], targets[ends, 0], "s", ms=6, color="tab:red", label="mission items")
    top.plot(path[0, 1], path[0, 0], "^", ms=9, color="tab:green", label="start")
    for leg in legs:
        if leg.is_item_end:
            top.annotate(str(leg.item_seq), (leg.target_ned_m[1], leg.target_ned_m[0]), textcoords="offset points",
                         xytext=(4, 4), fontsize=8)
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8, loc="best")
    top.set_title("top view (labels: mission seq)")

    height = -path[:, 2]
    profile.plot(distance, height, "-", color="tab:blue", lw=1.2)
    profile.plot(distance[1:][~ends], height[1:][~ends], "o", ms=3, color="tab:orange")
    profile.plot(distance[1:][ends], height[1:][ends], "s", ms=6, color="tab:red")
    profile.set_xlabel("distance along the path (m)")
    profile.set_ylabel("height above home (m)")
    profile.grid(True, alpha=0.3)
    profile.set_title(f"altitude profile: {len(legs)} legs, {distance[-1]:.0f} m")
    frame = "local frame" if mission.origin is None else (
        f"origin {mission.origin.lat_deg:.6f}, {mission.origin.lon_deg:.6f}")
    box = mission.settings.bounding_box_m if box_m is None else box_m
    fig.suptitle(f"{title} ({frame}; bounding box {box:g} m, longest leg "
                 f"{max(leg.length_m for leg in legs):.1f} m)")
    fig.tight_layout()

    try:
        write_atomic(output, lambda f: fig.savefig(f, format="png", dpi=110))
    finally:
        plt.close(fig)
