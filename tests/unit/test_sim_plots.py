"""The square-path flights: tracking figures of the shipped gains and the plot-step picture."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.plots import SQUARE_M, fly_path, kinematic_minimum_s, path_metrics, plot_step_main


def test_kinematic_minimum_by_hand() -> None:
    # four 10 m legs at 3 m/s and 2.5 m/s^2: 4 * (10/3 + 3/2.5) = 4 * 4.5333 = 18.133 s
    wps = np.array(SQUARE_M)
    assert kinematic_minimum_s(wps, np.zeros(3), 3.0, 2.5) == pytest.approx(18.1333, abs=1e-4)


def test_shipped_gains_fly_the_square_like_ardupilot() -> None:
    # ArduPilot SITL on this task (DESIGN.md): mean cross-track 0.20 m, max 0.55 m, 0.98 x kinematic minimum,
    # peak 3.0 m/s; every run completes. Bands around those, in still air and 5 N from 8 headings.
    heads = [0.0] + [math.radians(45 * k) for k in range(8)]
    m = path_metrics(fly_path(wind_force_n=[0.0] + [5.0] * 8, wind_from_rad=heads))
    assert m.completed.all()
    assert np.all(m.mean_xtrack_m < 0.25)
    assert np.all(m.max_xtrack_m < 0.70)  # ~ the 0.635 m capture radius: the corner hand-over
    assert np.all((m.time_ratio > 0.95) & (m.time_ratio < 1.02))
    assert np.all(m.peak_speed_mps < 3.1)


def test_plot_step_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "square.png"
    assert plot_step_main(["-o", str(out), "--wind", "5", "--wind-from-deg", "90"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_step_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert plot_step_main(["-o", str(tmp_path / "x.png"), "--wind", "-1"]) == 2
    assert "--wind" in capsys.readouterr().err
    bad = tmp_path / "bad.parm"
    bad.write_text("NOT_A_PARAM,1\n")
    assert plot_step_main(["-o", str(tmp_path / "x.png"), "--params", str(bad)]) == 2
    assert "NOT_A_PARAM" in capsys.readouterr().err
    assert plot_step_main(["-o", str(tmp_path / "no-such-dir" / "x.png")]) == 1
