"""Contract v2 (DESIGN.md section 2): the leg frame, the next leg's preview and the previous action, built by one
function for the simulator and the daemon; v1 files load and fly exactly as before."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.legs import plan_legs
from supervisor.flight.setpoint import leg_plan_observation
from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.evaluate import mission_path_ned_m, path_runs
from supervisor.learning.fly import LegSpec, RunSpec, _next_end, fly
from supervisor.learning.reward import RewardConfig
from supervisor.learning.wind import WindSpec
from supervisor.observation import V1_NAMES, V2_NAMES
from supervisor.policy import (
    Contract,
    ContractError,
    NumpyPolicy,
    PolicyMetadata,
    contract_observation,
    raw_contract_observation,
)
from supervisor.telemetry import Telemetry

REPO = Path(__file__).resolve().parents[2]
POLICIES = sorted((REPO / "supervisor" / "policies").glob("*.npz"))
V2 = Contract.with_box(20.0, scaling_factor=0.015, version=2)


# --- a frozen copy of the v1 observation as it was before contract v2 (supervisor/policy.py at 684d147) ---------
def _frozen_v1(position, velocity, euler, rates, target, lo, hi):
    e = np.asarray(euler, dtype=np.float64)
    cr, sr, cp, sp, cy, sy = np.cos(e[..., 0]), np.sin(e[..., 0]), np.cos(e[..., 1]), np.sin(e[..., 1]), \
        np.cos(e[..., 2]), np.sin(e[..., 2])
    r = np.empty(e.shape[:-1] + (3, 3))
    r[..., 0, 0] = cp * cy
    r[..., 0, 1] = sr * sp * cy - cr * sy
    r[..., 0, 2] = cr * sp * cy + sr * sy
    r[..., 1, 0] = cp * sy
    r[..., 1, 1] = sr * sp * sy + cr * cy
    r[..., 1, 2] = cr * sp * sy - sr * cy
    r[..., 2, 0] = -sp
    r[..., 2, 1] = sr * cp
    r[..., 2, 2] = cr * cp
    v_body = np.einsum("...ji,...j->...i", r, np.asarray(velocity, dtype=np.float64))
    yaw = (e[..., 2:3] + math.pi) % (2 * math.pi) - math.pi
    raw = np.concatenate([np.asarray(position, float) - np.asarray(target, float), v_body, e[..., 0:2], yaw,
                          np.asarray(rates, float)], axis=-1)
    lo, hi = np.asarray(lo), np.asarray(hi)
    return (2.0 * (np.clip(raw, lo, hi) - lo) / (hi - lo) - 1.0).astype(np.float32)


# fly() on the square in 5 N from 90 deg (path_runs, rng seed 0, sim seed 0), recorded with the code before v2:
# (total reward, mean leg-line XTE m, time s, legs reached), at main 684d147
RECORDED_V1_FLIGHTS = {
    "evolved.npz": (2374.9258398884067, 0.1942502731856379, 22.310000000000002, 5),
    "nominal.npz": (2363.9660382794873, 0.2423105997837766, 21.39, 5),
    "td3.npz": (2373.731289173766, 0.179086190427015, 22.23, 5),
    "wind_5n_90.npz": (2368.5978794274956, 0.23473063823909424, 21.580000000000002, 5),
    "wind_5n_90_reset.npz": (2367.9973200428813, 0.2627693768674418, 21.69, 5),
}


def _random_v2_policy(contract: Contract = V2, seed: int = 0, width: int = 8) -> NumpyPolicy:
    rng = np.random.default_rng(seed)
    n = contract.observation_size
    weights = [rng.normal(0, 0.3, (width, n)), rng.normal(0, 0.3, (3, width))]
    return NumpyPolicy(weights, [np.zeros(width), np.zeros(3)], "tanh",
                       PolicyMetadata(contract=contract, command="test_contract_v2", seed=seed))


# --- the v2 vector, by hand -----------------------------------------------------------------------------------
def test_v2_vector_by_hand():
    """Leg (0,0,-10) -> (10,0,-10), next leg to (10,10,-10); the vehicle at (3,4,-12) flying north level."""
    raw = raw_contract_observation(2, np.array([3.0, 4.0, -12.0]), np.array([2.0, 0.0, 0.0]), np.zeros(3),
                                   np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, -10.0]),
                                   np.array([10.0, 0.0, -10.0]), np.array([10.0, 10.0, -10.0]),
                                   np.array([0.5, -0.25, 1.0]))
    assert raw.shape == (26,) == (len(V2_NAMES),)
    v = dict(zip(V2_NAMES, raw, strict=True))
    np.testing.assert_allclose(raw[:12], [-7, 4, -2, 2, 0, 0, 0, 0, 0, 0, 0, 0.1], atol=1e-12)  # v1's 12
    np.testing.assert_allclose([v["cross_track_n_m"], v["cross_track_e_m"], v["cross_track_d_m"]], [0, 4, -2])
    assert v["along_to_go_m"] == pytest.approx(7.0)
    np.testing.assert_allclose([v["leg_dir_n"], v["leg_dir_e"], v["leg_dir_d"]], [1, 0, 0])
    np.testing.assert_allclose([v["next_dir_n"], v["next_dir_e"], v["next_dir_d"]], [0, 1, 0])
    assert v["next_length_m"] == pytest.approx(10.0)
    np.testing.assert_allclose(raw[23:], [0.5, -0.25, 1.0])
    # scaled: lengths / box (20 m), directions and actions / 1
    obs = contract_observation(V2, np.array([3.0, 4.0, -12.0]), np.array([2.0, 0.0, 0.0]), np.zeros(3),
                               np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, -10.0]), np.array([10.0, 0.0, -10.0]),
                               np.array([10.0, 10.0, -10.0]), np.array([0.5, -0.25, 1.0]))
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs[12:], [0, 0.2, -0.1, 0.35, 1, 0, 0, 0, 1, 0, 0.5, 0.5, -0.25, 1.0], atol=1e-7)


def test_past_the_end_the_distance_to_go_is_negative_and_a_diagonal_leg_projects():
    # a diagonal climbing leg (0,0,0) -> (3,4,-12) (length 13): a point beyond its end, off its line
    end = np.array([3.0, 4.0, -12.0])
    u = end / 13.0
    p = end + 2.0 * u + np.array([4.0, -3.0, 0.0])  # (4,-3,0) is perpendicular to u
    raw = raw_contract_observation(2, p, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), end)
    np.testing.assert_allclose(raw[12:15], [4.0, -3.0, 0.0], atol=1e-12)
    assert raw[15] == pytest.approx(-2.0)
    np.testing.assert_allclose(raw[16:19], u)


def test_the_last_leg_previews_zeros_and_so_does_a_batch_row_of_nan():
    args = (np.array([[1.0, 1.0, -5.0]] * 2), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)),
            np.array([[0.0, 0.0, -5.0]] * 2), np.array([[8.0, 0.0, -5.0]] * 2))
    nxt = np.array([[8.0, -6.0, -5.0], [np.nan, np.nan, np.nan]])
    raw = raw_contract_observation(2, *args, nxt, np.zeros((2, 3)))
    np.testing.assert_allclose(raw[0, 19:23], [0, -1, 0, 6])
    np.testing.assert_array_equal(raw[1, 19:23], 0.0)  # last leg: zeros
    alone = raw_contract_observation(2, *(a[1] for a in args), None, None)  # the daemon's batch of one, no next
    np.testing.assert_array_equal(alone, raw[1])
    # scaled zeros stay zeros (symmetric bounds), so "no next leg" looks the same to the network
    np.testing.assert_array_equal(contract_observation(V2, *(a[1] for a in args))[19:26], 0.0)


def test_a_zero_length_leg_has_no_direction():
    raw = raw_contract_observation(2, np.array([1.0, 2.0, -3.0]), np.zeros(3), np.zeros(3), np.zeros(3),
                                   np.array([0.0, 0.0, -3.0]), np.array([0.0, 0.0, -3.0]), np.array([0.0, 0.0, -3.0]))
    assert np.all(np.isfinite(raw))
    np.testing.assert_allclose(raw[12:15], [1.0, 2.0, 0.0])
    np.testing.assert_array_equal(raw[15:23], 0.0)


# --- v1 unchanged ---------------------------------------------------------------------------------------------
def test_v1_observation_is_bit_for_bit_what_it_was():
    rng = np.random.default_rng(5)
    n = 500
    state = (rng.normal(0, 15, (n, 3)), rng.normal(0, 3, (n, 3)), rng.uniform(-4, 4, (n, 3)), rng.normal(0, 2, (n, 3)))
    target = rng.normal(0, 5, (n, 3))
    for c in (Contract(), Contract.with_box(10.0, scaling_factor=0.015)):
        got = contract_observation(c, *state, rng.normal(0, 5, (n, 3)), target, rng.normal(0, 5, (n, 3)),
                                   rng.uniform(-1, 1, (n, 3)))
        assert got.shape == (n, 12)
        np.testing.assert_array_equal(got, _frozen_v1(*state, target, c.obs_low, c.obs_high))


def test_the_daemons_v1_observation_is_what_it_was():
    plan = plan_legs(np.array([[0.0, 0.0, -10.0], [10.0, 0.0, -10.0], [10.0, 10.0, -10.0]]), 20.0, None)
    state = (np.array([3.0, 1.0, -9.0]), np.array([1.0, 2.0, 0.5]), np.array([0.1, -0.05, 4.0]), np.array([0.2, 0, 1]))
    for leg in plan:
        t = _telemetry_from(*state, 1000, packed=True)
        c = Contract.with_box(20.0, scaling_factor=0.015)
        np.testing.assert_array_equal(
            leg_plan_observation(c, t, plan, leg, np.array([0.3, 0.2, 0.1])),
            _frozen_v1(t.position_ned_m, t.velocity_ned_mps, t.euler_rad, t.rates_body_radps, leg.target_ned_m,
                       c.obs_low, c.obs_high))


def test_the_shipped_policies_load_with_their_versions_layout():
    assert POLICIES, "supervisor/policies/*.npz"
    versions = set()
    for path in POLICIES:
        policy = NumpyPolicy.load(path)
        names = {1: V1_NAMES, 2: V2_NAMES}[policy.contract.version]
        assert policy.contract.history == 0, path.name
        assert policy.contract.observation_names == names and policy.contract.observation_size == len(names)
        versions.add(policy.contract.version)
    assert versions == {1, 2}  # the paper's contract (td3, evolved, wind_5n_90 ...) and v2 (ppo_v2 ...)


@pytest.mark.parametrize("name", sorted(RECORDED_V1_FLIGHTS))
def test_v1_policies_fly_exactly_as_before(name):
    policy = NumpyPolicy.load(REPO / "supervisor" / "policies" / name)
    c = policy.contract
    cfg = EpisodeConfig(contract=c, reward=RewardConfig(bounding_box_m=c.bounding_box_m),
                        params=dict(policy.metadata.gains))
    runs = path_runs(mission_path_ned_m(REPO / "mission" / "examples" / "square.yaml"), c.bounding_box_m,
                     [(5.0, 90.0)], 1, np.random.default_rng(0), "sq")
    r = fly(runs, policy.act, cfg, seed=0)[0]
    reward, xte, time_s, reached = RECORDED_V1_FLIGHTS[name]
    assert r.legs_reached == reached
    assert r.total_reward == pytest.approx(reward, rel=1e-12)
    assert r.mean_xte_m == pytest.approx(xte, rel=1e-12)
    assert r.time_s == pytest.approx(time_s, rel=1e-12)


# --- simulator and daemon agree ---------------------------------------------------------------------------
def _telemetry_from(position, velocity, euler, rates, t_ms, packed):
    """The daemon's Telemetry fed LOCAL_POSITION_NED and ATTITUDE as the autopilot sends them. packed=False keeps
    the messages' fields as float64 (the functions compared exactly); True goes through the wire (float32)."""
    lp = mavlink.MAVLink_local_position_ned_message(t_ms, *map(float, position), *map(float, velocity))
    att = mavlink.MAVLink_attitude_message(t_ms, *map(float, euler), *map(float, rates))
    if packed:
        wire = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        data = lp.pack(wire) + att.pack(wire)
        msgs = mavlink.MAVLink(None).parse_buffer(data)
    else:
        for m in (lp, att):
            m._header = mavlink.MAVLink_header(m.id, srcSystem=1, srcComponent=1)
        msgs = [lp, att]
    t = Telemetry()
    for m in msgs:
        assert t.update(m, 0.0)
    return t


