"""Random multi-leg paths and the path follower's fitness on them: what evolve trains on and td3 validates
on, with the settings base (PathSettings) of the methods that train on such paths."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.common.model_file import build_ppo
from supervisor.learning.common.settings import RunSettings
from supervisor.learning.fly import LegSpec, RunResult, RunSpec
from supervisor.learning.reward import XTE_TO, RewardConfig
from supervisor.learning.wind import WindSpec

PATH_ALTITUDE_NED_M = -30.0  # paths fly this high: clear of the ground with the corridor's margin


@dataclass
class PathSettings(RunSettings):
    """What the methods trained on random paths (`evolve`, `td3`) share beyond RunSettings: the paths' turns,
    a wind per path by default, and the PPO model file their actor is written into.

    :param max_turn_deg: largest turn between consecutive legs
    """

    wind: str = "0-7@0-360"
    max_turn_deg: float = 150.0

    def _problems(self) -> list[str]:
        problems = super()._problems()
        if not 0 <= self.max_turn_deg <= 180:
            problems.append(f"max_turn_deg={self.max_turn_deg!r} (expected 0..180)")
        return problems

    def _check_wind_and_contract(self) -> None:
        self.wind_spec()  # raises on a bad spec
        self.contract()  # raises ContractError on a bad box / scaling / steps_u

    def episode_config(self) -> EpisodeConfig:
        """How the paths are flown (fly()): the contract, the reward's box, the wind, the gains and the airframe
        (td3 adds its training episodes' settings)."""
        return EpisodeConfig(contract=self.contract(), reward=RewardConfig(bounding_box_m=self.bounding_box_m),
                             wind=self.wind_spec(), params=dict(self.params), airframe=self.airframe)

    def ppo_model(self, env: Any) -> Any:
        """A fresh SB3 PPO of this actor width on ``env``, initialised as `train` would with this seed: the
        model file `supervisor export` reads, which evolve and td3 fill with their actor."""
        return build_ppo(env, net_width=self.net_width, seed=self.seed)


def random_paths(rng: np.random.Generator, n: int, *, box_m: float, wind: str, legs_per_path: int,
                 max_turn_deg: float, leg_length_m: tuple[float, float] | None = None,
                 gusts_rms_n: tuple[float, float] | None = None, max_grade: float = 0.0) -> list[RunSpec]:
    """n random flights, each in its own wind drawn from ``wind``: ``legs_per_path`` legs of 0.25-1 box (or
    uniform in ``leg_length_m``) at random bearings (turns up to ``max_turn_deg``), horizontal or, with
    ``max_grade``, climbing or descending by a grade uniform in +-max_grade, after a first leg from a random start
    (+-3 m, +-1 m high, a random velocity) to the first waypoint; gusts uniform in ``gusts_rms_n`` (rms N) per
    flight when given, else none."""
    force, heading = WindSpec.parse(wind).sample(rng, n)
    runs = []
    for k in range(n):
        bearing = rng.uniform(-math.pi, math.pi)
        points = [np.array([0.0, 0.0, PATH_ALTITUDE_NED_M])]
        for _ in range(legs_per_path):
            length = rng.uniform(0.25, 1.0) * box_m if leg_length_m is None else rng.uniform(*leg_length_m)
            rise = length * rng.uniform(-max_grade, max_grade) if max_grade > 0 else 0.0  # flat: draws as before
            step = np.array([length * math.cos(bearing), length * math.sin(bearing), rise])
            points.append(points[-1] + step)
            bearing += math.radians(rng.uniform(-max_turn_deg, max_turn_deg))
        start = points[0] + np.array([*rng.uniform(-3.0, 3.0, 2), rng.uniform(-1.0, 1.0)])
        velocity = rng.uniform(-1.5, 1.5, 3) * np.array([1.0, 1.0, 0.3])
        legs = [LegSpec(start, points[0])] + [LegSpec(points[j], points[j + 1]) for j in range(len(points) - 1)]
        gusts = 0.0 if gusts_rms_n is None else float(rng.uniform(*gusts_rms_n))
        runs.append(RunSpec(legs, start, velocity, float(force[k]), float(heading[k]), label=f"path #{k}",
                            gusts_rms_n=gusts))
    return runs


@dataclass(frozen=True)
class PathFitness:
    """What a path follower is judged by; higher is better: - xte_weight * mean XTE - time_weight * (time /
    kinematic min - 1) - miss_penalty * missed legs (a run that did not complete pays time_weight * 1 for its
    time).

    :param xte_weight: fitness points lost per metre of mean cross-track error
    :param time_weight: fitness points lost per unit of (flight time / kinematic minimum - 1)
    :param miss_penalty: fitness points lost per leg not reached
    :param deviation: the error judged: "line" (the paper's leg-line XTE) or "path" (the mean distance to the
        planned path from the first waypoint, supervisor.metrics'; a run that never reached it: its leg-line XTE)
    """

    xte_weight: float = 100.0
    time_weight: float = 20.0
    miss_penalty: float = 50.0
    deviation: str = "line"

    def __post_init__(self) -> None:
        if self.deviation not in XTE_TO:
            raise ValueError(f"PathFitness.deviation={self.deviation!r}: expected one of {', '.join(XTE_TO)}")

    def __call__(self, result: RunResult) -> float:
        over_time = result.time_ratio - 1.0 if result.completed else 1.0
        missed = result.n_legs - result.legs_reached
        error = result.mean_xte_m
        if self.deviation == "path" and math.isfinite(result.path_deviation_mean_m):
            error = result.path_deviation_mean_m
        return -self.xte_weight * error - self.time_weight * over_time - self.miss_penalty * missed
