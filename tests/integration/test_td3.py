"""`supervisor td3`: SB3's TD3 on the batched simulator, its path-following reward, the critic's extra state, and
the actor exported exactly. Real parts: real (short) TD3 runs, the real batched simulator, the export check
`supervisor export` runs."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from supervisor.learning import cli
from supervisor.learning.export import export
from supervisor.learning.reward import Outcome
from supervisor.learning.td3 import CRITIC_EXTRA, PathRewardVecEnv, TD3Settings, actor_policy, build_td3, td3
from supervisor.policy import NumpyPolicy

POLICIES = Path(__file__).resolve().parents[2] / "supervisor" / "policies"
TINY = dict(timesteps=256, n_envs=8, gradient_steps=2, batch_size=32, actor_warmup=4, validate_every=128,
            validation_paths=2)


def test_settings_refuse_what_td3_cannot_use():
    with pytest.raises(ValueError, match="gamma"):
        TD3Settings(gamma=1.0)
    with pytest.raises(ValueError, match="select"):
        TD3Settings(select="median")
    with pytest.raises(ValueError, match="time_cost"):
        TD3Settings(time_cost=float("nan"))
    with pytest.raises(ValueError, match="critic_width"):
        TD3Settings(critic_width=())
    with pytest.raises(ValueError):
        TD3Settings(wind="a gale")


def test_reward_is_the_per_second_path_fitness():
    """-k * (xte + time_cost) * dt per step, minus the fail penalty on a tipped, out-of-box or timed-out leg and
    not on a reached one (hand-worked numbers)."""
    env = PathRewardVecEnv(4, TD3Settings(xte_weight=10.0, time_cost=0.2, fail_penalty=100.0), seed=0)
    dt = 0.31
    result = SimpleNamespace(
        terms=SimpleNamespace(xte=-np.array([0.5, 0.0, 1.0, 2.0]) * dt, time=-np.full(4, dt)),
        outcome=np.array([Outcome.RUNNING, Outcome.REACHED, Outcome.TIPPED, Outcome.TIMEOUT]))
    np.testing.assert_allclose(env._reward(result), [-10 * 0.7 * dt, -10 * 0.2 * dt, -10 * 1.2 * dt - 100,
                                                     -10 * 2.2 * dt - 100])
    result.outcome = np.array([Outcome.OUT_OF_BOUNDS] * 4)
    assert np.all(env._reward(result) <= -100)


def test_a_real_step_charges_the_distance_from_the_legs_line():
    """On the simulator: the reward of a step equals -k (d + c) dt with d the distance of the vehicle from its
    leg's line at the step's end, computed here from the positions, not by the code under test."""
    settings = TD3Settings(xte_weight=10.0, time_cost=0.2)
    env = PathRewardVecEnv(6, settings, seed=3)
    env.reset()
    for _ in range(5):
        legs = env.legs
        start, target = legs.start_ned_m.copy(), legs.target_ned_m.copy()
        env.step_async(np.random.default_rng(1).uniform(-1, 1, (6, 3)))
        obs, reward, dones, _ = env.step_wait()
        running = ~dones
        pos = env.legs.sim.position_ned_m
        u = (target - start) / np.linalg.norm(target - start, axis=1, keepdims=True)
        rel = pos - start
        d = np.linalg.norm(rel - np.sum(rel * u, axis=1, keepdims=True) * u, axis=1)
        dt = settings.steps_u * 0.01
        np.testing.assert_allclose(reward[running], (-10 * (d + 0.2) * dt)[running], rtol=1e-5, atol=1e-5)
        assert obs.shape == (6, 12 + CRITIC_EXTRA) and np.isfinite(obs).all()


def test_the_critic_sees_the_line_the_actor_does_not():
    env = PathRewardVecEnv(5, TD3Settings(), seed=2)
    obs = env.reset()
    np.testing.assert_array_equal(obs[:, :12], env.legs.observe())  # the contract's 12, unchanged
    legs = env.legs
    rel = legs.sim.position_ned_m - legs.start_ned_m
    cross = rel - np.sum(rel * legs.u_hat, axis=1, keepdims=True) * legs.u_hat
    np.testing.assert_allclose(obs[:, 12:15], np.clip(cross / 2.0, -3, 3), atol=1e-6)
    np.testing.assert_allclose(obs[:, 17:20], legs.u_hat, atol=1e-6)
    np.testing.assert_allclose(obs[:, 20:23], legs.sim.wind_force_ned_n / 7.0, atol=1e-6)


def test_the_actor_is_the_contracts_mlp_and_ignores_the_critics_state():
    """The trained torch actor and the exported numpy policy agree to 1e-6, inside and beyond the action limits;
    changing the critic-only values does not move the action."""
    settings = TD3Settings(**TINY)
    env = PathRewardVecEnv(settings.n_envs, settings, settings.seed)
    model = build_td3(settings, env)
    policy = actor_policy(model, settings.contract())
    evolved = NumpyPolicy.load(POLICIES / "evolved.npz")
    for w, v in zip(policy.weights, evolved.weights, strict=True):  # --init evolved: its weights exactly
        np.testing.assert_allclose(w, v, atol=1e-7)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (500, 12 + CRITIC_EXTRA)).astype(np.float32)
    with torch.no_grad():
        torch_action = model.actor(torch.as_tensor(obs)).numpy()
        obs2 = obs.copy()
        obs2[:, 12:] = rng.uniform(-3, 3, obs2[:, 12:].shape)
        np.testing.assert_array_equal(torch_action, model.actor(torch.as_tensor(obs2)).numpy())
        for m in model.actor.mu:  # push the output into the clip
            if isinstance(m, torch.nn.Linear):
                m.weight.mul_(5.0)
        big = model.actor(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(policy.act(obs[:, :12]), torch_action, atol=1e-6)
    assert np.abs(big).max() == 1.0 and np.mean(np.abs(big) == 1.0) > 0.1
    # float32 torch vs float64 numpy with 5x weights: the clip agrees exactly, the rest to float32 rounding
    np.testing.assert_allclose(actor_policy(model, settings.contract()).act(obs[:, :12]), big, atol=1e-5)


def test_init_refuses_a_policy_of_another_contract():
    with pytest.raises(ValueError, match="contract"):
        build_td3(TD3Settings(init=str(POLICIES / "nominal.npz"), **TINY),
                  PathRewardVecEnv(8, TD3Settings(**TINY), 0))


def test_td3_command_writes_a_policy_the_daemon_can_fly_and_repeats_with_its_seed(tmp_path):
    model, npz, ckpt = tmp_path / "t.zip", tmp_path / "t.npz", tmp_path / "ckpt"
    args = ["td3", "--timesteps", "256", "--n-envs", "8", "--gradient-steps", "2", "--batch-size", "32",
            "--actor-warmup", "4", "--validate-every", "128", "--validation-paths", "2", "--seed", "5",
            "--init", "zero", "--select", "best", "--checkpoint-dir", str(ckpt)]
    assert cli.main(args + ["-o", str(model), "--export", str(npz), "--no-progress"]) == 0
    policy = NumpyPolicy.load(npz)
    meta = policy.metadata
    assert meta.command.startswith("supervisor td3 --timesteps 256") and meta.seed == 5
    assert meta.extra["algorithm"] == "td3" and meta.extra["settings"]["init"] == "zero"
    rows = meta.extra["validation"]
    assert len(rows) == 4 and rows[-1]["t"] == 256  # steps 8, 128, 256 and the final actor
    best = max(range(len(rows)), key=lambda i: (rows[i]["fitness"], i))
    assert meta.extra["selected_timesteps"] == rows[best]["t"]
    chosen = NumpyPolicy.load(sorted(ckpt.glob("*.npz"))[best])
    for w, v in zip(policy.weights, chosen.weights, strict=True):
        np.testing.assert_array_equal(w, v)
    assert np.abs(np.concatenate([b.ravel() for b in policy.biases[-1:]])).max() < 0.05  # started near action 0
    # the same seed, the same weights (through the library call this time)
    again = td3(TD3Settings(**dict(TINY, seed=5, init="zero", select="best")), tmp_path / "b.zip")
    twin, err = export(again.model_path, tmp_path / "b.npz")
    assert err <= 1e-6
    for w, v in zip(policy.weights, twin.weights, strict=True):
        np.testing.assert_array_equal(w, v)


def test_td3_command_names_a_bad_option(tmp_path, capsys):
    rc = cli.main(["td3", "--critic-width", "256,0", "-o", str(tmp_path / "x.zip")])
    assert rc == 1 and "critic_width" in capsys.readouterr().err
    rc = cli.main(["td3", "-o", str(tmp_path / "x.npz")])
    assert rc == 1 and ".zip" in capsys.readouterr().err


def test_ctrl_c_keeps_the_actor_beside_the_output(tmp_path):
    """An interrupted run (KeyboardInterrupt inside learn, here from the progress hook at the second validation)
    writes NAME_interrupted.zip, exportable, and never the requested output."""
    calls = []

    def progress(row):
        calls.append(row)
        if len(calls) == 2:
            raise KeyboardInterrupt

    output = tmp_path / "run.zip"
    with pytest.raises(KeyboardInterrupt, match="run_interrupted.zip"):
        td3(TD3Settings(**dict(TINY, init="zero")), output, command="supervisor td3 …", progress=progress)
    assert not output.exists()
    policy, err = export(tmp_path / "run_interrupted.zip", tmp_path / "run.npz")
    assert err <= 1e-6 and policy.metadata.extra["algorithm"] == "td3"
    assert policy.metadata.extra["train_timesteps"] == 128 and len(policy.metadata.extra["validation"]) == 2


def test_a_v1_actor_widened_to_v2_acts_exactly_as_before():
    """--contract-version 2 --init v1.npz: the v2 actor copies the v1 weights for the 12 shared inputs and has
    zeros on the 14 new ones, so it gives the v1 policy's action on the same 12 values whatever the rest; in
    numpy, in the torch actor TD3 trains, and in flight (the same paths flown alike)."""
    from supervisor.learning.batch import EpisodeConfig
    from supervisor.learning.common.actor import widened
    from supervisor.learning.common.paths import random_paths
    from supervisor.learning.fly import fly

    v1 = NumpyPolicy.load(POLICIES / "td3.npz")
    settings = TD3Settings(**dict(TINY, contract_version=2, init=str(POLICIES / "td3.npz")))
    contract = settings.contract()
    assert contract.version == 2 and contract.observation_size == 26
    v2 = widened(v1, contract)
    assert v2.contract.version == 2 and v2.weights[0].shape == (v1.weights[0].shape[0], 26)
    rng = np.random.default_rng(3)
    obs = rng.uniform(-1, 1, (500, 26 + CRITIC_EXTRA)).astype(np.float32)
    # equal up to the matmul's summation order (the zero columns add exact zeros, not always in the same order)
    np.testing.assert_allclose(v2.act(obs[:, :26]), v1.act(obs[:, :12]), rtol=0, atol=1e-12)
    model = build_td3(settings, PathRewardVecEnv(settings.n_envs, settings, settings.seed))
    with torch.no_grad():
        torch_action = model.actor(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(torch_action, v1.act(obs[:, :12]), atol=1e-6)
    np.testing.assert_array_equal(actor_policy(model, contract).weights[0][:, 12:], 0.0)
    runs = random_paths(np.random.default_rng(5), 4, box_m=20.0, wind="0-7@0-360", legs_per_path=3,
                        max_turn_deg=150.0)
    flown = [fly(runs, p.act, EpisodeConfig(contract=p.contract), seed=0) for p in (v1, v2)]
    for a, b in zip(*flown, strict=True):
        assert a.mean_xte_m == pytest.approx(b.mean_xte_m, abs=1e-6) and a.time_s == pytest.approx(b.time_s, abs=0.02)


def test_td3_trains_and_exports_a_contract_v2_policy(tmp_path):
    """A short real v2 run: the actor sees the 26 v2 values (the critic 26 + CRITIC_EXTRA), the exported file
    is a loadable v2 policy that records the contract version and flies."""
    model, npz = tmp_path / "v2.zip", tmp_path / "v2.npz"
    args = ["td3", "--contract-version", "2", "--init", str(POLICIES / "td3.npz"), "--timesteps", "256",
            "--n-envs", "8", "--gradient-steps", "2", "--batch-size", "32", "--actor-warmup", "4",
            "--validate-every", "128", "--validation-paths", "2", "--seed", "1"]
    assert cli.main(args + ["-o", str(model), "--export", str(npz), "--no-progress"]) == 0
    policy = NumpyPolicy.load(npz)
    assert policy.contract.version == 2 and policy.weights[0].shape[1] == 26
    assert policy.metadata.extra["settings"]["contract_version"] == 2
    assert policy.metadata.command.startswith("supervisor td3 --contract-version 2")
    env = PathRewardVecEnv(4, TD3Settings(**dict(TINY, contract_version=2)), seed=0)
    assert env.reset().shape == (4, 26 + CRITIC_EXTRA)
    assert np.all(np.isfinite(policy.act(env.reset()[:, :26])))


def test_init_refuses_a_v2_policy_for_a_v1_run(tmp_path):
    v2 = tmp_path / "v2.npz"
    from supervisor.learning.common.actor import widened

    widened(NumpyPolicy.load(POLICIES / "td3.npz"), TD3Settings(contract_version=2).contract()).save(v2)
    with pytest.raises(ValueError, match="contract v2 policy cannot start a contract v1 run"):
        build_td3(TD3Settings(init=str(v2), **TINY), PathRewardVecEnv(8, TD3Settings(**TINY), 0))


def test_the_anchor_charges_the_actors_distance_from_its_initial_actor():
    """--anchor-weight: the actor's objective Q1 (critic.q1_forward, which only the actor loss calls) is the
    critic's own at the initial actor's action and lower by weight * mean|Q| * mean (a - a0)^2 elsewhere; the
    critics' loss (critic(...)) is untouched."""
    plain = build_td3(TD3Settings(**TINY), PathRewardVecEnv(8, TD3Settings(**TINY), 0))
    anchored = build_td3(TD3Settings(**dict(TINY, anchor_weight=2.0)), PathRewardVecEnv(8, TD3Settings(**TINY), 0))
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (64, 12 + CRITIC_EXTRA)).astype(np.float32))
    with torch.no_grad():
        a0 = anchored.actor(obs)
        np.testing.assert_allclose(anchored.critic.q1_forward(obs, a0).numpy(),
                                   plain.critic.q1_forward(obs, a0).numpy(), atol=1e-6)
        shifted = (a0 + 0.3).clamp(-1, 1)
        q = plain.critic.q1_forward(obs, shifted)
        expected = q - 2.0 * q.abs().mean() * torch.mean((shifted - a0) ** 2, dim=1, keepdim=True)
        np.testing.assert_allclose(anchored.critic.q1_forward(obs, shifted).numpy(), expected.numpy(), atol=1e-6)
        np.testing.assert_allclose(anchored.critic(obs, shifted)[0].numpy(), q.numpy(), atol=1e-6)