@pytest.mark.parametrize("bounds", ["paper", "octa"])
@pytest.mark.parametrize("seed", [0, 1])
def test_simulator_and_daemon_build_the_same_v2_vector(seed, bounds):
    """Each leg of a planned path flown by LegBatch (as fly() begins it) and the same state through the daemon's
    telemetry and leg plan (leg_plan_observation, what the flight core's setpoint.step calls) give the same vector;
    also with the shipped octa policy's bounds (its lean scaled by its 30 deg ANGLE_MAX, from its file)."""
    contract = V2 if bounds == "paper" else NumpyPolicy.load(REPO / "supervisor/policies/td3_v2_octa.npz").contract
    assert (contract.obs_high[6] > V2.obs_high[6]) == (bounds == "octa")
    rng = np.random.default_rng(seed)
    path = np.array([[0.0, 0.0, -10.0], [30.0, 0.0, -10.0], [30.0, 10.0, -14.0], [20.0, 20.0, -14.0]])
    plan = plan_legs(path, 20.0, None)
    specs = [LegSpec(leg.start_ned_m, leg.target_ned_m, leg.is_item_end) for leg in plan]
    assert len(plan) == 4  # the 30 m side is split in two: the first leg previews the second, collinear
    n = len(plan)
    cfg = EpisodeConfig(contract=contract, reward=RewardConfig(bounding_box_m=20.0), wind=WindSpec.parse("0-5@0-360"))
    batch = LegBatch(n, cfg, seed=seed)
    batch.corridor_bounds = True
    # vehicle k a few metres from leg k's start, flying, in its own wind
    starts = np.array([s.start_ned_m for s in specs])
    batch.sim.reset(None, position_ned_m=starts + rng.uniform(-3, 3, (n, 3)),
                    velocity_ned_mps=rng.uniform(-2, 2, (n, 3)), yaw_rad=rng.uniform(-3, 3, n),
                    airborne=True, reset_controller=True)
    batch.sim.set_wind(None, force_n=rng.uniform(0, 5, n), from_heading_rad=rng.uniform(-math.pi, math.pi, n))
    batch.begin(None, np.array([s.start_ned_m for s in specs]), np.array([s.target_ned_m for s in specs]),
                np.array([_next_end(specs, k) for k in range(n)]))  # vehicle k flies leg k of the plan
    for _ in range(4):
        batch.rl_step(rng.uniform(-1, 1, (n, 3)))
    assert batch.running.all()  # still on their legs: the state is a flight's, not an ended episode's
    obs_sim = batch.observe()
    s = batch.sim
    assert obs_sim.shape == (n, 26)
    for k in range(n):
        state = (s.position_ned_m[k], s.velocity_ned_mps[k], s.euler_rad[k], s.rates_body_radps[k])
        exact = leg_plan_observation(contract, _telemetry_from(*state, 1000, packed=False), plan, plan[k],
                                     batch.last_action[k])
        np.testing.assert_allclose(exact, obs_sim[k], rtol=0, atol=1e-9)
        raw_sim = raw_contract_observation(2, *state, batch.start_ned_m[k], batch.target_ned_m[k],
                                           batch.next_end_ned_m[k], batch.last_action[k])
        t = _telemetry_from(*state, 1000, packed=False)
        raw_daemon = raw_contract_observation(2, t.position_ned_m, t.velocity_ned_mps, t.euler_rad,
                                              t.rates_body_radps, plan[k].start_ned_m, plan[k].target_ned_m,
                                              plan[k + 1].target_ned_m if k + 1 < n else None, batch.last_action[k])
        np.testing.assert_allclose(raw_daemon, raw_sim, rtol=0, atol=1e-9)
        wire = leg_plan_observation(contract, _telemetry_from(*state, 1000, packed=True), plan, plan[k],
                                    batch.last_action[k])
        # float32 on the wire: ~7 digits of 30 m -> ~4e-6 m, / 20 m -> ~2e-7
        np.testing.assert_allclose(wire, obs_sim[k], rtol=0, atol=2e-6)
    np.testing.assert_array_equal(obs_sim[n - 1, 19:23], 0.0)  # the plan's last leg previews nothing
    assert np.any(obs_sim[:n - 1, 19:23] != 0.0, axis=1).all()


