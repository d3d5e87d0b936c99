"""`supervisor clone`: a contract v2 actor taught a v1 policy plus the slope feed-forward (DAgger), end to end on
the real batched simulator; the teacher's feed-forward checked on hand-made legs."""

import numpy as np
import pytest

from supervisor.learning import cli
from supervisor.learning.clone import CloneSettings, SlopedTeacher
from supervisor.policy import Contract, NumpyPolicy

TD3 = "supervisor/policies/td3.npz"


def _leg_inputs(z_target: float) -> tuple[np.ndarray, ...]:
    """One vehicle 5 m along an 18 m northbound leg from 30 m high, to z_target (NED)."""
    start = np.array([[0.0, 0.0, -30.0]])
    target = np.array([[18.0, 0.0, z_target]])
    position = np.array([[5.0, 0.0, -30.0]])
    return start, target, position, np.array([[3.0, 0.0, 0.0]])


def test_the_teacher_is_its_policy_on_a_flat_leg_and_holds_the_lines_height_on_a_sloped_one():
    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    teacher = SlopedTeacher(policy, contract, slope_lookahead_m=1.0, policy_vertical=True)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(1, contract.observation_size))
    flat = teacher(obs, *_leg_inputs(-30.0))
    np.testing.assert_array_equal(flat, policy.act(obs[:, :12]))
    # by default the vertical is the feed-forward alone: zero on a flat leg, the policy's horizontal kept
    default = SlopedTeacher(policy, contract, slope_lookahead_m=1.0)(obs, *_leg_inputs(-30.0))
    np.testing.assert_array_equal(default, [[flat[0, 0], flat[0, 1], 0.0]])
    climb = teacher(obs, *_leg_inputs(-31.8))  # 1.8 m up over 18 m: the line is 1.3 m below the target 1 m ahead
    leg = np.array([18.0, 0.0, -1.8])
    to_go = 18.0 * np.linalg.norm(leg) / 18.0 - 5.0 * np.linalg.norm(leg) / 18.0 - 1.0
    expected = flat[0, 2] + to_go * (1.8 / np.linalg.norm(leg)) / contract.max_offset_m
    assert climb[0, 2] == pytest.approx(min(expected, 1.0))
    assert climb[0, 2] > flat[0, 2]  # NED: the setpoint is put down towards the line, below the leg's end
    np.testing.assert_array_equal(climb[:, :2], flat[:, :2])


def test_the_teachers_feed_forward_leaves_legs_steeper_than_its_grade_limit_alone():
    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(2, contract.observation_size))
    start, target, position, velocity = (np.repeat(a, 2, axis=0) for a in _leg_inputs(-31.8))  # grade 0.1
    target[1, 2] = -36.0  # 6 m up over 18 m: grade 0.33, a climb to the waypoint's height
    gated = SlopedTeacher(policy, contract, slope_lookahead_m=1.0, max_grade=0.2)(obs, start, target, position,
                                                                                 velocity)
    ungated = SlopedTeacher(policy, contract, slope_lookahead_m=1.0)(obs, start, target, position, velocity)
    assert gated[0, 2] == ungated[0, 2] != 0.0  # within the limit: fed forward
    own = policy.act(obs[1:, :12])[0]
    np.testing.assert_allclose(gated[1], [own[0], own[1], 0.0], rtol=1e-12)  # steeper: nothing fed forward
    assert ungated[1, 2] != gated[1, 2]


