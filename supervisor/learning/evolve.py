"""Evolution strategies on the deterministic policy, flown on random multi-leg paths (`supervisor evolve`).

PPO (train.py) maximises the return of its *noisy* policy, and here the exploration noise costs more reward
than separates a good path follower from action 0, so the deterministic policy that flies drifts away from
the good one (results notes). OpenAI-ES (Salimans et al. 2017, "Evolution strategies as a scalable alternative
to reinforcement learning") perturbs the actor's weights instead and scores every perturbed copy by flying it
deterministically, as the daemon will. All candidates of an iteration fly the same paths, starts and winds
(common random numbers), so their differences carry no episode-to-episode noise. The fitness is what a path
follower is judged by: the mean cross-track error, the time against the kinematic minimum, the legs missed.

Paths are random, never the evaluation's (supervisor.learning.common.paths): ``legs_per_path`` horizontal
legs of 0.25-1 box at random bearings (turns up to ``max_turn_deg``), a first leg from a random start near the
first waypoint, each path in its own wind drawn from ``wind``, the autopilot trimmed by a hover first, legs
chained without resetting it (fly()).

The output is an ordinary SB3 PPO model file with the actor's weights replaced (the value net is untrained
and unused), so `supervisor export`, `evaluate` and the daemon treat it like any trained policy.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.common.actor import (
    get_actor_weights,
    policy_weights,
    set_actor_weights,
    starting_policy,
    unpack,
)
from supervisor.learning.common.model_file import interrupted_path, model_output, save_with_metadata
from supervisor.learning.common.paths import PathFitness, PathSettings, random_paths
from supervisor.learning.common.settings import run_metadata
from supervisor.learning.fly import RunSpec, fly
from supervisor.policy import ACTION_SIZE, Contract, NumpyPolicy, PolicyMetadata


@dataclass
class EvolveSettings(PathSettings):
    """Everything an ES run depends on (with PathSettings'); stored in the model and in the exported policy.

    :param iterations: ES updates
    :param population: candidates per iteration, in antithetic pairs (theta + sigma*eps, theta - sigma*eps)
    :param sigma: standard deviation of the weight perturbations
    :param learning_rate: Adam step on the weights
    :param weight_decay: L2 pull of the weights towards 0 per step (OpenAI-ES's regulariser)
    :param paths_per_candidate: paths every candidate flies per iteration (the same ones for all)
    :param legs_per_path: legs after the first (start -> first waypoint) leg
    :param xte_weight, time_weight, miss_penalty: the path fitness's weights (PathFitness)
    :param init: "ppo" (PPO's initial actor for this seed and width) or the path of an .npz policy of this
        contract (a v1 one widened for a v2 run: it starts exactly as the v1 policy flies)
    """

    iterations: int = 150
    population: int = 24
    sigma: float = 0.01
    learning_rate: float = 0.005
    weight_decay: float = 0.005
    paths_per_candidate: int = 32
    legs_per_path: int = 4
    xte_weight: float = PathFitness.xte_weight
    time_weight: float = PathFitness.time_weight
    miss_penalty: float = PathFitness.miss_penalty
    init: str = "ppo"

    def __post_init__(self) -> None:
        problems = self._problems()
        for name in ("iterations", "paths_per_candidate", "legs_per_path"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}={getattr(self, name)!r} (expected >= 1)")
        if self.population < 2 or self.population % 2:
            problems.append(f"population={self.population!r} (expected an even number >= 2: antithetic pairs)")
        for name in ("sigma", "learning_rate"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected > 0)")
        for name in ("xte_weight", "time_weight", "miss_penalty"):  # a NaN weight makes every fitness NaN
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected a finite number >= 0)")
        if problems:
            raise ValueError("invalid evolve settings: " + "; ".join(problems))
        self._check_wind_and_contract()

    def paths(self, rng: np.random.Generator, n: int) -> list[RunSpec]:
        """n random paths of this run's kind (common.paths.random_paths), each in its own wind."""
        return random_paths(rng, n, box_m=self.bounding_box_m, wind=self.wind, legs_per_path=self.legs_per_path,
                            max_turn_deg=self.max_turn_deg)

    def fitness(self) -> PathFitness:
        return PathFitness(self.xte_weight, self.time_weight, self.miss_penalty)


class ActorPopulation:
    """K copies of the actor MLP with different weights, each the daemon's own numpy inference (NumpyPolicy):
    fly() gives it the vehicle indices (needs_index), and vehicle i belongs to candidate i // runs_per_candidate."""

    needs_index = True

    def __init__(self, flat_weights: np.ndarray, shapes: list[tuple[int, int]], runs_per_candidate: int,
                 contract: Contract) -> None:
        layers = unpack(np.atleast_2d(flat_weights), shapes)
        metadata = PolicyMetadata(contract=contract)
        self.policies = [NumpyPolicy([w[k] for w, _ in layers], [b[k] for _, b in layers], "tanh", metadata)
                         for k in range(len(layers[0][0]))]
        self.runs_per_candidate = runs_per_candidate

    def __call__(self, observation: np.ndarray, index: np.ndarray) -> np.ndarray:
        candidate = index // self.runs_per_candidate
        out = np.empty((len(index), ACTION_SIZE))
        for k in np.unique(candidate):
            rows = candidate == k
            out[rows] = self.policies[k].act(observation[rows])
        return out


def population_fitness(candidates: np.ndarray, shapes: list[tuple[int, int]], runs: list[RunSpec],
                       settings: EvolveSettings, config: EpisodeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Every candidate flies every run (one batch); returns (mean fitness, mean XTE) per candidate."""
    k = candidates.shape[0]
    population = ActorPopulation(candidates, shapes, len(runs), config.contract)
    results = fly(list(runs) * k, population, config, seed=settings.seed)
    score = settings.fitness()
    fitness = np.array([score(r) for r in results]).reshape(k, len(runs))
    xte = np.array([r.mean_xte_m for r in results]).reshape(k, len(runs))
    return fitness.mean(axis=1), xte.mean(axis=1)


def centred_ranks(fitness: np.ndarray) -> np.ndarray:
    """Each value's rank among all, scaled to [-0.5, 0.5] (ties keep their order): ES's fitness shaping,
    which makes the update blind to the fitness's scale and to outliers."""
    ranks = np.empty(len(fitness))
    ranks[np.argsort(fitness, kind="stable")] = np.arange(len(fitness))
    return ranks / max(len(fitness) - 1, 1) - 0.5


def es_gradient(eps: np.ndarray, fitness_plus: np.ndarray, fitness_minus: np.ndarray, sigma: float) -> np.ndarray:
    """Antithetic ES estimate of the gradient of the expected fitness at theta, from the fitness of
    theta + sigma * eps_i and theta - sigma * eps_i (eps (n, D)), on centred ranks."""
    ranks = centred_ranks(np.concatenate([fitness_plus, fitness_minus]))
    n = len(eps)
    return ((ranks[:n] - ranks[n:])[:, None] * eps).sum(axis=0) / (2 * n * sigma)


@dataclass
class Adam:
    """Adam ascent on a parameter vector (ES's optimiser), with L2 weight decay."""

    learning_rate: float
    weight_decay: float = 0.0
    beta1: float = 0.9
    beta2: float = 0.999
    _m: np.ndarray | None = None
    _v: np.ndarray | None = None
    _t: int = 0

    def ascend(self, theta: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        step = -gradient + self.weight_decay * theta  # Adam minimises
        if self._m is None:
            self._m, self._v = np.zeros_like(theta), np.zeros_like(theta)
        self._t += 1
        self._m = self.beta1 * self._m + (1 - self.beta1) * step
        self._v = self.beta2 * self._v + (1 - self.beta2) * step * step
        m_hat = self._m / (1 - self.beta1 ** self._t)
        v_hat = self._v / (1 - self.beta2 ** self._t)
        return theta - self.learning_rate * m_hat / (np.sqrt(v_hat) + 1e-8)


@dataclass
class EvolveResult:
    model_path: Path
    wall_s: float
    iterations: int
    fitness: list[float]  # F(theta) per iteration, on that iteration's paths
    xte_m: list[float]  # mean XTE of theta per iteration


def evolve(settings: EvolveSettings, output: str | Path, *, command: str = "",
           progress: Callable[[int, float, float], None] | None = None) -> EvolveResult:
    """Run ES and save ``output`` (.zip, an SB3 PPO model holding the evolved actor and the metadata)."""
    import torch

    from supervisor.learning import interrupt
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    torch.set_num_threads(1)
    output = model_output(output)
    config = settings.episode_config()
    env = BatchedWaypointVecEnv(1, config, seed=settings.seed)
    # the same initial actor as PPO's with this seed and width (SB3's orthogonal init, output gain 0.01)
    model = settings.ppo_model(env)
    theta, shapes = get_actor_weights(model)
    if settings.init != "ppo":
        theta = policy_weights(starting_policy(settings.init, config.contract, settings.net_width))
    rng = np.random.default_rng([settings.seed, 1])
    adam = Adam(settings.learning_rate, settings.weight_decay)
    half = settings.population // 2
    history_f, history_x = [], []

    def save(path: Path, **run: Any) -> None:
        set_actor_weights(model, theta)
        save_with_metadata(model, path, run_metadata(settings, env.legs.sim.params, command, algorithm="es",
                                                     train_wall_s=time.perf_counter() - t0, train_timesteps=None,
                                                     fitness_history=history_f, **run))

    t0 = time.perf_counter()
    try:
        for it in range(1, settings.iterations + 1):
            interrupt.check()  # a stop (Ctrl-C, SIGTERM) whose own KeyboardInterrupt was swallowed
            eps = rng.standard_normal((half, theta.size))
            candidates = np.concatenate([theta + settings.sigma * eps, theta - settings.sigma * eps, theta[None]])
            runs = settings.paths(np.random.default_rng([settings.seed, 2, it]), settings.paths_per_candidate)
            fitness, xte = population_fitness(candidates, shapes, runs, settings, config)
            theta = adam.ascend(theta, es_gradient(eps, fitness[:half], fitness[half:-1], settings.sigma))
            history_f.append(float(fitness[-1]))
            history_x.append(float(xte[-1]))
            if progress:
                progress(it, float(fitness[-1]), float(xte[-1]))
    except KeyboardInterrupt:
        # Ctrl-C: keep the weights of the last whole iteration, beside (never over) the requested output
        partial = interrupted_path(output)
        save(partial, interrupted=True, iterations_done=len(history_f))
        raise KeyboardInterrupt(f"after {len(history_f)} iterations; the partial model is {partial}") from None
    wall = time.perf_counter() - t0
    save(output)
    return EvolveResult(output, wall, settings.iterations, history_f, history_x)
