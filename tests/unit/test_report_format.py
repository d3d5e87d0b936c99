"""Summaries for people (supervisor.report_format): the unit from the key's suffix, the digits that mean
something, one column of values; the daemon's end-of-flight line printed a raw dict instead."""

from __future__ import annotations

import math

from supervisor.report_format import aligned, quantity, summary_inline, summary_lines


def test_units_and_digits_come_from_the_key() -> None:
    assert quantity("latency_p50_us", 2637.8294999176433) == ("latency p50", "2.64 ms")
    assert quantity("path_deviation_mean_m", 0.14289814924769687) == ("path deviation mean", "0.14 m")
    assert quantity("flight_time_s", 24.35) == ("flight time", "24.4 s")
    assert quantity("speed_mps", 2.0) == ("speed", "2.00 m/s")
    assert quantity("yaw_rad", math.pi / 2) == ("yaw", "90.0 °")
    assert quantity("path_time_ratio", 1.0259124333848038) == ("path time ratio", "1.03")
    assert quantity("time_ratio", 1.0) == ("time ratio", "1.00") and quantity("gain", 0.0036) == ("gain", "0.0036")
    assert quantity("legs", 5) == ("legs", "5") and quantity("completed", True) == ("completed", "yes")
    assert quantity("latency_p99_us", None) == ("latency p99", "-")
    assert quantity("x_m", float("nan")) == ("x", "-")


def test_lines_are_aligned_and_the_log_line_is_one_line() -> None:
    summary = {"legs_flown": 5, "latency_p50_us": 789.7, "latency_p99_us": None, "path_deviation_mean_m": 0.0446,
               "legs_detail": [1, 2]}
    assert summary_lines(summary).splitlines() == ["legs flown:          5", "latency p50:         0.79 ms",
                                                   "latency p99:         -", "path deviation mean: 0.04 m"]
    assert summary_inline(summary) == "legs flown 5, latency p50 0.79 ms, path deviation mean 0.04 m"
    assert aligned([("a", "1"), ("long name", "2")]) == "a:         1\nlong name: 2"


def test_the_demo_prints_each_run_as_aligned_lines(capsys) -> None:
    from supervisor.tools.demo import _print_summary

    s = {"outcome": "leg_timeout", "waypoints_reached": 3, "waypoints": 5, "path_deviation_mean_m": 0.1234,
         "flight_time_s": 24.35, "error": "leg 4: not reached within 120 s", "wall_s": 2.54, "plot": "/x/f.png"}
    _print_summary("policy", s)
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["[policy]   outcome:             leg_timeout",
                     "[policy]   waypoints reached:   3/5",
                     "[policy]   path deviation mean: 0.12 m",
                     "[policy]   flight time:         24.4 s",
                     "[policy]   error:               leg 4: not reached within 120 s",
                     "[policy]   wall time:           2.5 s",
                     "[policy]   plot:                /x/f.png"], lines
