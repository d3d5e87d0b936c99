"""The paper's reward, term by term, against numbers worked out by hand."""

import math

import numpy as np
import pytest

from supervisor.learning.reward import (
    Outcome,
    RewardConfig,
    classify,
    cross_track_error_m,
    kinematic_minimum_time_s,
    step_terms,
    terminal_reward,
    unit_vectors,
)
from supervisor.learning.wind import WindSpec

CFG = RewardConfig()


def test_time_term_is_minus_the_seconds_flown():
    t = step_terms(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2), np.zeros(2), np.zeros((2, 3)), [0.31, 0.12])
    np.testing.assert_allclose(t.time, [-0.31, -0.12])
    np.testing.assert_allclose(t.total, [-0.31, -0.12])


def test_turn_term_penalises_growing_absolute_yaw():
    # |psi| 0.1 -> 0.3: -(0.3 - 0.1) = -0.2; |psi| -0.3 -> 0.1: -(0.1 - 0.3) = +0.2
    t = step_terms(np.zeros((2, 3)), np.zeros((2, 3)), np.array([0.1, -0.3]), np.array([0.3, 0.1]),
                   np.zeros((2, 3)), 0.0)
    np.testing.assert_allclose(t.turn, [-0.2, 0.2])


def test_advance_is_unsigned_decimetres_and_cross_uses_the_leg_line():
    u = unit_vectors(np.array([[10.0, 0, 0]] * 3), np.zeros((3, 3)))  # leg flies south along -x
    np.testing.assert_allclose(u, [[-1, 0, 0]] * 3)
    p0 = np.array([[5.0, 0, 0], [5.0, 0, 0], [5.0, 0, 0]])
    p1 = np.array([[4.0, 0, 0],  # 1 m along the line: advance +10, cross 0
                   [6.0, 0, 0],  # 1 m away from the target: unsigned advance still +10
                   [2.0, 4.0, 0]])  # 3 m along, 4 m across: |dr| = 5 -> +50, |dr x u| = 4 -> -40
    t = step_terms(p0, p1, np.zeros(3), np.zeros(3), u, 0.31)
    np.testing.assert_allclose(t.advance, [10.0, 10.0, 50.0])
    np.testing.assert_allclose(t.cross, [0.0, 0.0, -40.0], atol=1e-12)
    np.testing.assert_allclose(t.total, [10 - 0.31, 10 - 0.31, 50 - 40 - 0.31])


def test_zero_length_leg_has_no_cross_penalty():
    u = unit_vectors(np.ones((1, 3)), np.ones((1, 3)))
    assert np.all(u == 0)


@pytest.mark.parametrize(
    ("err", "euler", "elapsed", "expected"),
    [
        ([0.5, 0.3, 0.0], [0, 0, 0], 3.0, Outcome.REACHED),  # 0.583 m < 0.635 m
        ([0.5, 0.4, 0.0], [0, 0, 0], 3.0, Outcome.RUNNING),  # 0.640 m
        ([1.0, 0, 0], [0.40, 0, 0], 3.0, Outcome.TIPPED),  # 0.40 > 1.5 * pi / 12 = 0.3927
        ([1.0, 0, 0], [0, -0.39, 0], 3.0, Outcome.RUNNING),  # pitch just inside
        ([1.0, 0, 0], [0, 0, 3.0], 3.0, Outcome.RUNNING),  # yaw is never tipping
        ([0, 15.01, 0], [0, 0, 0], 3.0, Outcome.OUT_OF_BOUNDS),  # 1.5 * 20 / 2 = 15 m
        ([0, 0, -14.9], [0, 0, 0], 3.0, Outcome.RUNNING),
        ([3.0, 0, 0], [0, 0, 0], 20.0, Outcome.TIMEOUT),
        ([0.1, 0, 0], [0.5, 0, 0], 20.0, Outcome.TIPPED),  # a crash beats everything
        ([0.1, 0, 0], [0, 0, 0], 20.0, Outcome.REACHED),  # reached on the last step counts
        ([math.nan, 0, 0], [0, 0, 0], 1.0, Outcome.OUT_OF_BOUNDS),
    ],
)
def test_classify(err, euler, elapsed, expected):
    out = classify(np.array([err], float), np.array([euler], float), np.array([elapsed]), CFG)
    assert Outcome(int(out[0])) == expected


def test_terminal_rewards():
    out = np.array([Outcome.RUNNING, Outcome.REACHED, Outcome.TIPPED, Outcome.OUT_OF_BOUNDS, Outcome.TIMEOUT])
    r = terminal_reward(out, np.array([1.0, 0.2, 3.0, 16.0, 2.5]), CFG)
    np.testing.assert_allclose(r, [0.0, 400.0, -400.0, -400.0, -25.0])
    r10 = terminal_reward(out, np.array([1.0, 0.2, 3.0, 16.0, 2.5]), RewardConfig(bounding_box_m=10.0))
    np.testing.assert_allclose(r10, [0.0, 200.0, -200.0, -200.0, -25.0])