def test_the_teachers_pass_through_leads_along_a_straight_continuation_only():
    from supervisor.observation import contract_observation

    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    start, target, position, velocity = _leg_inputs(-30.0)  # a level leg north
    rng = np.random.default_rng(1)
    euler, rates = rng.uniform(-0.1, 0.1, (1, 3)), rng.uniform(-0.1, 0.1, (1, 3))

    def observe(next_end):
        return contract_observation(contract, position, velocity, euler, rates, start, target,
                                    np.asarray(next_end, float), np.zeros((1, 3)))

    teacher = SlopedTeacher(policy, contract, slope_lookahead_m=1.0, pass_through=0.5)
    plain = SlopedTeacher(policy, contract, slope_lookahead_m=1.0)
    straight = observe([[38.0, 0.0, -30.0]])  # the next leg goes on north
    led, own = teacher(straight, start, target, position, velocity), plain(straight, start, target, position, velocity)
    np.testing.assert_allclose(led - own, [[min(0.5, 1.0 - own[0, 0]), 0.0, 0.0]], atol=1e-6)  # 0.5 north, clipped
    for next_end in ([[18.0, 20.0, -30.0]], [[0.0, 0.0, -30.0]], [[np.nan] * 3]):  # a turn, back, the last leg
        obs = observe(next_end)
        np.testing.assert_array_equal(teacher(obs, start, target, position, velocity),
                                      plain(obs, start, target, position, velocity))


def test_the_teachers_corner_lead_turns_early_into_the_next_leg_only_near_a_turn():
    from supervisor.observation import contract_observation

    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    start, target = np.array([[0.0, 0.0, -30.0]]), np.array([[18.0, 0.0, -30.0]])  # a level leg north
    velocity, euler, rates = np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3))

    def both(north_m, next_end):
        position = np.array([[north_m, 0.0, -30.0]])
        obs = contract_observation(contract, position, velocity, euler, rates, start, target,
                                   np.asarray(next_end, float), np.zeros((1, 3)))
        lead = SlopedTeacher(policy, contract, 1.0, corner_lead=0.2, corner_distance_m=2.0)
        plain = SlopedTeacher(policy, contract, 1.0)
        return (t(obs, start, target, position, velocity) for t in (lead, plain))

    east = [[18.0, 10.0, -30.0]]  # a 90 deg turn to the east
    led, own = both(17.0, east)  # 1 m to go: half the ramp
    np.testing.assert_allclose(led - own, [[0.0, 0.1, 0.0]], atol=1e-6)
    led, own = both(17.0, [[28.0, 10.0, -30.0]])  # a 45 deg turn: (45 - 20) / (80 - 20) of the lead
    np.testing.assert_allclose(led - own, 0.1 * 25 / 60 * np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2), atol=1e-6)
    led, own = both(17.0, [[28.0, 2.0, -30.0]])  # an 11 deg turn: none
    np.testing.assert_array_equal(led, own)
    for north_m, next_end in ((10.0, east), (17.0, [[28.0, 0.0, -30.0]]), (17.0, [[np.nan] * 3])):
        led, own = both(north_m, next_end)  # 8 m to go; straight on (no pass-through here); the last leg
        np.testing.assert_array_equal(led, own)


def test_the_teachers_cross_track_gain_shifts_the_setpoint_back_across_the_line():
    from supervisor.observation import contract_observation

    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    start, target = np.array([[0.0, 0.0, -30.0]]), np.array([[18.0, 0.0, -30.0]])  # a level leg north
    position, velocity = np.array([[5.0, 0.5, -30.4]]), np.zeros((1, 3))  # 0.5 m east of it (and 0.4 m high)
    obs = contract_observation(contract, position, velocity, np.zeros((1, 3)), np.zeros((1, 3)), start, target,
                               np.full((1, 3), np.nan), np.zeros((1, 3)))
    gained = SlopedTeacher(policy, contract, 1.0, cross_track_gain=0.5)(obs, start, target, position, velocity)
    plain = SlopedTeacher(policy, contract, 1.0)(obs, start, target, position, velocity)
    np.testing.assert_allclose((gained - plain) * contract.max_offset_m, [[0.0, -0.25, 0.0]], atol=1e-6)
    # saturating: 3 m per m near the line, never more than 0.3 m: 3 * 0.5 / (1 + 3 * 0.5 / 0.3) = 0.25 m at 0.5 m
    stiff = SlopedTeacher(policy, contract, 1.0, cross_track_gain=3.0, cross_track_limit_m=0.3)
    np.testing.assert_allclose((stiff(obs, start, target, position, velocity) - plain) * contract.max_offset_m,
                               [[0.0, -0.25, 0.0]], atol=1e-6)
    near = np.array([[5.0, 0.02, -30.0]])  # 2 cm off: 3 * 0.02 / (1 + 0.2) = 0.05 m, nearly the full gain
    obs = contract_observation(contract, near, velocity, np.zeros((1, 3)), np.zeros((1, 3)), start, target,
                               np.full((1, 3), np.nan), np.zeros((1, 3)))
    shifted = stiff(obs, start, target, near, velocity) - SlopedTeacher(policy, contract, 1.0)(obs, start, target,
                                                                                             near, velocity)
    np.testing.assert_allclose(shifted * contract.max_offset_m, [[0.0, -0.05, 0.0]], atol=1e-6)