def _segment_distance(p, a, b):
    d = b - a
    t = np.clip(np.sum((p - a) * d, axis=1) / np.sum(d * d, axis=1), 0, 1)
    return np.linalg.norm(p - a - t[:, None] * d, axis=1)


def test_xte_to_path_charges_the_distance_to_the_planned_path_on_a_chain():
    """--xte-to path: each step costs -k (d + c) dt with d the distance to the nearer of the leg's segment and the
    previous leg's, computed here from the legs the test saw begin; after a turn that is less than the distance
    to the new leg's line, which the default charges."""
    settings = TD3Settings(xte_weight=10.0, time_cost=0.2, xte_to="path")
    env = PathRewardVecEnv(8, settings, seed=3)
    env.reset()
    previous = np.full((8, 3), np.nan)
    cheaper = 0
    for _ in range(60):
        legs = env.legs
        start, target = legs.start_ned_m.copy(), legs.target_ned_m.copy()
        env.step_async(np.zeros((8, 3)))
        obs, reward, dones, _ = env.step_wait()
        pos = env.legs.sim.position_ned_m
        same_leg = ~dones & np.all(env.legs.start_ned_m == start, axis=1)

        d = _segment_distance(pos, start, target)
        chained = np.isfinite(previous[:, 0])
        d[chained] = np.minimum(d[chained], _segment_distance(pos, np.nan_to_num(previous), start)[chained])
        dt = settings.steps_u * 0.01
        np.testing.assert_allclose(reward[same_leg], (-10 * (d + 0.2) * dt)[same_leg], rtol=1e-5, atol=1e-5)
        u = (target - start) / np.linalg.norm(target - start, axis=1, keepdims=True)
        rel = pos - start
        line = np.linalg.norm(rel - np.sum(rel * u, axis=1, keepdims=True) * u, axis=1)
        cheaper += int(np.sum(same_leg & chained & (d < line - 0.05)))
        # a leg that went on in its chain: its start was the last target, its previous leg the last leg
        went_on = ~dones & ~np.all(env.legs.start_ned_m == start, axis=1)
        np.testing.assert_array_equal(env.legs.start_ned_m[went_on], target[went_on])
        np.testing.assert_array_equal(env.legs.previous_start_ned_m[went_on], start[went_on])
        previous[went_on] = start[went_on]
        previous[dones] = np.nan  # a new episode: a first leg
    assert cheaper > 0  # capture transients happened, and the path charged them less than the line would


