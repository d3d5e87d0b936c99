"""The gymnasium env, the batched VecEnv and the leg engine on the real batched simulator."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from supervisor.learning.batch import TRAINING_TARGET_NED_M, EpisodeConfig, LegBatch
from supervisor.learning.env import ENV_ID, WaypointEnv
from supervisor.learning.fly import LegSpec, RunSpec, fly, pid_only
from supervisor.learning.reward import Outcome
from supervisor.learning.vec_env import BatchedWaypointVecEnv
from supervisor.learning.wind import WindSpec


def test_check_env_passes():
    check_env(WaypointEnv(), skip_render_check=True)


def test_registered_id_makes_the_env():
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (12,) and obs.dtype == np.float32
    env.close()


def test_pid_only_episode_reaches_with_the_papers_scale():
    env = WaypointEnv()
    total, steps = 0.0, 0
    env.reset(seed=7)
    while True:
        _, r, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        total += r
        steps += 1
        if terminated or truncated:
            break
    assert info["outcome"] == "reached"
    # +400 reached + 10 x distance flown - seconds flown - cross penalties
    assert 400 < total < 400 + 10 * np.sqrt(3) * 10
    assert steps < 20 / 0.31 + 1


def test_same_seed_same_episode():
    def run(seed):
        env = WaypointEnv(EpisodeConfig(wind=WindSpec.parse("0-5@0-360")))
        obs, _ = env.reset(seed=seed)
        rewards = []
        for k in range(5):
            obs, r, te, tr, _ = env.step(np.full(3, 0.3 * (-1) ** k, dtype=np.float32))
            rewards.append(r)
            if te or tr:
                break
        return obs, rewards

    o1, r1 = run(11)
    o2, r2 = run(11)
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2
    assert not np.array_equal(o1, run(12)[0])


def test_vec_env_auto_resets_with_terminal_observation():
    venv = BatchedWaypointVecEnv(6, seed=1)
    obs = venv.reset()
    assert obs.shape == (6, 12)
    finished = []
    for _ in range(200):
        obs, rewards, dones, infos = venv.step(np.zeros((6, 3), dtype=np.float32))
        assert rewards.shape == (6,) and np.all(np.isfinite(rewards))
        for i in np.flatnonzero(dones):
            assert infos[i]["terminal_observation"].shape == (12,)
            assert "episode" in infos[i]
            # after the auto-reset the returned observation is the new episode's first one
            assert not np.array_equal(obs[i], infos[i]["terminal_observation"])
            finished.append(infos[i]["outcome"])
        if len(finished) >= 12:
            break
    assert len(finished) >= 12
    assert finished.count("reached") >= 10  # the PID-only baseline flies this task


def test_chained_legs_keep_the_autopilot_state():
    """Beginning a leg on a flying vehicle must not reset it: position, velocity continue seamlessly."""
    legs = LegBatch(1, EpisodeConfig(), seed=0)
    legs.spawn_training(0, np.random.default_rng(0))
    for _ in range(5):
        legs.rl_step(np.zeros((1, 3)))
    v_before = legs.sim.velocity_ned_mps.copy()
    p_before = legs.sim.position_ned_m.copy()
    legs.begin(0, p_before[0], TRAINING_TARGET_NED_M + np.array([5.0, 0, 0]))
    np.testing.assert_array_equal(legs.sim.velocity_ned_mps, v_before)
    legs.advance(1)
    assert np.linalg.norm(legs.sim.position_ned_m - p_before) < 0.1  # one 10 ms step, no teleport


def test_fly_square_pid_only_reaches_every_leg_and_is_deterministic():
    z = -20.0
    square = np.array([[0, 0, z], [10, 0, z], [10, 10, z], [0, 10, z], [0, 0, z]], float)
    runs = []
    for k, heading in enumerate((0.0, np.pi / 2)):
        start = square[0] + np.array([1.0, -1.0, 0.5]) * (k + 1)
        pts = np.vstack([start, square])
        legs = [LegSpec(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]
        runs.append(RunSpec(legs, start, np.zeros(3), 5.0, heading))
    a = fly(runs, pid_only, EpisodeConfig(), seed=0)
    b = fly(runs, pid_only, EpisodeConfig(), seed=0)
    for ra, rb in zip(a, b, strict=True):
        assert ra.completed and ra.legs_reached == 5
        assert ra.total_reward == rb.total_reward and ra.mean_xte_m == rb.mean_xte_m
        assert 0 < ra.mean_xte_m < 2.0
        assert len(ra.leg_rewards) == 5


def test_outcome_enum_names_in_infos():
    env = WaypointEnv()
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["outcome"] == Outcome.RUNNING.name.lower() and not (terminated or truncated)  # one step in
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated or truncated:
            break
    assert info["outcome"] == Outcome.REACHED.name.lower() and terminated and reward > 390


def test_keep_autopilot_state_starts_episodes_trimmed_for_the_wind():
    """In 5 N of wind, a zeroed integrator lets the vehicle sag downwind at the start; a kept one does not."""
    drift = {}
    for keep in (False, True):
        cfg = EpisodeConfig(wind=WindSpec.parse("5@90"), start_speed_mps=0.0, keep_autopilot_state=keep)
        legs = LegBatch(1, cfg, seed=0)
        legs.spawn_training(0, np.random.default_rng(0))
        for _ in range(40):  # fly the first episode long enough for the integrator to trim the wind
            legs.rl_step(np.zeros((1, 3)))
        legs.spawn_training(0, np.random.default_rng(1))
        start = legs.sim.position_ned_m[0].copy()
        legs.sim.set_target(0, position_ned_m=start)  # hold the start point for 2 s
        legs.advance(200)
        drift[keep] = float(np.linalg.norm(legs.sim.position_ned_m[0, :2] - start[:2]))
    assert drift[True] < 0.5 * drift[False], drift


def test_episode_wind_and_gusts_reach_the_simulator():
    for gusts in (0.0, 2.0):
        legs = LegBatch(4, EpisodeConfig(wind=WindSpec.parse("5@90", gusts)), seed=0)
        legs.spawn_training(None, np.random.default_rng(0))
        forces = []
        for _ in range(50):
            legs.advance(1)
            forces.append(legs.sim.wind_force_ned_n.copy())
        forces = np.array(forces)
        # 5 N from the east pushes west (-y)
        assert abs(forces[:, :, 1].mean() + 5.0) < (1.5 if gusts else 1e-9)
        assert (forces[:, :, :2].std(axis=0).mean() > 0.1) == (gusts > 0)


def test_corner_starts_are_horizontal_legs_from_a_just_captured_waypoint():
    from supervisor.learning.batch import corner_starts

    rng = np.random.default_rng(0)
    leg_start, position, velocity = corner_starts(rng, 500, 20.0, 1.5, max_turn_deg=90.0)
    leg = TRAINING_TARGET_NED_M - leg_start
    length = np.linalg.norm(leg, axis=1)
    assert np.all((length >= 5.0 - 1e-9) & (length <= 12.0 + 1e-9))
    np.testing.assert_allclose(leg[:, 2], 0.0)  # horizontal legs, no climb
    np.testing.assert_allclose(velocity[:, 2], 0.0)
    assert np.all(np.linalg.norm(position - leg_start, axis=1) < 0.635)  # inside the capture sphere
    speed = np.linalg.norm(velocity, axis=1)
    assert speed.max() <= 3.0 and speed.mean() > 1.0
    moving = speed > 0.1
    cos_turn = np.sum(velocity[moving] * leg[moving], axis=1) / (speed[moving] * length[moving])
    assert cos_turn.min() > -1e-9  # previous leg at most 90 deg off the new one
    assert cos_turn.max() > 0.99 and np.percentile(cos_turn, 10) < 0.3  # ... and spread over 0..90
    behind = np.sum((position - leg_start)[moving] * velocity[moving], axis=1)
    assert np.all(behind <= 1e-9)  # on the side it came from


def test_corner_and_mixed_episodes_start_as_configured():
    for start in ("corner", "mixed"):
        cfg = EpisodeConfig(start=start, wind=WindSpec.parse("5@90"), keep_autopilot_state=True)
        legs = LegBatch(64, cfg, seed=0)
        legs.spawn_training(None, np.random.default_rng(3))
        flat = np.isclose(legs.start_ned_m[:, 2], TRAINING_TARGET_NED_M[2])
        near = np.linalg.norm(legs.sim.position_ned_m - legs.start_ned_m, axis=1) < 0.635
        if start == "corner":
            assert flat.all() and near.all()
        else:
            assert 10 < flat.sum() < 54
        # the leg line the reward's cross term uses runs from the previous waypoint, not the vehicle
        np.testing.assert_allclose(np.linalg.norm(legs.u_hat, axis=1), 1.0)
    for bad in ({"start": "square"}, {"max_turn_deg": 200.0}):
        with pytest.raises(ValueError):
            EpisodeConfig(**bad)


def test_pid_only_flies_corner_episodes():
    venv = BatchedWaypointVecEnv(8, EpisodeConfig(start="corner", keep_autopilot_state=True), seed=2)
    venv.reset()
    outcomes = []
    for _ in range(300):
        _, _, dones, infos = venv.step(np.zeros((8, 3), dtype=np.float32))
        outcomes += [infos[i]["outcome"] for i in np.flatnonzero(dones)]
    assert len(outcomes) >= 20 and outcomes.count("reached") == len(outcomes)


def test_xte_weight_charges_the_distance_from_the_leg_line():
    from supervisor.learning.reward import RewardConfig, cross_track_error_m

    for weight in (0.0, 2.0):
        cfg = EpisodeConfig(reward=RewardConfig(xte_weight=weight), start="corner")
        legs = LegBatch(4, cfg, seed=0)
        legs.spawn_training(None, np.random.default_rng(0))
        result = legs.rl_step(np.zeros((4, 3)))
        xte = cross_track_error_m(legs.sim.position_ned_m, legs.start_ned_m, legs.target_ned_m)
        np.testing.assert_allclose(result.terms.xte, -weight * xte * 0.31, atol=1e-12)
        paper = result.terms.time + result.terms.turn + result.terms.advance + result.terms.cross
        np.testing.assert_allclose(result.reward, paper + result.terms.xte)


def test_chain_episodes_fly_several_legs_before_done():
    cfg = EpisodeConfig(start="chain", chain_legs=3, keep_autopilot_state=True)
    venv = BatchedWaypointVecEnv(4, cfg, seed=0)
    venv.reset()
    legs_seen = [1] * 4
    finished = []
    for _ in range(400):
        before = venv.legs.target_ned_m.copy()
        _, rewards, dones, infos = venv.step(np.zeros((4, 3), dtype=np.float32))
        for i in range(4):
            if not dones[i] and infos[i]["outcome"] == "reached":
                legs_seen[i] += 1  # a leg reached inside the episode: the next one starts from its target
                np.testing.assert_allclose(venv.legs.start_ned_m[i], before[i])
                assert rewards[i] > 390  # the reach bonus is paid for every leg
            if dones[i]:
                finished.append((legs_seen[i], infos[i]["outcome"], infos[i]["episode"]["l"]))
                legs_seen[i] = 1
        if len(finished) >= 6:
            break
    assert len(finished) >= 6
    assert all(n == 3 and outcome == "reached" for n, outcome, _ in finished), finished
    assert all(steps > 3 * 5 for _, _, steps in finished)
    # the gymnasium env chains the same way
    env = WaypointEnv(cfg)
    env.reset(seed=1)
    reached = 0
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        reached += info["outcome"] == "reached"
        if terminated or truncated:
            break
    assert terminated and reached == 3
