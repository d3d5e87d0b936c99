"""supervisor.learning.common holds what the algorithms share: train, evolve and td3 import it and never one
another, and the PPO file evolve and td3 write starts from the actor `train` starts from with the same seed."""

import ast
from pathlib import Path

import numpy as np

LEARNING = Path(__file__).resolve().parents[2] / "supervisor" / "learning"
ALGORITHMS = ("train", "evolve", "td3")


def _imported(path: Path) -> set[str]:
    """Every module ``path`` imports, at module level or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_no_algorithm_imports_another_and_common_imports_none():
    crossings = [f"{algo}.py imports supervisor.learning.{other}" for algo in ALGORITHMS for other in ALGORITHMS
                 if other != algo and f"supervisor.learning.{other}" in _imported(LEARNING / f"{algo}.py")]
    for path in sorted((LEARNING / "common").glob("*.py")):
        crossings += [f"common/{path.name} imports {m}" for m in _imported(path)
                      if m in {f"supervisor.learning.{a}" for a in ALGORITHMS}]
    assert not crossings, crossings


def test_the_path_methods_start_from_trains_initial_actor():
    """evolve's and td3's model file (PathSettings.ppo_model, SB3's defaults for PPO's training settings) holds
    the actor train.build_model makes with the same seed and width, weight for weight."""
    from supervisor.learning.common.actor import get_actor_weights
    from supervisor.learning.evolve import EvolveSettings
    from supervisor.learning.train import TrainSettings, build_model
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    path = EvolveSettings(seed=7, net_width=16, iterations=1)
    env = BatchedWaypointVecEnv(1, path.episode_config(), seed=7)
    mine, shapes = get_actor_weights(path.ppo_model(env))
    trains, _ = get_actor_weights(build_model(TrainSettings(seed=7, net_width=16), env))
    assert shapes == [(16, 12), (16, 16), (3, 16)]
    np.testing.assert_array_equal(mine, trains)


def _v2_with_lean(lean_rad: float):
    from supervisor.observation import default_observation_bounds
    from supervisor.policy import Contract

    low, high = default_observation_bounds(20.0, 2, lean_rad)
    return Contract(bounding_box_m=20.0, version=2, obs_low=tuple(low), obs_high=tuple(high))


def test_a_v2_run_bounds_the_lean_by_the_vehicles_angle_max():
    """The T-18's 15 deg ANGLE_MAX keeps the paper's pi/12 to the bit (the shipped files' contract); the octa's
    30 deg widens roll and pitch alone; v1 keeps the paper's bounds whatever the vehicle."""
    import math

    from sim_bridge.params import read_parm
    from supervisor.learning.common.settings import RunSettings
    from supervisor.policy import Contract, NumpyPolicy

    t18 = RunSettings(contract_version=2).contract()
    assert t18 == Contract.with_box(20.0, version=2) == NumpyPolicy.load("supervisor/policies/td3_v2.npz").contract
    octa = RunSettings(contract_version=2, params=read_parm("sim_bridge/airframes/octa_3kg.parm")).contract()
    changed = [i for i, (a, b) in enumerate(zip(octa.obs_high, t18.obs_high, strict=True)) if a != b]
    assert [octa.observation_names[i] for i in changed] == ["roll_rad", "pitch_rad"]
    assert octa.obs_high[6] == math.radians(30.0) and octa.obs_low[7] == -math.radians(30.0)
    assert RunSettings(params={"ANGLE_MAX": 3000.0}).contract() == Contract.with_box(20.0)  # v1


def test_a_v1_actor_widened_to_wider_lean_bounds_acts_as_before_within_its_own():
    """Roll and pitch scaled by 30 deg instead of 15: the widened actor's columns and bias are rescaled, so on
    any raw observation inside the v1 bounds it acts as the v1 actor does; a narrower bound is refused."""
    import dataclasses
    import math

    import pytest

    from supervisor.learning.common.actor import widened
    from supervisor.observation import scale_observation
    from supervisor.policy import NumpyPolicy

    v1 = NumpyPolicy.load("supervisor/policies/td3.npz")
    wide = _v2_with_lean(math.radians(30.0))
    rng = np.random.default_rng(4)
    raw = rng.uniform(wide.obs_low, wide.obs_high, (400, wide.observation_size))
    raw[:, :12] = rng.uniform(v1.contract.obs_low, v1.contract.obs_high, (400, 12))
    np.testing.assert_allclose(widened(v1, wide).act(scale_observation(raw, wide)),
                               v1.act(scale_observation(raw[:, :12], v1.contract)), atol=1e-6)
    low, high = np.array(wide.obs_low), np.array(wide.obs_high)
    low[6:8], high[6:8] = -math.radians(10.0), math.radians(10.0)
    with pytest.raises(ValueError, match="roll_rad, pitch_rad more narrowly"):
        widened(v1, dataclasses.replace(wide, obs_low=tuple(low), obs_high=tuple(high)))


def test_a_narrower_actor_is_broadened_and_acts_as_before():
    """`clone --width 256` from a 128-unit teacher: the new units start fed by small weights and feeding
    nothing, so the broadened actor's action is the teacher's to the bit, and a narrower width is refused."""
    import pytest

    from supervisor.learning.common.actor import broadened, starting_policy
    from supervisor.policy import Contract

    contract = Contract.with_box(20.0, version=2)
    narrow = starting_policy("supervisor/policies/td3.npz", contract, 128)
    wide = starting_policy("supervisor/policies/td3.npz", contract, 256)
    assert [w.shape for w in wide.weights] == [(256, 26), (256, 256), (3, 256)]
    assert np.any(wide.weights[0][128:] != 0.0) and np.all(wide.weights[2][:, 128:] == 0.0)
    observation = np.random.default_rng(6).uniform(-1.0, 1.0, (300, 26))
    np.testing.assert_array_equal(wide.act(observation), narrow.act(observation))
    with pytest.raises(ValueError, match="only more units"):
        broadened(wide, 128)
