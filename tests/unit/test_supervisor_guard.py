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


def test_a_non_finite_yaw_sends_nothing_and_a_finite_one_goes_out_with_the_setpoint():
    """Issue 17.5: a yaw NaN at the flight's start rode on every setpoint (the guard never saw the yaw)."""
    for bad in (math.nan, math.inf, -math.inf):
        v = guard_setpoint(TARGET, START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS, yaw_rad=bad)
        assert v.setpoint_ned_m is None and v.yaw_rad is None and not v.brake
        assert "non-finite yaw" in v.events[0] and "nothing sent" in v.events[0]
    v = guard_setpoint(TARGET, START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS, yaw_rad=1.25)
    assert v.yaw_rad == 1.25 and v.setpoint_ned_m is not None
    v = guard_setpoint(TARGET, START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS)
    assert v.yaw_rad is None and v.setpoint_ned_m is not None  # no yaw asked for: none sent


def test_a_non_finite_leg_or_history_never_reaches_the_output():
    """The last check: whatever the leg, the previous offset or dt, what is returned to send is finite."""
    bad_target = np.array([20.0, np.nan, -10.0])
    v = guard_setpoint(TARGET, START, bad_target, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS)
    assert v.setpoint_ned_m is None and "nothing sent" in v.events[-1], v.events
    for prev, dt in ((np.array([np.nan, 0.0, 0.0]), 0.1), (np.zeros(3), math.nan), (np.zeros(3), math.inf)):
        v = guard_setpoint(TARGET + [1.0, 0, 0], START, TARGET, np.array([5.0, 0, -10.0]), prev, dt, LIMITS)
        assert v.setpoint_ned_m is None or np.all(np.isfinite(v.setpoint_ned_m)), (prev, dt, v)
        assert np.all(np.isfinite(v.offset_ned_m))


def test_offset_clipped_to_reach():
    v = guard_setpoint(TARGET + [5.0, -3.0, 0.1], START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, LIMITS)
    np.testing.assert_allclose(v.offset_ned_m, [2.4, -2.4, 0.1])
    assert "clipped" in v.events[0]


def test_offset_rate_limited_against_previous():
    prev = np.zeros(3)
    v = guard_setpoint(TARGET + [2.0, 2.0, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), prev, 0.1, LIMITS)
    assert math.isclose(float(np.linalg.norm(v.offset_ned_m)), 1.0, rel_tol=1e-9)
    assert any("rate-limited" in e for e in v.events)


def test_rate_limit_keeps_the_direction_and_lets_small_steps_through():
    prev = np.array([0.5, 0.0, 0.0])
    # 0.2 s at 10 m/s allows 2 m; asked for 2.55 m (between the limit and twice it): exactly 2 m, same direction
    v = guard_setpoint(TARGET + prev + [1.8, 1.8, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), prev, 0.2, LIMITS)
    np.testing.assert_allclose(v.offset_ned_m, prev + [math.sqrt(2), math.sqrt(2), 0.0], atol=1e-12)
    assert any("offset change 2.55 m rate-limited to 2.00 m" in e for e in v.events), v.events
    # within the limit: sent as asked, nothing reported
    v = guard_setpoint(TARGET + prev + [1.0, 1.0, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), prev, 0.2, LIMITS)
    np.testing.assert_allclose(v.offset_ned_m, prev + [1.0, 1.0, 0.0], atol=1e-12)
    assert not v.events


def test_the_corridor_ends_at_the_legs_ends():
    """On the leg's line but beyond its start or its target is outside the corridor (the segment, not the line)."""
    for beyond in (TARGET + [10.5, 0.0, 0.0], START - [10.5, 0.0, 0.0], TARGET + [7.5, 7.5, 0.0]):
        v = guard_setpoint(TARGET, START, TARGET, beyond, None, 0.0, LIMITS)
        assert v.brake and v.setpoint_ned_m is None, beyond
    for inside in (TARGET + [9.5, 0.0, 0.0], START - [6.0, 6.0, 0.0], np.array([10.0, 0.0, -0.5])):
        v = guard_setpoint(TARGET, START, TARGET, inside, None, 0.0, LIMITS)
        assert not v.brake and v.setpoint_ned_m is not None, inside
    assert distance_to_segment_m(TARGET + [3.0, 4.0, 0.0], START, TARGET) == 5.0
    assert distance_to_segment_m(np.array([-6.0, 8.0, -10.0]), START, TARGET) == 10.0
    assert distance_to_segment_m(np.array([7.0, -2.0, -10.0]), START, TARGET) == 2.0


def test_setpoint_pulled_into_a_narrow_corridor():
    narrow = GuardLimits(max_offset_m=2.4, max_offset_rate_mps=10.0, corridor_half_width_m=1.0)
    v = guard_setpoint(TARGET + [0.0, 2.0, 0.0], START, TARGET, np.array([5.0, 0, -10.0]), None, 0.0, narrow)
    assert distance_to_segment_m(v.setpoint_ned_m, START, TARGET) <= 1.0 + 1e-9


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The property test's own oracle: it must not share the guard's geometry, or a bug there passes both."""
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


finite = st.floats(-1e6, 1e6, allow_nan=False)
anything = st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf))


@settings(max_examples=300, deadline=None)
@given(cand=st.lists(anything, min_size=3, max_size=3), veh=st.lists(st.floats(-15, 25), min_size=3, max_size=3),
       prev=st.none() | st.lists(st.floats(-2.4, 2.4), min_size=3, max_size=3), dt=st.floats(0, 1),
       yaw=st.none() | anything)
def test_whatever_comes_in_what_goes_out_is_safe(cand, veh, prev, dt, yaw):
    vehicle = np.array(veh)
    v = guard_setpoint(np.array(cand), START, TARGET, vehicle, None if prev is None else np.array(prev), dt, LIMITS,
                       yaw_rad=yaw)
    if _segment_distance(vehicle, START, TARGET) > LIMITS.corridor_half_width_m:
        assert v.brake and v.setpoint_ned_m is None
        return
    assert not v.brake
    if yaw is not None and not math.isfinite(yaw):
        assert v.setpoint_ned_m is None  # every field that goes out is finite, the yaw too
        return
    assert v.yaw_rad == yaw
    sp = v.setpoint_ned_m
    assert sp is not None and np.all(np.isfinite(sp))
    np.testing.assert_allclose(v.offset_ned_m, sp - TARGET, atol=1e-9)
    assert np.all(np.abs(sp - TARGET) <= LIMITS.max_offset_m + 1e-9)
    assert _segment_distance(sp, START, TARGET) <= LIMITS.corridor_half_width_m + 1e-9
    if prev is not None:
        assert np.linalg.norm(v.offset_ned_m - np.array(prev)) <= LIMITS.max_offset_rate_mps * dt + 1e-9