def test_the_teachers_cross_track_damping_leans_against_the_drift_across_the_line():
    """On the line (c = 0) but drifting east at 0.4 m/s across a north leg, with D = 0.5 s the offset fed back is
    e = 0.2 m: 3 * 0.2 / (1 + 3 * 0.2 / 0.3) = 0.2 m west; moving along the leg, or with D = 0, nothing."""
    from supervisor.observation import contract_observation

    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    start, target = np.array([[0.0, 0.0, -30.0]]), np.array([[18.0, 0.0, -30.0]])  # a level leg north
    position = np.array([[5.0, 0.0, -30.0]])
    plain = SlopedTeacher(policy, contract, 1.0, cross_track_gain=3.0, cross_track_limit_m=0.3)
    damped = SlopedTeacher(policy, contract, 1.0, cross_track_gain=3.0, cross_track_limit_m=0.3,
                           cross_track_damping_s=0.5)

    def shift(velocity):
        velocity = np.array([velocity], float)
        obs = contract_observation(contract, position, velocity, np.zeros((1, 3)), np.zeros((1, 3)), start, target,
                                   np.full((1, 3), np.nan), np.zeros((1, 3)))
        return (damped(obs, start, target, position, velocity) - plain(obs, start, target, position, velocity)) \
            * contract.max_offset_m

    np.testing.assert_allclose(shift([0.0, 0.4, 0.0]), [[0.0, -0.2, 0.0]], atol=1e-6)
    np.testing.assert_allclose(shift([2.0, 0.0, 0.3]), [[0.0, 0.0, 0.0]], atol=1e-9)  # along the leg, and climbing


def test_the_teachers_corner_brake_slows_for_a_turn_only_when_leaning_hard():
    """2 m before a 90 deg turn with a 4 m brake distance the hump is 4 * 0.5 * 0.5 = 1; rolled so that
    tan(roll) = 0.9 tan(ANGLE_MAX), the load is (0.9 - 0.8) / 0.2 = 0.5: the setpoint is pulled back along the
    leg by 0.7 * 0.5 = 0.35 action units. Upright, straight on, or at the waypoint itself: nothing."""
    import math

    from supervisor.observation import contract_observation

    policy = NumpyPolicy.load(TD3)
    contract = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    start, target = np.array([[0.0, 0.0, -30.0]]), np.array([[18.0, 0.0, -30.0]])  # a level leg north
    velocity, rates = np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3))
    hard_roll = math.atan(0.9 * math.tan(math.radians(15.0)))

    def brake_shift(north_m, next_end, roll_rad):
        position = np.array([[north_m, 0.0, -30.0]])
        obs = contract_observation(contract, position, velocity, np.array([[roll_rad, 0.0, 0.0]]), rates, start,
                                   target, np.asarray(next_end, float), np.zeros((1, 3)))
        braked = SlopedTeacher(policy, contract, 1.0, corner_brake=0.7, corner_brake_distance_m=4.0,
                               corner_brake_lean=0.8, angle_max_rad=math.radians(15.0))
        plain = SlopedTeacher(policy, contract, 1.0)
        return braked(obs, start, target, position, velocity) - plain(obs, start, target, position, velocity)

    east = [[18.0, 10.0, -30.0]]
    np.testing.assert_allclose(brake_shift(16.0, east, hard_roll), [[-0.35, 0.0, 0.0]], atol=1e-5)
    for north_m, next_end, roll in ((16.0, east, 0.0), (16.0, [[28.0, 0.0, -30.0]], hard_roll),
                                    (18.0, east, hard_roll), (12.0, east, hard_roll)):
        np.testing.assert_allclose(brake_shift(north_m, next_end, roll), 0.0, atol=1e-9)