def test_a_new_episode_starts_with_no_previous_action():
    batch = LegBatch(3, EpisodeConfig(contract=V2, reward=RewardConfig(bounding_box_m=20.0)), seed=0)
    rng = np.random.default_rng(0)
    batch.spawn_training(None, rng)
    batch.rl_step(np.full((3, 3), 0.5))
    np.testing.assert_allclose(batch.observe()[:, 23:], 0.5)
    batch.spawn_training([1], rng)
    obs = batch.observe()
    np.testing.assert_allclose(obs[[0, 2], 23:], 0.5)
    np.testing.assert_array_equal(obs[1, 23:], 0.0)


def test_v2_chain_episodes_preview_the_leg_that_follows():
    """start="chain" under v2: each leg's next leg is drawn a leg ahead and then flown; the chain's last previews
    nothing. (v1 keeps drawing on arrival: its episodes are unchanged for a seed.)"""
    from supervisor.learning.reward import Outcome

    cfg = EpisodeConfig(contract=Contract.with_box(20.0, version=2), start="chain", chain_legs=3)
    batch = LegBatch(4, cfg, seed=0)
    rng = np.random.default_rng(1)
    batch.spawn_training(None, rng)
    for left in (2, 1, 0):
        assert (batch.chain_left == left).all()
        previewed = batch.next_end_ned_m.copy()
        obs = batch.observe()
        if left == 0:
            assert np.isnan(previewed).all() and (obs[:, 19:23] == 0).all()
            break
        assert np.isfinite(previewed).all() and (np.abs(obs[:, 19:23]).sum(axis=1) > 0).all()
        batch.outcome[:] = Outcome.REACHED
        assert batch.continue_chain(np.ones(4, bool), rng).all()
        np.testing.assert_array_equal(batch.target_ned_m, previewed)  # the previewed leg is the one flown
    v1 = LegBatch(4, EpisodeConfig(start="chain"), seed=0)
    v1.spawn_training(None, np.random.default_rng(1))
    assert np.isnan(v1.next_end_ned_m).all()


