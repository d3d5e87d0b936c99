"""`supervisor plot LOG -o flight.png`: a flight log as three panels — the track over the planned legs (top
view), the distance to the planned path (and the paper's leg-line XTE) over time, and the policy's setpoint
offsets over time. Also the flight summary (``summarize``) that the demo prints; both judge the flight with
supervisor.metrics, as the daemon's end-of-flight summary does. matplotlib is imported only here, never by
the daemon.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from supervisor.flightlog import read_log
from supervisor.metrics import APPROACH, PATH, TAKEOFF, judge_flight_log


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The flight judged by supervisor.metrics (the numbers the daemon's end-of-flight summary gives for the
    same log: path deviation, the paper's leg-line XTE, waypoints, time; see FlightMetrics.as_dict), plus the
    whole log's span on the autopilot clock (``flight_time_s``, take-off included) and the setpoint count."""
    start = next((r for r in records if r["kind"] == "start"), None)
    end = next((r for r in records if r["kind"] == "end"), None)
    legs = start["legs"] if start else []
    judged = judge_flight_log(records)
    first, last = _flight_span(records)
    out: dict[str, Any] = judged.metrics.as_dict() if judged is not None else {}
    out.update({
        "outcome": end["outcome"] if end else "unfinished",
        "waypoints_reached": out.get("waypoints_reached", 0),
        "waypoints": sum(1 for lg in legs if lg["is_item_end"]),
        "legs_reached": out.get("legs_reached", 0),
        "legs": len(legs),
        "flight_time_s": last - first,
        "setpoints": sum(1 for r in records if r["kind"] == "setpoint"),
        "error": end.get("error") if end else "",
    })
    return out


def _flight_span(records: list[dict[str, Any]]) -> tuple[float, float]:
    """The autopilot times (s) of the log's first and last telemetry or setpoint record: what the flight time
    counts, and where the plot's time axis starts and ends."""
    flying = [r["boot_s"] for r in records if r["kind"] in ("telemetry", "setpoint") and r.get("boot_s") is not None]
    return (float(flying[0]), float(flying[-1])) if len(flying) > 1 else (0.0, 0.0)


def describe_lines(summary: dict[str, Any]) -> str:
    """The summary for an operator as aligned ``name: value unit`` lines (`supervisor plot`)."""
    from supervisor.report_format import aligned, quantity

    rows = [("outcome", str(summary["outcome"])),
            ("waypoints reached", f"{summary['waypoints_reached']}/{summary['waypoints']}")]
    keys = ("path_deviation_mean_m", "path_deviation_p95_m", "path_deviation_max_m", "approach_deviation_mean_m",
            "leg_line_xte_mean_m", "path_time_ratio", "flight_time_s", "setpoints")
    rows += [quantity(k, summary.get(k)) for k in keys if k in summary and summary.get(k) is not None]
    if summary.get("error"):
        rows.append(("error", str(summary["error"])))
    return aligned(rows)


