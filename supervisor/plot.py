"""`supervisor plot LOG -o flight.png`: a flight log as three panels — the track over the planned legs (top
view), the cross-track error over time, and the policy's setpoint offsets over time. Also the flight
summary (``summarize``) that the demo prints. matplotlib is imported only here, never by the daemon.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from supervisor.flightlog import read_log


def _cross_track_m(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0 else min(max(float((p - a) @ ab) / denom, 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Waypoints reached, cross-track error (mean/max over telemetry samples, horizontal+vertical), time."""
    start = next((r for r in records if r["kind"] == "start"), None)
    end = next((r for r in records if r["kind"] == "end"), None)
    legs = start["legs"] if start else []
    reached = [r for r in records if r["kind"] == "event" and r.get("event") == "leg_reached"]
    reached_legs = {r["leg"] for r in reached}
    items_total = sum(1 for lg in legs if lg["is_item_end"])
    items_reached = sum(1 for lg in legs if lg["is_item_end"] and lg["index"] in reached_legs)
    errors = []
    for r in records:
        if r["kind"] == "telemetry" and 0 <= r.get("leg", -1) < len(legs) and r.get("position_ned_m"):
            lg = legs[r["leg"]]
            errors.append(_cross_track_m(np.array(r["position_ned_m"], float), np.array(lg["start_ned_m"], float),
                                         np.array(lg["target_ned_m"], float)))
    flying = [r["boot_s"] for r in records if r["kind"] in ("telemetry", "setpoint") and r.get("boot_s") is not None]
    return {
        "outcome": end["outcome"] if end else "unfinished",
        "waypoints_reached": items_reached,
        "waypoints": items_total,
        "legs_reached": len(reached_legs),
        "legs": len(legs),
        "cross_track_mean_m": float(np.mean(errors)) if errors else None,
        "cross_track_max_m": float(np.max(errors)) if errors else None,
        "flight_time_s": float(flying[-1] - flying[0]) if len(flying) > 1 else 0.0,
        "setpoints": sum(1 for r in records if r["kind"] == "setpoint"),
        "error": end.get("error") if end else "",
    }


def time_series(records: list[dict[str, Any]], legs: list[dict[str, Any]]) -> dict[str, Any]:
    """The plot's time panels: cross-track error per telemetry sample and the setpoint offsets, each against
    autopilot seconds since the flight's first telemetry or setpoint record (one zero for both panels)."""
    tel = [r for r in records if r["kind"] == "telemetry" and r.get("position_ned_m") and r.get("boot_s") is not None
           and 0 <= r.get("leg", -1) < len(legs)]
    sps = [r for r in records if r["kind"] == "setpoint" and r.get("boot_s") is not None]
    times = [r["boot_s"] for r in tel + sps]
    t0 = min(times) if times else 0.0
    errs = [_cross_track_m(np.array(r["position_ned_m"], float), np.array(legs[r["leg"]]["start_ned_m"], float),
                           np.array(legs[r["leg"]]["target_ned_m"], float)) for r in tel]
    return {"cross_track_t_s": [r["boot_s"] - t0 for r in tel], "cross_track_m": errs,
            "offsets_t_s": [r["boot_s"] - t0 for r in sps],
            "offsets_ned_m": np.array([r["offset_ned_m"] for r in sps], float).reshape(-1, 3)}


def plot_flight(log_path: str | Path, output: str | Path) -> dict[str, Any]:
    """Draw a flight log to an image file; returns the summary.

    :raises ValueError: the log has no planned legs (not a flight log, or preflight failed).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = read_log(log_path)
    start = next((r for r in records if r["kind"] == "start"), None)
    if start is None:
        raise ValueError(f"{log_path}: no 'start' record (preflight never finished?)")
    legs = start["legs"]
    summary = summarize(records)
    tel = [r for r in records if r["kind"] == "telemetry" and r.get("position_ned_m")]
    sps = [r for r in records if r["kind"] == "setpoint"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax = axes[0]
    path = np.array([legs[0]["start_ned_m"]] + [lg["target_ned_m"] for lg in legs], float)
    ax.plot(path[:, 1], path[:, 0], "k--", lw=1, label="planned legs")
    ends = np.array([lg["target_ned_m"] for lg in legs if lg["is_item_end"]], float)
    if len(ends):
        ax.plot(ends[:, 1], ends[:, 0], "ks", ms=6, label="waypoints")
    if tel:
        p = np.array([r["position_ned_m"] for r in tel], float)
        ax.plot(p[:, 1], p[:, 0], "C0-", lw=1.5, label="flown track")
    if sps:
        s = np.array([r["setpoint_ned_m"] for r in sps], float)
        ax.plot(s[:, 1], s[:, 0], "C1.", ms=3, label="setpoints sent")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"track: {summary['waypoints_reached']}/{summary['waypoints']} waypoints, {summary['outcome']}")
    ax = axes[1]
    series = time_series(records, legs)
    ax.plot(series["cross_track_t_s"], series["cross_track_m"], "C0-")
    ax.set_xlabel("autopilot time since the flight's first record (s)")
    ax.set_ylabel("cross-track error (m)")
    mean = summary["cross_track_mean_m"]
    ax.set_title("cross-track error" + (f" (mean {mean:.2f} m)" if mean is not None else ""))
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    if sps:
        for i, name in enumerate(("north", "east", "down")):
            ax.step(series["offsets_t_s"], series["offsets_ned_m"][:, i], where="post", label=name)
        ax.legend(fontsize=8)
    ax.set_xlabel("autopilot time since the flight's first record (s)")
    ax.set_ylabel("setpoint offset from leg target (m)")
    ax.set_title("policy offsets" if start.get("policy") else "offsets (no policy: zero)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return summary
