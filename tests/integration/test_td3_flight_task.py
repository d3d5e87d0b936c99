"""`supervisor td3 --task flight` (issue 19's training task): legs of 2 m to a box at turns up to 180 deg, winds to
20 N with gusts and a change mid-episode, the vehicle's mass and motor lag and two gains randomised. Real parts:
the real batched simulator behind the real VecEnvs; the defaults (task "legs") are unchanged."""

import numpy as np
import pytest

from sim_bridge.airframe import TAROT_T18, scaled_airframe
from sim_bridge.core import BatchSim
from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.reward import Outcome
from supervisor.learning.td3 import CRITIC_EXTRA, CRITIC_VEHICLE, TD3Settings, training_env
from supervisor.learning.vec_env import BatchedWaypointVecEnv, DomainRandomisation, VehicleGroups
from supervisor.learning.wind import WindSpec

FLIGHT = dict(task="flight", contract_version=2, n_envs=16, vehicle_groups=4, randomise_every=128)


def test_the_legs_task_is_what_it_was():
    """Without --task flight nothing of the flight task is on: 0.25-0.6 box legs, the wind spec's gusts, one wind
    per episode, one nominal vehicle on one batch bounded by the box."""
    s = TD3Settings()
    cfg = s.episode_config()
    assert cfg.leg_length_m is None and cfg.gusts_rms_n_range is None and cfg.wind_change_s is None
    assert s.randomisation() is None and s.wind == "0-7@0-360" and s.max_turn_deg == 150.0
    env = training_env(TD3Settings(n_envs=4))
    assert not isinstance(env, VehicleGroups) and env.randomisation is None and not env.legs.corridor_bounds


def test_a_scaled_airframe_is_the_vehicle_batchsim_flies():
    """The public airframe mapping changes the simulated mass: a heavier vehicle, same thrust and gains, sinks
    further below its hover target before its integrator trims it out."""
    heavy = scaled_airframe(None, mass_scale=1.2, motor_lag_scale=2.0)
    assert heavy["mass_kg"] == pytest.approx(1.2 * TAROT_T18["mass_kg"])
    assert heavy["motor_time_constant_s"] == pytest.approx(2.0 * TAROT_T18["motor_time_constant_s"])
    with pytest.raises(ValueError, match="mass_scale"):
        scaled_airframe(None, mass_scale=0.0)
    sags = []
    for airframe in (None, heavy):
        sim = BatchSim(1, seed=0, airframe=airframe)
        sim.reset(None, position_ned_m=[0.0, 0.0, -30.0], airborne=True)
        sim.set_target(None, position_ned_m=[0.0, 0.0, -30.0])
        sim.step(20)  # the mass is felt before the cascade reacts
        sags.append(float(sim.position_ned_m[0, 2] + 30.0))
    assert sags[0] == pytest.approx(0.0, abs=1e-3) and sags[1] > sags[0] + 1e-3  # NED: down is +


def test_flight_episodes_fly_long_and_short_legs_at_any_turn_in_gusts():
    cfg = TD3Settings(**FLIGHT).episode_config()
    assert cfg.leg_length_m == (2.0, 20.0) and cfg.max_turn_deg == 150.0  # the CLI makes it 180 (below)
    rng = np.random.default_rng(0)
    legs = LegBatch(64, cfg.with_(max_turn_deg=180.0), seed=0)
    legs.spawn_training(None, rng)
    lengths = [np.linalg.norm(legs.target_ned_m - legs.start_ned_m, axis=1)]
    turns = []
    for _ in range(6):  # the next leg of each chain, as continue_chain begins it
        u0 = legs.u_hat.copy()
        legs.outcome[:] = Outcome.REACHED
        legs.continue_chain(np.ones(64, bool), rng)
        lengths.append(np.linalg.norm(legs.target_ned_m - legs.start_ned_m, axis=1))
        turns.append(np.degrees(np.arccos(np.clip(np.sum(u0 * legs.u_hat, axis=1), -1, 1))))
    lengths, turns = np.concatenate(lengths), np.concatenate(turns)
    assert lengths.min() >= 2.0 and lengths.max() <= 20.0 and lengths.min() < 4.0 and lengths.max() > 18.0
    assert turns.max() > 160.0
    # gusts per episode: calm mean wind, yet the force varies
    calm = cfg.with_(wind=WindSpec.parse("0"))
    gusty = LegBatch(8, calm, seed=0)
    gusty.spawn_training(None, np.random.default_rng(1))
    forces = []
    for _ in range(50):
        gusty.sim.step(5)
        forces.append(gusty.sim.wind_force_ned_n)
    assert np.std(np.array(forces)[:, :, :2]) > 0.05


