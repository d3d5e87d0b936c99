"""supervisor.metrics on hand-computed tracks: how a flight is judged (DESIGN.md section 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.legs import line_distance_m, plan_legs, polyline_distance_m, segment_distance_m
from supervisor.metrics import (
    APPROACH,
    PATH,
    TAKEOFF,
    DeviationStats,
    FlightJudge,
    PlannedPath,
    judge_flight_log,
    judge_track,
    kinematic_minimum_time_s,
)

Z = -10.0
V, A = 3.0, 2.5  # the kinematic minimum's limits (the paper's WPNAV_SPEED / WPNAV_ACCEL)


def leg(start, target, end=True):
    return {"start_ned_m": [*start, Z], "target_ned_m": [*target, Z], "is_item_end": end}


def xyz(points):
    return np.array([[n, e, Z] for n, e in points], float)


def test_geometry_segment_line_and_polyline_by_hand():
    a, b = np.array([0.0, 0, 0]), np.array([10.0, 0, 0])
    p = np.array([[5.0, 2, 0], [-3.0, -1, 0], [13.0, 4, 0]])
    np.testing.assert_allclose(line_distance_m(p, a, b), [2.0, 1.0, 4.0])
    np.testing.assert_allclose(segment_distance_m(p, a, b), [2.0, math.hypot(3, 1), 5.0])  # clamped: 3-4-5
    np.testing.assert_allclose(segment_distance_m(p, a, a), np.linalg.norm(p, axis=1))  # a point
    square = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0]])
    np.testing.assert_allclose(polyline_distance_m(np.array([[12.0, 12, 0], [9, 0.3, 0], [5, 5, 0]]), square),
                               [math.hypot(2, 2), 0.3, 5.0])
    # a batch of vehicles, each on its own polyline (the second padded with its last vertex)
    batch = np.stack([square, np.array([[0.0, 0, 0], [0, 10, 0], [0, 10, 0]])])
    np.testing.assert_allclose(polyline_distance_m(np.array([[5.0, 1, 0], [5.0, 1, 0]]), batch), [1.0, 5.0])
    assert polyline_distance_m(np.array([3.0, 4, 0]), square[:1]) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="vertices_ned_m must have shape"):
        polyline_distance_m(np.zeros(3), np.zeros((0, 3)))


def test_straight_leg_with_a_known_offset():
    """A 2 m approach to the first waypoint, then a 20 m leg flown 0.5 m to its right, one sample a second."""
    legs = [leg((-2, 0), (0, 0)), leg((0, 0), (20, 0))]
    approach = [(-2, 0), (-1, 0.0)]
    on_leg = [(n, 0.5) for n in range(0, 21)]
    t = np.arange(len(approach) + len(on_leg), dtype=float)
    leg_of = np.array([0] * len(approach) + [1] * len(on_leg))
    on_path = np.arange(len(t)) >= len(approach)
    m = judge_track(legs, t, xyz(approach + on_leg), leg_of, on_path, [0, 1], "completed", V, A, start_s=0.0).metrics
    assert (m.path_deviation.mean_m, m.path_deviation.p95_m, m.path_deviation.max_m) == pytest.approx((0.5,) * 3)
    assert m.path_deviation.samples == 21 and m.approach_deviation.samples == 2
    assert m.approach_deviation.max_m == pytest.approx(0.0)
    assert m.leg_line_xte.mean_m == pytest.approx(0.5 * 21 / 23)
    assert m.completed and m.waypoints_reached == m.n_waypoints == 2 and m.legs_reached == 2
    assert m.time_s == pytest.approx(22.0) and m.approach_time_s == pytest.approx(2.0)
    assert m.path_time_s == pytest.approx(20.0)
    assert m.path_kinematic_min_s == pytest.approx(20 / 3 + 1.2)
    assert m.path_time_ratio == pytest.approx(20.0 / (20 / 3 + 1.2))
    assert m.outcome == "completed" and not m.tipped and not m.out_of_corridor


def test_cutting_the_corner_of_an_l_is_near_the_path_but_off_the_new_legs_line():
    """An L (north 10 m, then east 10 m). The vehicle switches to the second leg 1 m before the corner (a capture
    radius) and cuts it: to the planned path it is 0.3 m off, to the new leg's line 1 m, as computed by hand."""
    legs = [leg((0, 0), (0, 0)), leg((0, 0), (10, 0)), leg((10, 0), (10, 10))]
    pts = [(0, 0), (5, 0.0), (9, 0.3), (9.7, 1.0), (10, 5), (10, 10)]
    leg_of = [0, 1, 2, 2, 2, 2]
    #          path   leg line
    # (9, 0.3)   0.3  1.0 (north 10 - 9)
    # (9.7, 1)   0.3  0.3 (to leg 2's segment: north 10 - 9.7; to leg 1's: east 1.0)
    j = judge_track(legs, np.arange(6.0), xyz(pts), np.array(leg_of), np.ones(6, bool), [0, 1, 2], "completed", V, A)
    np.testing.assert_allclose(j.path_deviation_m, [0, 0, 0.3, 0.3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(j.leg_line_xte_m, [0, 0, 1.0, 0.3, 0, 0], atol=1e-6)
    m = j.metrics
    assert m.path_deviation.mean_m == pytest.approx(0.6 / 6) and m.path_deviation.max_m == pytest.approx(0.3)
    assert m.leg_line_xte.mean_m == pytest.approx(1.3 / 6) and m.leg_line_xte.max_m == pytest.approx(1.0)
    # the zero-length take-off leg is the first waypoint: no approach
    assert m.approach_deviation.samples == 0 and math.isnan(m.approach_deviation.mean_m)


def test_take_off_and_approach_are_counted_apart_from_the_path():
    """Samples before the legs (the daemon's climb) and before the first waypoint do not enter the path figures."""
    legs = [leg((-5, 0), (-3, 0), end=False), leg((-3, 0), (0, 0)), leg((0, 0), (10, 0))]
    pts = [(-5, 0)] * 3 + [(-4, 3.0), (-1, 2.0)] + [(2, 0.1), (6, 0.2), (10, 0.1)]
    leg_of = [-1, -1, -1, 0, 1, 2, 2, 2]
    on_path = [False] * 5 + [True] * 3
    t = np.array([0.0, 1, 2, 4, 6, 8, 10, 12])
    j = judge_track(legs, t, xyz(pts), np.array(leg_of), np.array(on_path), [0, 1, 2], "completed", V, A, start_s=3.0)
    np.testing.assert_array_equal(j.phase, [TAKEOFF] * 3 + [APPROACH] * 2 + [PATH] * 3)
    m = j.metrics
    assert m.path_deviation.samples == 3 and m.path_deviation.mean_m == pytest.approx(0.4 / 3)
    assert m.path_deviation.max_m == pytest.approx(0.2)
    assert m.approach_deviation.samples == 2 and m.approach_deviation.mean_m == pytest.approx(2.5)
    assert m.leg_line_xte.samples == 5  # the take-off is on no leg
    assert m.takeoff_time_s == pytest.approx(4.0)  # first climb sample -> first leg sample
    assert m.time_s == pytest.approx(12.0 - 3.0) and m.approach_time_s == pytest.approx(8.0 - 3.0)
    assert m.waypoints_reached == m.n_waypoints == 2 and m.legs_reached == m.n_legs == 3
    # the approach legs are in the kinematic minimum of the flight, not of the path
    assert m.kinematic_min_s == pytest.approx(2 * math.sqrt(2 / A) + 2 * math.sqrt(3 / A) + 10 / V + V / A)
    assert m.path_kinematic_min_s == pytest.approx(10 / V + V / A)


def test_p95_on_a_known_distribution():
    s = DeviationStats.of(np.arange(101) / 100.0)
    assert (s.mean_m, s.p95_m, s.max_m, s.samples) == pytest.approx((0.5, 0.95, 1.0, 101))
    empty = DeviationStats.of([])
    assert empty.samples == 0 and math.isnan(empty.mean_m) and math.isnan(empty.p95_m)
    # the same distribution as offsets of a track: 101 samples 0..1 m to the right of a 100 m leg
    legs = [leg((0, 0), (0, 0)), leg((0, 0), (100, 0))]
    pts = [(k, k / 100.0) for k in range(101)]
    m = judge_track(legs, np.arange(101.0), xyz(pts), np.ones(101, int), np.ones(101, bool), [0], "leg_timeout",
                    V, A).metrics
    assert (m.path_deviation.mean_m, m.path_deviation.p95_m, m.path_deviation.max_m) == pytest.approx(
        (0.5, 0.95, 1.0), abs=1e-6)
    assert not m.completed and m.outcome == "leg_timeout" and m.waypoints_reached == 1


def test_kinematic_minimum_on_a_known_polyline():
    """Rest to rest at 3 m/s, 2.5 m/s^2: the speed is reached in 1.2 s over 1.8 m, so a leg of 3.6 m or more is a
    trapezoid (L/v + v/a) and a shorter one a triangle (2 sqrt(L/a))."""
    np.testing.assert_allclose(kinematic_minimum_time_s([10.0, 3.6, 2.5, 0.0], V, A),
                               [10 / 3 + 1.2, 3.6 / 3 + 1.2, 2.0, 0.0])
    # the square's path split into 20 m box legs: a 30 m side becomes two 15 m legs
    legs = plan_legs([[0, 0, Z], [30, 0, Z], [30, 3, Z]], 20.0)
    path = PlannedPath.from_legs(legs)
    np.testing.assert_allclose(path.lengths_m, [15, 15, 3])
    judge = FlightJudge([path], V, A)
    assert judge.result(0, "unfinished").kinematic_min_s == pytest.approx(2 * (15 / 3 + 1.2) + 2 * math.sqrt(3 / A))
    with pytest.raises(ValueError, match="must be > 0"):
        kinematic_minimum_time_s(1.0, 0.0, A)
    with pytest.raises(ValueError, match="finite and >= 0"):
        kinematic_minimum_time_s(-1.0, V, A)


def test_a_batch_gives_each_flight_what_it_gives_alone():
    """fly() judges its runs as one batch, a step at a time; the daemon's log is one vehicle at once."""
    legs_a = [leg((0, 0), (0, 0)), leg((0, 0), (10, 0)), leg((10, 0), (10, 10))]
    legs_b = [leg((0, 0), (0, 0)), leg((0, 0), (0, 5))]
    rng = np.random.default_rng(0)
    tracks = [xyz(np.column_stack([np.linspace(0, 10, 40), rng.normal(0, 0.2, 40)])),
              xyz(np.column_stack([rng.normal(0, 0.2, 40), np.linspace(0, 5, 40)]))]
    legs_of = [np.r_[np.zeros(1, int), np.ones(30, int), 2 * np.ones(9, int)], np.r_[0, np.ones(39, int)]]
    on_path = np.arange(40) > 0
    judge = FlightJudge([PlannedPath.from_legs(legs_a), PlannedPath.from_legs(legs_b)], V, A, start_s=0.0)
    for k in range(40):
        if k < 25:
            judge.add([0, 1], float(k), np.stack([tracks[0][k], tracks[1][k]]), [legs_of[0][k], legs_of[1][k]],
                      [on_path[k], on_path[k]])
        else:  # the second flight ended (tipped): only the first is sampled
            judge.add([0], float(k), tracks[0][k], [legs_of[0][k]], [on_path[k]])
    batch = judge.results(["completed", "tipped"], [1.0, 2.0])
    for i, (legs, k) in enumerate(((legs_a, 40), (legs_b, 25))):
        alone = judge_track(legs, np.arange(float(k)), tracks[i][:k], legs_of[i][:k], on_path[:k], [],
                            ["completed", "tipped"][i], V, A, start_s=0.0).metrics
        assert batch[i].path_deviation == alone.path_deviation and batch[i].leg_line_xte == alone.leg_line_xte
        assert batch[i].time_s == alone.time_s == k - 1
        assert batch[i].path_time_s == alone.path_time_s == k - 2
    assert batch[1].tipped and batch[1].total_reward == 2.0


def test_the_corridor_outcomes_of_every_flier_are_one_word():
    judge = FlightJudge([PlannedPath.from_legs([leg((0, 0), (1, 0))])], V, A)
    assert judge.result(0, "out_of_bounds").out_of_corridor  # fly()
    assert judge.result(0, "corridor_breach").out_of_corridor  # the daemon
    assert judge.result(0, "tipped").tipped
    d = judge.result(0, "unfinished").as_dict()
    assert d["path_deviation_mean_m"] is None and d["path_deviation_samples"] == 0  # NaN is JSON null


def _daemon_log(reach_at: int = 3) -> list[dict]:
    """Records as the executor writes them: take-off telemetry (leg -1), the start record, flying; the sample that
    reached a leg is logged right after its leg_reached event (with the next leg's index)."""
    legs = [dict(leg((0, 0), (0, 0)), index=0), dict(leg((0, 0), (10, 0)), index=1)]
    recs = [{"kind": "event", "boot_s": 0.0, "event": "state", "state": "preflight"},
            {"kind": "telemetry", "boot_s": 0.5, "leg": -1, "position_ned_m": [0, 0, 0]},  # on the ground
            {"kind": "event", "boot_s": 1.0, "event": "state", "state": "takeoff"},
            {"kind": "telemetry", "boot_s": 1.0, "leg": -1, "position_ned_m": [0, 0, -2]},
            {"kind": "telemetry", "boot_s": 2.0, "leg": -1, "position_ned_m": [0, 0.2, -9.6]},
            {"kind": "start", "boot_s": 2.5, "legs": legs},
            {"kind": "event", "boot_s": 2.5, "event": "state", "state": "flying"},
            {"kind": "event", "boot_s": 2.5, "event": "leg_reached", "leg": 0}]
    for k in range(11):
        recs.append({"kind": "telemetry", "boot_s": 3.0 + k, "leg": 1, "position_ned_m": [k, 0.4, Z]})
    recs.append({"kind": "event", "boot_s": 13.1, "event": "leg_reached", "leg": 1})
    recs.append({"kind": "event", "boot_s": 13.1, "event": "state", "state": "ending"})
    recs.append({"kind": "telemetry", "boot_s": 13.0, "leg": 1, "position_ned_m": [10, 0.0, Z]})  # the reaching one
    recs.append({"kind": "telemetry", "boot_s": 14.0, "leg": 1, "position_ned_m": [11, 3.0, Z]})  # the end action
    recs.append({"kind": "end", "boot_s": 15.0, "outcome": "completed"})
    return recs


def test_a_flight_log_is_judged_by_phase_and_the_legs_end_at_the_state_change():
    j = judge_flight_log(_daemon_log())
    m = j.metrics
    assert m.outcome == "completed" and m.completed and m.waypoints_reached == 2
    np.testing.assert_array_equal(j.phase, [TAKEOFF] * 2 + [PATH] * 12)  # not the ground, not the end action
    # 11 samples 0.4 m off, the reaching one on the path
    assert m.path_deviation.mean_m == pytest.approx(4.4 / 12, abs=1e-6) and m.path_deviation.max_m == pytest.approx(
        0.4, abs=1e-6)
    assert m.time_s == pytest.approx(13.0 - 2.5) and m.takeoff_time_s == pytest.approx(2.0)
    assert judge_flight_log(_daemon_log(), outcome="abort").metrics.outcome == "abort"
    assert judge_flight_log([{"kind": "event", "boot_s": 0.0, "event": "state", "state": "idle"}]) is None


def test_fly_judges_its_runs_with_the_metrics_module():
    """fly() (evaluate's flights) samples every physics step into supervisor.metrics: the approach from a start
    off the path is reported apart, the paper's XTE is kept under its old name, and the corner hand-overs that
    put a vehicle on the path up to the capture radius off the new leg's line no longer count as error."""
    from supervisor.learning.batch import EpisodeConfig
    from supervisor.learning.evaluate import EXAMPLES_DIR, mission_path_ned_m
    from supervisor.learning.evaluate.scenarios import _legs
    from supervisor.learning.fly import RunSpec, fly, pid_only
    from supervisor.policy import Contract

    square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    start = square[0] + np.array([-3.0, 4.0, 0.0])
    run = RunSpec(_legs(square, 20.0, start), start, np.zeros(3), 5.0, math.radians(90))
    r = fly([run], pid_only, EpisodeConfig(contract=Contract.with_box(20.0)), seed=0)[0]
    m = r.metrics
    assert r.completed and m.completed and m.waypoints_reached == m.n_waypoints == r.n_waypoints == 5
    assert m.approach_deviation.samples > 0 and m.path_deviation.samples > 0
    assert m.approach_deviation.samples + m.path_deviation.samples == m.leg_line_xte.samples
    assert m.approach_time_s + m.path_time_s == pytest.approx(m.time_s) and r.time_s == m.time_s
    assert r.mean_xte_m == m.leg_line_xte.mean_m and r.max_xte_m == m.leg_line_xte.max_m
    assert r.kinematic_min_s == m.kinematic_min_s and m.total_reward == r.total_reward
    # one sample a 10 ms physics step
    assert m.leg_line_xte.samples == pytest.approx(m.time_s / 0.01, abs=1)
    assert m.path_deviation.mean_m < r.mean_xte_m and m.path_deviation.max_m < r.max_xte_m
    assert 0.9 < m.path_time_ratio < 1.2