# --- v2 files ---------------------------------------------------------------------------------------------
def test_a_v2_policy_saves_loads_and_flies(tmp_path):
    path = tmp_path / "v2.npz"
    _random_v2_policy().save(path)
    meta = json.loads(str(np.load(path)["metadata"]))["contract"]
    assert meta["version"] == 2 and meta["observation_names"] == list(V2_NAMES) and len(meta["obs_low"]) == 26
    policy = NumpyPolicy.load(path)
    assert policy.contract == V2
    seen: list[np.ndarray] = []

    def controller(observation):
        seen.append(observation)
        return policy.act(observation)

    path_ned = mission_path_ned_m(REPO / "mission" / "examples" / "square.yaml")
    runs = path_runs(path_ned, 20.0, [(0.0, 0.0)], 1, np.random.default_rng(0), "sq")
    cfg = EpisodeConfig(contract=V2, reward=RewardConfig(bounding_box_m=20.0))
    r = fly(runs, controller, cfg, seed=0)[0]
    assert r.completed and r.failure == "", r
    obs = np.concatenate(seen)
    assert obs.shape[1] == 26
    previews = np.abs(obs[:, 19:23]).sum(axis=1)
    assert previews[-1] == 0.0 and (previews > 0).any()  # the last leg previews nothing, the others do
    assert np.abs(obs[1:, 23:]).max() > 0  # the previous action is seen


