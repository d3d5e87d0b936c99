"""The hand-written reference supervisors: the carrot reads only the policy's observation, the line oracle
the leg, and both are flown by evaluate beside PID-only (with their own contract, same box)."""

import numpy as np
import pytest

from supervisor.learning import cli
from supervisor.learning.evaluate import (
    EXAMPLES_DIR,
    build_conditions,
    evaluate,
    mission_path_ned_m,
    path_runs,
    pid_controller,
    reference_named,
    rotated_about_first,
)
from supervisor.learning.reference import Carrot, LineOracle, decode_observation, reference_controller
from supervisor.policy import Contract, build_observation


def test_decode_observation_recovers_the_state_within_the_bounds():
    rng = np.random.default_rng(0)
    contract = Contract()
    pos = rng.uniform(-15, 15, (50, 3))
    target = rng.uniform(-3, 3, (50, 3))
    vel = rng.uniform(-2, 2, (50, 3))
    euler = np.column_stack([rng.uniform(-0.2, 0.2, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(-3, 3, 50)])
    obs = build_observation(pos, vel, euler, rng.normal(0, 0.1, (50, 3)), target, contract)
    rel, v_ned = decode_observation(obs, contract)
    np.testing.assert_allclose(rel, pos - target, atol=1e-4)  # float32 observations
    np.testing.assert_allclose(v_ned, vel, atol=1e-4)


def test_carrot_pulls_the_setpoint_to_lookahead_ahead_on_the_line_to_the_target():
    contract = Contract()  # max offset 2.4 m
    carrot = Carrot(contract, lookahead_m=2.0, damping_s=0.0)
    zeros = np.zeros((1, 3))

    def act(pos, vel=zeros):
        return carrot(build_observation(pos, vel, zeros, zeros, zeros, contract))[0]

    # 3 m north of the target: the setpoint 2 m ahead of the vehicle, i.e. 1 m north of the target
    np.testing.assert_allclose(act(np.array([[3.0, 0, 0]])) * contract.max_offset_m, [1.0, 0, 0], atol=1e-3)
    # inside the lookahead: the target itself
    np.testing.assert_allclose(act(np.array([[0.0, 1.5, 0]])), [0, 0, 0], atol=1e-6)
    # far away: shortened to the contract's reach
    np.testing.assert_allclose(act(np.array([[15.0, 0, 0]])), [1.0, 0, 0])
    # ... as a vector, keeping the bearing (per-axis clipping would give [1, 1, 0] here, i.e. 45 deg)
    a = act(np.array([[12.0, 4.0, 0]]))
    np.testing.assert_allclose(a, [1.0, 1.0 / 3.0, 0], atol=1e-4)
    # damping: moving east while the target is south shifts the setpoint west
    damped = Carrot(contract, lookahead_m=2.0, damping_s=0.5)
    a = damped(build_observation(np.array([[3.0, 0, 0]]), np.array([[0, 1.0, 0]]), zeros, zeros, zeros, contract))
    np.testing.assert_allclose(a[0] * contract.max_offset_m, [1.0, -0.5, 0], atol=1e-3)


def test_line_oracle_aims_at_the_line_ahead_of_the_projection():
    contract = Contract()
    oracle = LineOracle(contract, lookahead_m=2.0, cross_gain=0.5, damping_s=0.0)
    start, target = np.array([[0.0, 0, 0]]), np.array([[10.0, 0, 0]])
    # 1 m east of the line, 7 m along it: setpoint at 9 m along (1 m short of the target), pulled 0.5 m west
    a = oracle(None, start, target, np.array([[7.0, 1.0, 0]]), np.zeros((1, 3)))
    np.testing.assert_allclose(a[0] * contract.max_offset_m, [-1.0, -0.5, 0], atol=1e-9)
    with pytest.raises(ValueError, match="unknown reference"):
        reference_controller("nope", contract)


def test_references_fly_beside_pid_with_their_own_contract_and_cut_cross_track_error():
    """On a few square runs in 5 N both references keep closer to the path than PID-only, which flies the
    shipped policies' 0.015 contract; every waypoint is reached."""
    square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    rng = np.random.default_rng(4)
    from supervisor.learning.evaluate import Condition

    conds = [Condition("square", "5 N from 45 deg", path_runs(square, 20.0, [(5.0, 45.0)], 3, rng, "sq"), 5.0, 45.0)]
    ctls = [pid_controller(Contract(scaling_factor=0.015), {}), reference_named("carrot", 20.0, {}),
            reference_named("line", 20.0, {})]
    ev = evaluate(ctls, conds, seed=0)
    assert ev.scaling_factors == {"pid": 0.015, "ref-carrot": 0.12, "ref-line": 0.12}
    xte = {name: np.mean([r.mean_xte_m for r in ev.results[(0, name)]]) for name in ev.controllers}
    for name in ("ref-carrot", "ref-line"):
        assert all(r.completed for r in ev.results[(0, name)]), name
        assert xte[name] < 0.8 * xte["pid"], xte


def test_evaluate_refuses_different_boxes_and_duplicate_names():
    conds = build_conditions(["single"], 20.0, seed=0, single_n=1)
    with pytest.raises(ValueError, match="bounding box"):
        evaluate([pid_controller(Contract(), {}), reference_named("carrot", 10.0, {})], conds)
    with pytest.raises(ValueError, match="names must differ"):
        evaluate([pid_controller(Contract(), {}), pid_controller(Contract(), {})], conds)


def test_evaluate_command_flies_references(tmp_path):
    out = tmp_path / "r.md"
    rc = cli.main(["evaluate", "--reference", "carrot", "--scenario", "single", "--single-legs", "2",
                   "--no-figures", "-o", str(out)])
    assert rc == 0
    text = out.read_text()
    # the page says what a reference is in its list of controllers (the per-controller XTE verdict that also
    # said it left the page for the equal-time headline, issue 19)
    assert "| no wind | ref-carrot |" in text and "are hand-written reference supervisors" in text
    assert "`ref-carrot` (scaling factor 0.12)" in text


def test_rotated_square_turns_the_paper_square_about_its_first_corner():
    square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    turned = rotated_about_first(square, np.radians(30.0))
    np.testing.assert_allclose(turned[0], square[0])
    np.testing.assert_allclose(np.linalg.norm(np.diff(turned, axis=0), axis=1), 10.0)
    # first side: 10 m north turned 30 deg towards east
    np.testing.assert_allclose(turned[1] - turned[0], [10 * np.cos(np.radians(30)), 10 * np.sin(np.radians(30)), 0])
    conds = build_conditions(["rotated"], 20.0, seed=0)
    assert [c.label for c in conds][:2] == ["no wind", "5 N from 0 deg"] and len(conds) == 9
    assert all(len(c.runs) == 5 for c in conds)
    # a scenario draws from its own stream: adding "rotated" leaves the square's starts as they were
    alone = build_conditions(["square"], 20.0, seed=0)
    both = build_conditions(["square", "rotated"], 20.0, seed=0)
    np.testing.assert_array_equal(alone[3].runs[2].position_ned_m, both[3].runs[2].position_ned_m)


def test_references_keep_their_advantage_off_the_axes():
    """Off the N/E axes (square turned by 30 deg) the carrot still beats PID-only: its offset is shortened
    as a vector, so the setpoint stays on the bearing to the target."""
    conds = [c for c in build_conditions(["rotated"], 20.0, seed=0, rotated_starts=2) if c.heading_deg in (0, 90)
             and c.force_n > 0]
    ev = evaluate([pid_controller(Contract(), {}), reference_named("carrot", 20.0, {})], conds, seed=0)
    xte = {n: np.mean([r.mean_xte_m for i in range(len(conds)) for r in ev.results[(i, n)]]) for n in ev.controllers}
    assert all(r.completed for i in range(len(conds)) for r in ev.results[(i, "ref-carrot")])
    assert xte["ref-carrot"] < 0.75 * xte["pid"], xte


def test_evaluate_command_offers_every_scenario():
    import argparse

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    scenario = next(a for a in sub.choices["evaluate"]._actions if a.dest == "scenario")
    from supervisor.learning.evaluate import SCENARIOS

    assert tuple(scenario.choices) == SCENARIOS