def test_the_wind_curriculum_scales_the_drawn_winds_up_to_all_of_them():
    """--wind-curriculum F: every wind drawn is scaled from 0.3 of itself to 1 over the first F of the run (this
    env's share of its transitions); off, nothing is scaled. Same draws either way: only their force differs."""
    plain = PathRewardVecEnv(8, TD3Settings(n_envs=8, timesteps=1000), seed=5)
    ramped = PathRewardVecEnv(8, TD3Settings(n_envs=8, timesteps=1000, wind_curriculum=0.5), seed=5)
    plain.reset()
    ramped.reset()
    assert plain.legs.wind_scale == 1.0 and ramped.legs.wind_scale == pytest.approx(0.3)
    np.testing.assert_allclose(ramped.legs.sim._wind[:, :3], 0.3 * plain.legs.sim._wind[:, :3])  # mean force
    scales = []
    for _ in range(70):  # 560 transitions: past the ramp's 500
        for env in (plain, ramped):
            env.step_async(np.zeros((8, 3)))
            env.step_wait()
        scales.append(ramped.legs.wind_scale)
    assert plain.legs.wind_scale == 1.0
    np.testing.assert_allclose(scales[:3], [0.3, 0.3 + 0.7 * 8 / 500, 0.3 + 0.7 * 16 / 500])
    assert scales[-1] == 1.0 and np.all(np.diff(scales) >= 0)
    with pytest.raises(ValueError, match="wind_curriculum"):
        TD3Settings(wind_curriculum=1.5)
    with pytest.raises(ValueError, match="xte_to"):
        TD3Settings(xte_to="polyline")