def test_v2_pid_only_flies_like_v1_pid_only():
    """The contract's version changes what a policy sees, not how the legs are flown: action 0 is the target."""
    runs = [RunSpec([LegSpec(np.array([0.0, 0.0, -10.0]), np.array([10.0, 0.0, -10.0])),
                     LegSpec(np.array([10.0, 0.0, -10.0]), np.array([10.0, 10.0, -10.0]))],
                    np.array([0.0, 0.0, -10.0]))]

    def zero(o):
        return np.zeros((o.shape[0], 3))

    a = fly(runs, zero, EpisodeConfig(contract=Contract.with_box(20.0, scaling_factor=0.015)), seed=0)[0]
    b = fly(runs, zero, EpisodeConfig(contract=V2), seed=0)[0]
    assert (a.total_reward, a.mean_xte_m, a.time_s) == (b.total_reward, b.mean_xte_m, b.time_s)


@pytest.mark.parametrize("edit, fragment", [
    (lambda c: c.update(version=7), "contract version 7 \\(this build understands 1, 2\\)"),
    (lambda c: c.update(history=3), "history=3 stacked past observations \\(declared, but this build flies"),
    (lambda c: c.update(history=-1), "history=-1 \\(expected an integer >= 0\\)"),
    (lambda c: c.update(history="2"), "history='2' \\(expected an integer >= 0\\)"),
    (lambda c: c.update(observation_names=c["observation_names"][:-1] + ["prev_action_yaw"]),
     "entry 25 is 'prev_action_yaw', v2 has 'prev_action_d'"),
    (lambda c: c.update(obs_low=c["obs_low"][:12], obs_high=c["obs_high"][:12]), "expected 26 each for contract v2"),
])  # fmt: skip
def test_a_v2_file_that_does_not_fit_its_layout_is_refused(tmp_path, edit, fragment):
    path = tmp_path / "v2.npz"
    _random_v2_policy().save(path)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    edit(meta["contract"])
    arrays["metadata"] = np.array(json.dumps(meta))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(ContractError, match=fragment):
        NumpyPolicy.load(path)


