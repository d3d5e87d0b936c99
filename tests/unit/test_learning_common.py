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