def test_the_wind_changes_once_mid_episode():
    cfg = EpisodeConfig(wind=WindSpec.parse("5-20@0-360"), start="chain", chain_legs=50, keep_autopilot_state=True,
                        wind_change_s=(1.0, 2.0))
    env = BatchedWaypointVecEnv(8, cfg, seed=0)
    env.reset()
    before = env.legs.sim._wind.copy()  # the mean wind set (no public getter; read only)
    changed_at = env._wind_change_at.copy()
    assert np.all((changed_at >= 1.0) & (changed_at <= 2.0))
    for _ in range(12):  # 12 x 0.31 s > 2 s
        env.step(np.zeros((8, 3)))
    assert np.all(np.isinf(env._wind_change_at))  # each changed once
    assert np.all(np.any(env.legs.sim._wind != before, axis=1))


def test_the_vehicle_and_gains_are_redrawn_per_group_and_the_episodes_cut_as_truncations():
    settings = TD3Settings(**FLIGHT)
    env = training_env(settings)
    assert isinstance(env, VehicleGroups) and len(env.groups) == 4 and env.num_envs == 16
    obs = env.reset()
    assert obs.shape == (16, 26 + CRITIC_EXTRA + CRITIC_VEHICLE)
    masses = {g.legs.sim.airframe["mass_kg"] for g in env.groups}
    assert len(masses) == 4  # a vehicle per group
    nominal_mass = TAROT_T18["mass_kg"]
    for g in env.groups:
        assert g.legs.corridor_bounds
        assert 0.8 * nominal_mass <= g.legs.sim.airframe["mass_kg"] <= 1.2 * nominal_mass
        for gain in ("PSC_POSXY_P", "PSC_VELXY_P"):
            assert 0.8 <= g.legs.sim.params[gain] / g.base_params[gain] <= 1.2
    assert env.base_params["PSC_POSXY_P"] == BatchSim(1).params["PSC_POSXY_P"]  # what the file records
    first = [g.legs.sim for g in env.groups]
    truncated = 0
    for _ in range(32):  # a group of 4 envs draws every 128 of its transitions: after 32 vector steps
        obs, reward, dones, infos = env.step(np.zeros((16, 3)))
        truncated += sum(bool(i.get("TimeLimit.truncated")) for i, d in zip(infos, dones, strict=True) if d)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert all(g.legs.sim is not s for g, s in zip(env.groups, first, strict=True))
    assert len(env.draws) == 8 and truncated >= 16 - int(np.sum(dones))
    assert DomainRandomisation().gain_scale == (0.8, 1.2) and DomainRandomisation().mass_scale == (0.8, 1.2)


def test_flight_validation_paths_are_the_flight_tasks():
    runs = TD3Settings(**dict(FLIGHT, validation_paths=8)).validation_runs()
    lengths = [np.linalg.norm(leg.target_ned_m - leg.start_ned_m) for r in runs for leg in r.legs[1:]]
    assert min(lengths) >= 2.0 and max(lengths) <= 20.0
    assert max(r.force_n for r in runs) > 7.0 and all(0 <= r.gusts_rms_n <= 3 for r in runs)
    assert any(r.gusts_rms_n > 0 for r in runs)