def test_the_teacher_shows_its_policy_the_lean_scaled_as_that_policy_was_trained():
    """On the octa the student's lean is scaled by its 30 deg ANGLE_MAX, the T-18's td3 was trained on 15 deg:
    the teacher hands td3 its own scaling, so on a lean inside 15 deg it acts as td3 does on the paper's
    contract, and beyond it td3 sees its clip."""
    import math

    from supervisor.learning.common.settings import RunSettings
    from supervisor.observation import scale_observation, unscale_observation

    policy = NumpyPolicy.load(TD3)
    paper = Contract.with_box(20.0, scaling_factor=0.12, version=2)
    wide = RunSettings(contract_version=2, params={"ANGLE_MAX": 3000.0}).contract()
    rng = np.random.default_rng(7)
    raw = unscale_observation(rng.uniform(-1.0, 1.0, (200, paper.observation_size)), paper)
    raw[:, 7] = rng.uniform(-math.radians(25.0), math.radians(25.0), 200)  # pitch past 15 deg on some rows
    legs = tuple(np.repeat(a, 200, axis=0) for a in _leg_inputs(-30.0))
    on_paper = SlopedTeacher(policy, paper, 1.0)(scale_observation(raw, paper), *legs)
    on_wide = SlopedTeacher(policy, wide, 1.0)(scale_observation(raw, wide), *legs)
    np.testing.assert_allclose(on_wide, on_paper, atol=1e-6)


def test_the_clone_commands_defaults_are_the_settings_defaults():
    """The defaults live twice (CloneSettings for library users, the parser for `supervisor clone`, which imports
    no research code until it runs); the shipped td3_v2 is `supervisor clone --seed 0`, so they must agree."""
    import argparse
    import dataclasses

    from supervisor.learning.cli.paths import add_clone
    from supervisor.learning.clone import CloneSettings

    parser = argparse.ArgumentParser()
    add_clone(parser.add_subparsers())
    args = vars(parser.parse_args(["clone", "-o", "student.zip"]))
    renamed = {"slope_lookahead_m": "slope_lookahead", "corner_distance_m": "corner_distance",
               "cross_track_limit_m": "cross_track_limit", "cross_track_damping_s": "cross_track_damping",
               "corner_brake_distance_m": "corner_brake_distance", "paths_per_round": "paths", "net_width": "width"}
    teacher = ("teacher", "slope_lookahead_m", "slope_max_grade", "pass_through", "corner_lead", "corner_distance_m",
               "cross_track_gain", "cross_track_limit_m", "cross_track_damping_s", "corner_brake",
               "corner_brake_distance_m", "corner_brake_lean", "policy_vertical", "rounds", "paths_per_round",
               "epochs", "learning_rate", "batch_size", "max_grade", "wind", "net_width")
    defaults = {f.name: f.default for f in dataclasses.fields(CloneSettings)}
    assert {name: args[renamed.get(name, name)] for name in teacher} == {name: defaults[name] for name in teacher}