def _metres(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def describe(summary: dict[str, Any]) -> str:
    """One line for an operator: outcome, waypoints, path deviation, the paper's XTE, time (demo, plot)."""
    ratio, approach = summary.get("path_time_ratio"), summary.get("approach_deviation_mean_m")
    return (f"{summary['outcome']}: waypoints reached {summary['waypoints_reached']}/{summary['waypoints']}, "
            f"path deviation {_metres(summary.get('path_deviation_mean_m'))} m mean, "
            f"{_metres(summary.get('path_deviation_p95_m'))} m p95, {_metres(summary.get('path_deviation_max_m'))} m "
            f"max from the first waypoint ("
            + (f"approach {_metres(approach)} m mean; " if approach is not None else "")
            + f"the paper's leg-line XTE {_metres(summary.get('leg_line_xte_mean_m'))} m mean), "
            + (f"{ratio:.2f}x the kinematic minimum from the first waypoint, " if ratio is not None else "")
            + f"flight time {summary['flight_time_s']:.1f} s (autopilot clock, take-off included)")


def time_series(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The plot's time panels: the judged samples (distance to the planned path, to the current leg's line, the
    phase) and the setpoint offsets, each against autopilot seconds since the flight's first telemetry or
    setpoint record (one zero for both panels, and the start of the summary's flight time)."""
    judged = judge_flight_log(records)
    sps = [r for r in records if r["kind"] == "setpoint" and r.get("boot_s") is not None]
    t0 = _flight_span(records)[0]  # the flight time's own start: the axis and the summary count the same span
    empty = np.zeros(0)
    return {"deviation_t_s": empty if judged is None else judged.time_s - t0,
            "path_deviation_m": empty if judged is None else judged.path_deviation_m,
            "leg_line_xte_m": empty if judged is None else judged.leg_line_xte_m,
            "phase": np.zeros(0, np.int8) if judged is None else judged.phase,
            "offsets_t_s": [r["boot_s"] - t0 for r in sps],
            "offsets_ned_m": np.array([r["offset_ned_m"] for r in sps], float).reshape(-1, 3)}


def plot_title(start: dict[str, Any], summary: dict[str, Any], mission: str | None = None,
               wind: str | None = None) -> str:
    """The figure's title: mission, policy, wind and the summary's flight time. The daemon's log names neither
    the mission (ArduPilot's mission has no name) nor the wind (a real vehicle's is not measured): the caller
    says them when it knows them (the demo does)."""
    policy = start.get("policy")
    if isinstance(policy, dict) and policy.get("path"):
        name = Path(str(policy["path"])).name
    else:
        name = "unnamed" if policy else "none (PID only)"
    return (f"{mission or 'mission from the autopilot'} · policy {name} · wind {wind or 'unknown'} · "
            f"flight time {summary['flight_time_s']:.1f} s (autopilot clock, take-off included)")


def plot_flight(log_path: str | Path, output: str | Path, mission: str | None = None,
                wind: str | None = None) -> dict[str, Any]:
    """Draw a flight log to an image file; returns the summary.

    :param mission: the mission's name for the title, when known
    :param wind: the wind for the title, when known (e.g. "5 N from 90°")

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
    series = time_series(records)
    t, phase = np.asarray(series["deviation_t_s"]), series["phase"]
    ax.plot(t, np.where(phase == PATH, series["path_deviation_m"], np.nan), "C0-", label="to the planned path")
    if (phase == APPROACH).any():
        ax.plot(t, np.where(phase == APPROACH, series["path_deviation_m"], np.nan), "C0:", label="(approach)")
    if (phase == TAKEOFF).any():  # on no leg yet: its distance to the path (the climb) would swamp the scale
        ax.axvspan(t[phase == TAKEOFF].min(), t[phase == TAKEOFF].max(), color="0.85", label="take-off")
    ax.plot(t, np.where(phase != TAKEOFF, series["leg_line_xte_m"], np.nan), "C2-", lw=0.8, alpha=0.7,
            label="to the current leg's line (paper)")
    ax.set_xlabel("autopilot time since the flight's first record (s)")
    ax.set_xlim(0.0, max(summary["flight_time_s"], 1e-3))
    ax.set_ylabel("distance (m)")
    mean, p95 = summary.get("path_deviation_mean_m"), summary.get("path_deviation_p95_m")
    ax.set_title("path deviation" + (f" (mean {mean:.2f} m, p95 {p95:.2f} m from the first waypoint)"
                                     if mean is not None else ""), fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    if sps:
        for i, name in enumerate(("north", "east", "down")):
            ax.step(series["offsets_t_s"], series["offsets_ned_m"][:, i], where="post", label=name)
        ax.legend(fontsize=8)
    ax.set_xlabel("autopilot time since the flight's first record (s)")
    ax.set_xlim(0.0, max(summary["flight_time_s"], 1e-3))
    ax.set_ylabel("setpoint offset from leg target (m)")
    ax.set_title("policy offsets" if start.get("policy") else "offsets (no policy: zero)")
    ax.grid(True, alpha=0.3)
    fig.suptitle(plot_title(start, summary, mission, wind), fontsize=11)
    fig.tight_layout()
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return summary