def test_validation_fitness_judges_the_error_the_reward_charges():
    from supervisor.learning.common.paths import PathFitness

    run = SimpleNamespace(time_ratio=1.1, completed=True, n_legs=5, legs_reached=5, mean_xte_m=0.2,
                          path_deviation_mean_m=0.05)
    assert PathFitness()(run) == pytest.approx(-100 * 0.2 - 20 * 0.1)
    assert PathFitness(deviation="path")(run) == pytest.approx(-100 * 0.05 - 20 * 0.1)
    never_reached = SimpleNamespace(**{**vars(run), "path_deviation_mean_m": float("nan"), "completed": False,
                                       "legs_reached": 0})
    assert PathFitness(deviation="path")(never_reached) == pytest.approx(-100 * 0.2 - 20 - 50 * 5)
    with pytest.raises(ValueError, match="deviation"):
        PathFitness(deviation="polyline")


def test_the_td3_commands_new_options_default_to_the_settings_defaults():
    import argparse

    from supervisor.learning.cli.paths import add_td3

    parser = argparse.ArgumentParser()
    add_td3(parser.add_subparsers())
    args = parser.parse_args(["td3", "-o", "actor.zip"])
    defaults = TD3Settings()
    assert (args.xte_to, args.wind_curriculum) == (defaults.xte_to, defaults.wind_curriculum) == ("line", 0.0)
    args = parser.parse_args(["td3", "-o", "actor.zip", "--xte-to", "path", "--wind-curriculum", "0.5"])
    assert (args.xte_to, args.wind_curriculum) == ("path", 0.5)