def test_a_network_sized_for_another_version_is_refused():
    v1_sized = _random_v2_policy(Contract.with_box(20.0, scaling_factor=0.015))
    with pytest.raises(ContractError, match="do not chain from 26 \\(the size of contract v2's observation\\)"):
        NumpyPolicy(v1_sized.weights, v1_sized.biases, "tanh", PolicyMetadata(contract=V2))
    with pytest.raises(ContractError, match="builds contract v1 only"):
        from supervisor.policy import build_observation

        build_observation(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), V2)


def test_v2_contract_round_trips_its_dict():
    assert Contract.from_dict(V2.to_dict()) == V2
    assert Contract.from_dict(json.loads(json.dumps(V2.to_dict()))) == V2
    # v1's dict is what it was before v2 (its layout implied by the version), so daemons built before v2 read it
    assert set(Contract().to_dict()) == {"bounding_box_m", "scaling_factor", "steps_u", "dt_s", "obs_low",
                                         "obs_high", "version"}
    assert Contract.from_dict(Contract().to_dict()) == Contract()
    assert Contract.from_dict({**Contract().to_dict(), "history": 0, "observation_names": list(V1_NAMES)}) == \
        Contract()
    assert dataclasses.replace(V2, scaling_factor=0.12).observation_size == 26