def test_clone_writes_a_v2_policy_that_repeats_with_its_seed(tmp_path, capsys):
    args = ["clone", "--rounds", "2", "--paths", "6", "--epochs", "2", "--seed", "1", "--no-progress"]
    assert cli.main(args + ["-o", str(tmp_path / "a.zip"), "--export", str(tmp_path / "a.npz")]) == 0
    assert cli.main(args + ["-o", str(tmp_path / "b.zip"), "--export", str(tmp_path / "b.npz")]) == 0
    assert "cloned in 2 rounds" in capsys.readouterr().out
    a, b = NumpyPolicy.load(tmp_path / "a.npz"), NumpyPolicy.load(tmp_path / "b.npz")
    assert a.contract.version == 2 and a.contract.scaling_factor == 0.12
    meta = a.metadata
    assert meta.command.startswith("supervisor clone --rounds 2") and meta.seed == 1
    assert meta.extra["algorithm"] == "clone" and [r["flown"] for r in meta.extra["rounds"]] == ["teacher", "student"]
    assert meta.extra["rounds"][1]["samples"] > meta.extra["rounds"][0]["samples"]  # DAgger keeps every round's
    for w, v in zip(a.weights, b.weights, strict=True):
        np.testing.assert_array_equal(w, v)
    # it learnt: the student's actions moved from the widened teacher's (the feed-forward it was taught)
    start = NumpyPolicy.load(TD3)
    assert not np.allclose(a.weights[0][:, :12], start.weights[0])


@pytest.mark.parametrize("bad, match", [(dict(contract_version=1), "contract_version"), (dict(rounds=0), "rounds"),
                                        (dict(slope_lookahead_m=float("nan")), "slope_lookahead_m"),
                                        (dict(max_grade=2.0), "max_grade"),
                                        (dict(slope_max_grade=float("nan")), "slope_max_grade"),
                                        (dict(slope_max_grade=-0.1), "slope_max_grade"),
                                        (dict(pass_through=1.5), "pass_through"),
                                        (dict(corner_lead=-0.1), "corner_lead"),
                                        (dict(corner_distance_m=0.0), "corner_distance_m"),
                                        (dict(cross_track_gain=float("inf")), "cross_track_gain"),
                                        (dict(cross_track_limit_m=float("nan")), "cross_track_limit_m"),
                                        (dict(cross_track_limit_m=0.0), "cross_track_limit_m"),
                                        (dict(cross_track_damping_s=-0.1), "cross_track_damping_s"),
                                        (dict(cross_track_damping_s=float("nan")), "cross_track_damping_s"),
                                        (dict(corner_brake=1.5), "corner_brake"),
                                        (dict(corner_brake_distance_m=0.0), "corner_brake_distance_m"),
                                        (dict(corner_brake_lean=1.0), "corner_brake_lean")])
def test_bad_clone_settings_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        CloneSettings(**bad)


def test_the_shipped_td3_v2_holds_sloped_legs_on_the_line():
    """Legs that climb 3 m over 60 m and descend back, at Langley's grade (15 m over 315 m), split into legs as
    the planner splits them: PID-only flies up to ~0.75 m off a sloped leg's line (the vertical move is done
    first); td3_v2, cloned with the slope feed-forward, keeps to it in the same time."""
    from supervisor.learning.evaluate import controller_from_policy, evaluate, pid_controller
    from supervisor.learning.evaluate.scenarios import Condition
    from supervisor.learning.fly import LegSpec, RunSpec

    points = [np.array(p, float) for p in ([0, 0, -30], [20, 0, -31], [40, 0, -32], [60, 0, -33], [60, 20, -32],
                                           [60, 40, -31], [60, 60, -30])]
    legs = [LegSpec(points[0] + np.array([-2.0, 0.0, 0.0]), points[0])]
    legs += [LegSpec(a, b) for a, b in zip(points[:-1], points[1:], strict=False)]
    run = RunSpec(legs, points[0] + np.array([-2.0, 0.0, 0.0]), label="sloped")
    v2 = controller_from_policy("supervisor/policies/td3_v2.npz")
    ev = evaluate([pid_controller(v2.contract, v2.params), v2], [Condition("sloped", "calm", [run])], seed=0)
    pid, cloned = (ev.results[(0, name)][0] for name in ("pid", "td3_v2"))
    assert pid.completed and cloned.completed
    assert cloned.path_deviation_mean_m < 0.3 * pid.path_deviation_mean_m, \
        (cloned.path_deviation_mean_m, pid.path_deviation_mean_m)
    assert cloned.time_s < 1.05 * pid.time_s