def test_the_wind_curriculum_holds_across_a_new_vehicle():
    """The flight task draws a new vehicle (a new simulator batch) every --randomise-every transitions and spawns
    every episode again: those winds are the curriculum's too, not full strength."""
    flight = dict(task="flight", contract_version=2, n_envs=8, vehicle_groups=1, randomise_every=8, timesteps=1000)
    plain = PathRewardVecEnv(8, TD3Settings(**flight), seed=5)
    ramped = PathRewardVecEnv(8, TD3Settings(**flight, wind_curriculum=0.5), seed=5)
    for env in (plain, ramped):
        env.reset()
        env.step_async(np.zeros((8, 3)))
        env.step_wait()  # 8 transitions: a new vehicle, every episode spawned again
    from sim_bridge.wind import W_FORCE, W_TURB

    assert len(ramped.draws) == 2 and ramped.legs.wind_scale == pytest.approx(0.3)
    mean = slice(W_FORCE, W_FORCE + 3)  # the mean wind (no public getter; read only); the gusts are not scaled
    np.testing.assert_allclose(ramped.legs.sim._wind[:, mean], 0.3 * plain.legs.sim._wind[:, mean])
    np.testing.assert_allclose(ramped.legs.sim._wind[:, W_TURB], plain.legs.sim._wind[:, W_TURB])
