"""The evaluation's figures (matplotlib, imported only here): track overlays, the error-for-time trade-off,
the polar plot of reward by wind heading, the degradation with wind force and the reward density."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supervisor.learning.evaluate.equal_time import curve, in_line_family, in_pid_family
from supervisor.learning.evaluate.report import EQUAL_TIME_SCENARIOS, time_deviation_points
from supervisor.learning.evaluate.runner import Evaluation
from supervisor.learning.evaluate.scenarios import ROTATED_SQUARE_DEG, SWEEP_HEADINGS_DEG


def write_figures(ev: Evaluation, out_dir: str | Path, rel_prefix: str = "figures") -> dict[str, str]:
    """Track overlays, polar plot of reward by heading, degradation curve, reward density. Returns
    {caption: relative path}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, str] = {}
    colours = {name: f"C{k}" for k, name in enumerate(ev.controllers)}

    def save(fig: object, name: str, caption: str) -> None:
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        figs[caption] = f"{rel_prefix}/{name}"

    for scenario, title in (("square", "square"), ("rotated", f"square turned {ROTATED_SQUARE_DEG:g} deg")):
        sq = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == scenario and c.heading_deg in (0, 90)
              and c.force_n > 0]
        if not sq:
            continue
        fig, axes = plt.subplots(1, len(sq), figsize=(5 * len(sq), 5))
        for ax, (i, c) in zip(np.atleast_1d(axes), sq, strict=True):
            for name in ev.controllers:
                r = ev.results[(i, name)][0]
                if len(r.track_ned_m):
                    ax.plot(r.track_ned_m[:, 1], r.track_ned_m[:, 0], color=colours[name], label=name, lw=1.2)
            run = c.runs[0]
            pts = np.array([leg.target_ned_m for leg in run.legs])
            ax.plot(pts[:, 1], pts[:, 0], "kx", ms=8)
            ax.set_title(f"{title}, {c.label}")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal")
            ax.legend()
        save(fig, f"tracks_{scenario}.png",
             f"{title[0].upper() + title[1:]} tracks (first start) under 5 N from 0 and 90 deg; x = leg targets")
    flown = [sc for sc in (*EQUAL_TIME_SCENARIOS, "tilt") if any(c.scenario == sc for c in ev.conditions)]
    panels = [(sc, time_deviation_points(ev, sc, in_pid_family)) for sc in flown]
    panels = [(sc, pid) for sc, pid in panels if pid]
    if panels:
        cols = min(3, len(panels))
        rows = -(-len(panels) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.3 * rows), squeeze=False)
        for ax in axes.flat[len(panels):]:
            ax.set_visible(False)
        for ax, (scenario, pid_pts) in zip(axes.flat, panels, strict=False):
            # PID-only's speed sweep and ref-line's lookahead sweep: what slowing down alone (or a hand-written
            # line follower) buys; each other controller is judged against them at its own time
            pc = curve(list(pid_pts.values()))
            ax.plot(pc[:, 0], pc[:, 1], "k--o", lw=1, ms=3, zorder=1, label="PID-only speed sweep")
            ax.plot(pc[:, 0], 0.4 * pc[:, 1], color="C3", lw=1, ls=":", label="goal: 0.4 x PID-only")
            line_pts = time_deviation_points(ev, scenario, in_line_family)
            if line_pts:
                lc = curve(list(line_pts.values()))
                ax.plot(lc[:, 0], lc[:, 1], "-s", color="0.55", lw=1, ms=3, zorder=1, label="ref-line lookahead sweep")
            for name in ev.controllers:
                if in_pid_family(name) or in_line_family(name):
                    continue
                pts = time_deviation_points(ev, scenario, lambda n, name=name: n == name)
                for t, d in pts.values():
                    ax.plot(t, d, "o", color=colours[name], ms=7, zorder=2)
                    ax.annotate(name, (t, d), textcoords="offset points", xytext=(5, 4), fontsize=8)
            ax.set_xlabel("flight time / kinematic minimum")
            ax.set_ylabel("mean path deviation (m)")
            ax.set_title(scenario, fontsize=10)
            ax.set_ylim(bottom=0)
            ax.legend(fontsize=7, loc="upper right")
        save(fig, "tradeoff.png", "Deviation for time: mean path deviation against flight time by scenario; the "
                                  "dashed line is PID-only flown slower, the grey one ref-line with other "
                                  "lookaheads, the dots the learned policies")
    lg = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "langley"]
    if lg:
        fig, axes = plt.subplots(1, len(lg), figsize=(5.5 * len(lg), 5.5))
        for ax, (i, c) in zip(np.atleast_1d(axes), lg, strict=True):
            for name in ev.controllers:
                r = ev.results[(i, name)][0]
                if len(r.track_ned_m):
                    ax.plot(r.track_ned_m[:, 1], r.track_ned_m[:, 0], color=colours[name], lw=1.0,
                            label=f"{name} ({r.waypoints_reached}/{r.n_waypoints} wp)")
            pts = np.array([leg.target_ned_m for leg in c.runs[0].legs if leg.is_item_end])
            ax.plot(pts[:, 1], pts[:, 0], "kx", ms=7)
            ax.set_title(f"Langley, {c.label}", fontsize=9)
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal")
            ax.legend(fontsize=8)
        save(fig, "tracks_langley.png", "Langley path tracks")
    polar = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "square" and c.force_n > 0]
    if polar:
        fig = plt.figure(figsize=(5.5, 5.5))
        ax = fig.add_subplot(projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        th = np.radians([c.heading_deg for _, c in polar] + [polar[0][1].heading_deg])
        for name in ev.controllers:
            vals = [np.mean([r.total_reward for r in ev.results[(i, name)]]) for i, _ in polar]
            ax.plot(th, vals + vals[:1], "o-", color=colours[name], label=name)
        ax.set_title("square: mean total reward by wind heading (5 N)")
        ax.legend(loc="lower right", fontsize=8)
        save(fig, "polar_square.png", "Mean square reward by the heading the 5 N wind comes from")
    sweep = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "sweep"]
    if sweep:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        forces = sorted({c.force_n for _, c in sweep})
        # one line per controller, the mean over the wind headings, shaded between the best and worst heading
        for ax, metric in ((axes[0], lambda r: r.total_reward), (axes[1], lambda r: r.mean_xte_m)):
            for name in ev.controllers:
                per = np.array([[np.mean([metric(r) for r in ev.results[(i, name)]])
                                 for f in forces for i, c in sweep if c.heading_deg == h and c.force_n == f]
                                for h in SWEEP_HEADINGS_DEG])  # (headings, forces)
                ax.plot(forces, per.mean(axis=0), "o-", ms=3, color=colours[name], label=name)
                ax.fill_between(forces, per.min(axis=0), per.max(axis=0), color=colours[name], alpha=0.12)
        axes[0].set_xlabel("wind force (N)")
        axes[0].set_ylabel("mean total reward (square)")
        axes[1].set_xlabel("wind force (N)")
        axes[1].set_ylabel("mean cross-track error (m)")
        axes[1].legend(fontsize=7)
        save(fig, "degradation.png", "Degradation with wind magnitude (square; mean over the winds from "
                                      "0/90/180/270 deg, shaded from the best to the worst heading)")
    single = [(i, c) for i, c in enumerate(ev.conditions) if c.scenario == "single"]
    if single:
        fig, axes = plt.subplots(1, len(single), figsize=(5.5 * len(single), 4))
        for ax, (i, c) in zip(np.atleast_1d(axes), single, strict=True):
            allr = np.concatenate([[r.total_reward for r in ev.results[(i, n)]] for n in ev.controllers])
            bins = np.linspace(allr.min() - 1, allr.max() + 1, 30)
            for name in ev.controllers:
                ax.hist([r.total_reward for r in ev.results[(i, name)]], bins=bins, alpha=0.5, density=True,
                        color=colours[name], label=name)
            ax.set_title(f"single legs, {c.label}")
            ax.set_xlabel("episode reward")
            ax.legend()
        save(fig, "reward_density.png", "Reward density over single training-distribution legs")
    return figs