def test_a_straight_leg_scores_the_papers_scale():
    # 9 m straight at constant speed in 29 RL steps of 0.31 s, then reached: 400 + 90 - 8.99
    path = np.zeros((30, 3))
    path[:, 0] = np.linspace(9.0, 0.0, 30)
    u = unit_vectors(path[:1], np.zeros((1, 3)))
    total = 0.0
    for k in range(29):
        total += step_terms(path[k:k + 1], path[k + 1:k + 2], np.zeros(1), np.zeros(1), u, 0.31).total[0]
    total += terminal_reward(np.array([Outcome.REACHED]), np.zeros(1), CFG)[0]
    assert total == pytest.approx(400 + 90 - 29 * 0.31)


def test_cross_track_error_and_kinematic_minimum():
    xte = cross_track_error_m(np.array([[5.0, 2.0, 0.0], [-3.0, -1.0, 0.0]]), np.zeros(3), np.array([10.0, 0, 0]))
    np.testing.assert_allclose(xte, [2.0, 1.0])
    assert kinematic_minimum_time_s(10.0, 3.0, 2.5) == pytest.approx(10 / 3 + 1.2)


def test_reward_config_rejects_nonsense():
    with pytest.raises(ValueError, match="timeout_s"):
        RewardConfig(timeout_s=0)


def test_wind_spec():
    rng = np.random.default_rng(0)
    f, h = WindSpec.parse("5@90").sample(rng, 3)
    np.testing.assert_allclose(f, 5.0)
    np.testing.assert_allclose(h, math.pi / 2)
    f, h = WindSpec.parse("0-5@0-360").sample(rng, 500)
    assert 0 <= f.min() and f.max() <= 5 and f.std() > 1
    assert 0 <= h.min() and h.max() <= 2 * math.pi
    f, _ = WindSpec.parse("none,5@0").sample(rng, 400)
    assert set(np.round(f, 6)) == {0.0, 5.0}
    for bad in ("", "5", "5@east", "-1@0", "5-3@0"):
        with pytest.raises(ValueError):
            WindSpec.parse(bad)


def test_corridor_bounds_for_chained_legs():
    from supervisor.learning.reward import segment_distance_m

    start, target = np.array([[18.0, 0, 0]]), np.zeros((1, 3))
    # 18 m from the target along x: beyond the per-axis training bound, inside the leg's corridor
    assert classify(start - target, np.zeros((1, 3)), np.zeros(1), CFG)[0] == Outcome.OUT_OF_BOUNDS
    d = segment_distance_m(start, start, target)
    assert classify(start - target, np.zeros((1, 3)), np.zeros(1), CFG, d)[0] == Outcome.RUNNING
    off = np.array([[9.0, 15.5, 0]])
    np.testing.assert_allclose(segment_distance_m(off, start, target), [15.5])
    np.testing.assert_allclose(segment_distance_m(np.array([[-2.0, 0, 0]]), start, target), [2.0])
    assert classify(off - target, np.zeros((1, 3)), np.zeros(1), CFG, segment_distance_m(off, start, target))[0] \
        == Outcome.OUT_OF_BOUNDS


def test_cross_weight_scales_only_the_cross_term():
    u = unit_vectors(np.array([[10.0, 0, 0]]), np.zeros((1, 3)))
    p0, p1 = np.array([[5.0, 0, 0]]), np.array([[2.0, 4.0, 0]])
    t1 = step_terms(p0, p1, np.zeros(1), np.zeros(1), u, 0.31)
    t2 = step_terms(p0, p1, np.zeros(1), np.zeros(1), u, 0.31, cross_weight=2.5)
    np.testing.assert_allclose(t2.cross, 2.5 * t1.cross)
    np.testing.assert_allclose([t2.time, t2.advance, t2.turn], [t1.time, t1.advance, t1.turn])
    with pytest.raises(ValueError):
        RewardConfig(cross_weight=-1.0)


def test_path_distance_is_the_nearer_of_the_leg_and_the_previous_leg():
    """The planned path at a turn (hand-computed): a leg (0,0)->(10,0) after one from (0,-10) to (0,0)."""
    from supervisor.learning.reward import path_distance_m

    start, target = np.zeros((3, 3)), np.tile([10.0, 0, 0], (3, 1))
    previous = np.array([[0.0, -10.0, 0], [0.0, -10.0, 0], [np.nan] * 3])
    # just captured the corner, still on the previous leg: 0.4 m off the new leg's line, 0 off the path
    # beside the new leg: 2 m off it, 3.6 m from the previous leg's end
    # the first point with no previous leg (a first leg): the leg's segment alone
    here = np.array([[0.0, -0.4, 0], [3.0, 2.0, 0], [0.0, -0.4, 0]])
    np.testing.assert_allclose(path_distance_m(here, start, target, previous), [0.0, 2.0, 0.4])
    np.testing.assert_allclose(cross_track_error_m(here, start[0], target[0]), [0.4, 2.0, 0.4])


def test_reward_config_measures_to_the_line_or_the_path_only():
    assert RewardConfig().xte_to == "line"
    with pytest.raises(ValueError, match="xte_to"):
        RewardConfig(xte_to="polyline")
