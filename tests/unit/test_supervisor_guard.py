"""The guard: every setpoint passes here, so its rules are checked one by one and as properties."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from supervisor.guard import GuardLimits, distance_to_segment_m, guard_setpoint

START = np.array([0.0, 0.0, -10.0])
TARGET = np.array([20.0, 0.0, -10.0])
LIMITS = GuardLimits(max_offset_m=2.4, max_offset_rate_mps=10.0, corridor_half_width_m=10.0)


def test_plain_target_passes_unchanged():
    v = guard_setpoint(TARGET, START, TARGET, np.array([5.0, 0.5, -10.0]), None, 0.0, LIMITS)
    assert not v.brake and not v.events and not v.fallback
    np.testing.assert_allclose(v.setpoint_ned_m, TARGET)


def test_vehicle_outside_corridor_brakes_and_sends_nothing():
    v = guard_setpoint(TARGET, START, TARGET, np.array([5.0, 10.5, -10.0]), None, 0.0, LIMITS)
    assert v.brake and v.setpoint_ned_m is None
    assert "corridor breach" in v.events[0] and "10.50 m" in v.events[0]


def test_non_finite_candidate_falls_back_to_leg_target():
    for bad in ([np.nan, 0, -10], [np.inf, 1, 2], [1.0, 2.0]):
        v = guard_setpoint(np.array(bad), START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS)
        assert v.fallback and "non-finite" in v.events[0]
        np.testing.assert_allclose(v.setpoint_ned_m, TARGET)


def test_no_vehicle_position_sends_nothing():
    v = guard_setpoint(TARGET, START, TARGET, np.array([np.nan] * 3), None, 0.0, LIMITS)
    assert v.setpoint_ned_m is None and not v.brake


def test_offset_clipped_to_reach():
    v = guard_setpoint(TARGET + [5.0, -3.0, 0.1], START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS)
    np.testing.assert_allclose(v.offset_ned_m, [2.4, -2.4, 0.1])
    assert "clipped" in v.events[0]


def test_offset_rate_limited_against_previous():
    prev = np.zeros(3)
    v = guard_setpoint(TARGET + [2.0, 2.0, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), prev, 0.1, LIMITS)
    assert math.isclose(float(np.linalg.norm(v.offset_ned_m)), 1.0, rel_tol=1e-9)
    assert any("rate-limited" in e for e in v.events)


def test_setpoint_pulled_into_a_narrow_corridor():
    narrow = GuardLimits(max_offset_m=2.4, max_offset_rate_mps=10.0, corridor_half_width_m=1.0)
    v = guard_setpoint(TARGET + [0.0, 2.0, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, narrow)
    assert distance_to_segment_m(v.setpoint_ned_m, START, TARGET) <= 1.0 + 1e-9


finite = st.floats(-1e6, 1e6, allow_nan=False)
anything = st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf))


@settings(max_examples=300, deadline=None)
@given(cand=st.lists(anything, min_size=3, max_size=3), veh=st.lists(st.floats(-15, 25), min_size=3, max_size=3),
       prev=st.none() | st.lists(st.floats(-2.4, 2.4), min_size=3, max_size=3), dt=st.floats(0, 1))
def test_whatever_comes_in_what_goes_out_is_safe(cand, veh, prev, dt):
    vehicle = np.array(veh)
    v = guard_setpoint(np.array(cand), START, TARGET, vehicle, None if prev is None else np.array(prev), dt, LIMITS)
    if distance_to_segment_m(vehicle, START, TARGET) > LIMITS.corridor_half_width_m:
        assert v.brake and v.setpoint_ned_m is None
        return
    sp = v.setpoint_ned_m
    assert sp is not None and np.all(np.isfinite(sp))
    assert np.all(np.abs(sp - TARGET) <= LIMITS.max_offset_m + 1e-9)
    assert distance_to_segment_m(sp, START, TARGET) <= LIMITS.corridor_half_width_m + 1e-9
    if prev is not None:
        assert np.linalg.norm(v.offset_ned_m - np.array(prev)) <= LIMITS.max_offset_rate_mps * dt + 1e-9
