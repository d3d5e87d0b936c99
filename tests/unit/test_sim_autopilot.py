"""ArduPilot's shaping maths (AP_Math/control.cpp; sim_bridge.shaping), stateless, each against a hand value."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.shaping import (
    accel_to_lean_angles,
    inv_sqrt_controller,
    limit_accel_xy,
    shape_accel,
    shape_vel_accel,
    sqrt_controller,
    stopping_distance,
)


def test_sqrt_controller_hand_values() -> None:
    # p = 1, lim = 2.5: linear while |e| <= 2.5 / 1 = 2.5 m
    assert sqrt_controller(1.0, 1.0, 2.5, 0.0) == pytest.approx(1.0)
    # beyond: sqrt(2 * 2.5 * (10 - 1.25)) = sqrt(43.75) = 6.6144
    assert sqrt_controller(10.0, 1.0, 2.5, 0.0) == pytest.approx(6.6144, abs=1e-4)
    assert sqrt_controller(-10.0, 1.0, 2.5, 0.0) == pytest.approx(-6.6144, abs=1e-4)
    # p = 0: sqrt(2 * 2.5 * 4) = 4.4721
    assert sqrt_controller(4.0, 0.0, 2.5, 0.0) == pytest.approx(4.4721, abs=1e-4)
    # clamped to |e| / dt: 0.01 m in 0.1 s at most 0.1 m/s although p * e = 0.5 would ask more... p=50
    assert sqrt_controller(0.01, 50.0, 1000.0, 0.1) == pytest.approx(0.1)
    # no second-order limit: plain P
    assert sqrt_controller(3.0, 2.0, 0.0, 0.1) == pytest.approx(6.0)


def test_stopping_distance_hand_values() -> None:
    # v < a/p: v / p = 1 / 1 = 1 m (a/p = 2.5)
    assert stopping_distance(1.0, 1.0, 2.5) == pytest.approx(1.0)
    # v >= a/p: a/(2p^2) + v^2/(2a) = 1.25 + 9/5 = 3.05 m
    assert stopping_distance(3.0, 1.0, 2.5) == pytest.approx(3.05)
    assert stopping_distance(-3.0, 1.0, 2.5) == pytest.approx(-3.05)


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50), st.floats(0.1, 5.0), st.floats(0.1, 10.0))
def test_inverse_of_sqrt_controller(out: float, p: float, lim: float) -> None:
    e = inv_sqrt_controller(out, p, lim)
    assert sqrt_controller(e, p, lim, 0.0) == pytest.approx(out, rel=1e-9, abs=1e-9)


def test_shape_accel_limits_jerk() -> None:
    # jerk 5 m/s^3 over 0.1 s: the acceleration moves 0.5 m/s^2 at most
    assert shape_accel(10.0, 0.0, 5.0, 0.1) == pytest.approx(0.5)
    assert shape_accel(0.2, 0.0, 5.0, 0.1) == pytest.approx(0.2)


def test_shape_vel_accel_reaches_and_holds_the_velocity() -> None:
    v, a = 0.0, 0.0
    peak_a = 0.0
    for _ in range(800):
        a = shape_vel_accel(3.0, 0.0, v, a, -2.5, 2.5, 5.0, 0.01, False)
        v += a * 0.01
        peak_a = max(peak_a, a)
    assert v == pytest.approx(3.0, abs=1e-3) and peak_a <= 2.5 + 1e-12


def test_limit_accel_xy_keeps_cross_track_first() -> None:
    # moving north, asked 3 m/s^2 east and 3 north with a 2.5 limit: all 2.5 go east (cross-track)
    ax, ay, limited = limit_accel_xy(1.0, 0.0, 3.0, 3.0, 2.5)
    assert limited and ax == pytest.approx(0.0) and ay == pytest.approx(2.5)
    # within the limit: untouched
    assert limit_accel_xy(1.0, 0.0, 1.0, 1.0, 2.5) == (1.0, 1.0, False)


def test_accel_to_lean_angles() -> None:
    g = 9.81
    # forward accel g tan(15 deg) at yaw 0: pitch -15 deg (nose down), no roll
    roll, pitch = accel_to_lean_angles(g * math.tan(math.pi / 12), 0.0, 0.0, g)
    assert pitch == pytest.approx(-math.pi / 12) and roll == pytest.approx(0.0)
    # the same accel north while heading east is to the vehicle's left: roll left (negative)
    roll, pitch = accel_to_lean_angles(g * math.tan(math.pi / 12), 0.0, math.pi / 2, g)
    assert roll == pytest.approx(-math.pi / 12) and pitch == pytest.approx(0.0, abs=1e-12)