def test_the_critic_sees_the_vehicle_flying_now():
    env = training_env(TD3Settings(**FLIGHT))
    obs = env.reset()
    for k, g in enumerate(env.groups):
        rows = obs[4 * k:4 * k + 4, -CRITIC_VEHICLE:]
        np.testing.assert_allclose(rows, np.broadcast_to(np.array(list(g.draws[-1].values())) - 1.0, rows.shape),
                                   atol=1e-6)


def _chain_legs(cfg: EpisodeConfig, n: int, legs: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Every leg of n chains (start, target), as spawn_training and continue_chain draw them."""
    rng = np.random.default_rng(seed)
    batch = LegBatch(n, cfg, seed=0)
    batch.spawn_training(None, rng)
    starts, targets = [batch.start_ned_m.copy()], [batch.target_ned_m.copy()]
    for _ in range(legs - 1):
        batch.outcome[:] = Outcome.REACHED
        batch.continue_chain(np.ones(n, bool), rng)
        starts.append(batch.start_ned_m.copy())
        targets.append(batch.target_ned_m.copy())
    return np.stack(starts, 1), np.stack(targets, 1)


@pytest.mark.parametrize("version", [1, 2])
def test_sloped_flight_legs_climb_and_descend_within_the_grade_and_a_band(version):
    """--max-grade: the legs after the first climb or descend by up to the grade (Langley's legs climb 15 m over
    315 m; every training path was flat, and the Langley path's deviation is 93 % vertical), both ways, the
    altitude held within CHAIN_ALTITUDE_BAND_M of the training altitude however long the chain."""
    from supervisor.learning.batch import CHAIN_ALTITUDE_BAND_M, TRAINING_TARGET_NED_M

    cfg = TD3Settings(**dict(FLIGHT, contract_version=version), max_grade=0.5, chain_legs=40).episode_config()
    assert cfg.max_grade == 0.5
    start, target = _chain_legs(cfg, 32, 40)
    step = target[:, 1:] - start[:, 1:]  # the first leg is the corner start's: flat
    run = np.linalg.norm(step[..., :2], axis=-1)
    grade = -step[..., 2] / run  # NED: a climb is negative z
    assert np.all(np.abs(grade) <= 0.5 + 1e-9)
    assert (grade > 0.2).any() and (grade < -0.2).any()
    assert np.all(np.abs(target[..., 2] - TRAINING_TARGET_NED_M[2]) <= CHAIN_ALTITUDE_BAND_M + 1e-9)
    np.testing.assert_allclose(start[:, 1:], target[:, :-1])  # still one chained path
    flat_start, flat_target = _chain_legs(TD3Settings(**dict(FLIGHT, contract_version=version), chain_legs=40)
                                          .episode_config(), 32, 40)
    assert np.all(flat_target[..., 2] == TRAINING_TARGET_NED_M[2])


def test_sloped_validation_paths_and_bad_grades():
    s = TD3Settings(**FLIGHT, max_grade=0.1)
    runs = s.validation_runs()
    rises = [leg.target_ned_m[2] - leg.start_ned_m[2] for run in runs for leg in run.legs[1:]]
    assert max(rises) > 0.05 and min(rises) < -0.05
    assert all(leg.target_ned_m[2] == runs[0].legs[1].start_ned_m[2] for leg in TD3Settings(**FLIGHT)
               .validation_runs()[0].legs[1:])
    with pytest.raises(ValueError, match="max_grade"):
        TD3Settings(max_grade=0.1)  # the legs task stays flat
    with pytest.raises(ValueError, match="max_grade"):
        TD3Settings(**FLIGHT, max_grade=-0.1)
    with pytest.raises(ValueError, match="max_grade"):
        EpisodeConfig(max_grade=float("nan"))
