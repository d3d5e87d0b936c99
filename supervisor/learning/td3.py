"""TD3 on the deterministic actor, flown on chained random legs with a path-following reward (`supervisor td3`).

Why not PPO: PPO maximises the return of its *noisy* policy, and here the exploration noise costs more reward
than separates a good path follower from action 0 (results notes). TD3 (Fujimoto et al. 2018, SB3's
implementation) trains a deterministic actor through a learned critic instead, from a replay buffer.

What makes it work here (the notes' runs A-H):
- an asymmetric critic: the actor sees the contract's observations (12, or v2's 26; it is exported and flown by
  the daemon),
  the critic also sees what decides the penalised error but the observation lacks — the leg's line, the wind,
  the autopilot's internal state, the chain's progress (``CRITIC_EXTRA`` values; Pinto et al. 2017). A critic
  that sees only the 12 values wrecks the actor within a few thousand updates;
- a short horizon (gamma 0.9), a slow actor (learning rate 1e-5, updated every 4th critic step) started from
  a good one (the shipped `evolved`), and a critic warm-up with the actor frozen;
- not the paper's reward, whose unsigned advance term a deterministic optimiser exploits (it pays to wander
  along the line): per RL step ``-k * (xte + time_cost) * dt`` (xte the distance from the leg's line at the
  step's end, dt the seconds flown) and ``-fail_penalty`` on tipping, leaving the box or timing out. It is the
  per-second form of `evolve`'s path fitness; ``time_cost`` (metres of cross-track error one second is worth)
  sets where on the time / error trade-off the optimum lies.

Episodes are ``chain_legs`` legs of a random flat path (5-12 m, turns up to ``max_turn_deg``) in one wind per
episode, the autopilot kept between legs and episodes, as on a mission. ``task="flight"`` (issue 19's flight
task, `--task flight`) makes them harder and varied: legs of 2 m to a whole box (bounded by a corridor around the
leg, as flights are, not the box around its target), turns up to 180 deg, winds 0-20 N from any heading (FLIGHT_*)
with gusts (the simulator's turbulence, 0-3 N rms per episode, the evaluation's random paths' range) and one wind
change at a random time of the episode, on a vehicle redrawn every ``randomise_every`` transitions (vec_env's
DomainRandomisation: mass +-20 %, motor lag x0.75-2, PSC_POSXY_P and PSC_VELXY_P +-20 %); validated on such
paths in such winds (nominal vehicle). Every ``validate_every`` steps the
actor flies fixed random validation paths (never the evaluation's) deterministically; the run's output is the
final actor or, with ``select="best"``, the validated one with the best path fitness.

The output is an ordinary SB3 PPO model file holding the actor's weights (as `evolve` writes), so
`supervisor export`, `evaluate` and the daemon treat it like any trained policy. The actor is exactly the
contract's MLP: tanh hidden layers, a linear output clipped to [-1, 1] (Hardtanh, as NumpyPolicy clips).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.common.actor import (
    actor_mlp,
    load_actor,
    mlp_linears,
    mlp_policy,
    policy_weights,
    set_actor_weights,
    starting_policy,
)
from supervisor.learning.common.model_file import interrupted_path, model_output, save_with_metadata
from supervisor.learning.common.paths import PathFitness, PathSettings, random_paths
from supervisor.learning.common.settings import run_metadata
from supervisor.learning.fly import RunSpec, fly
from supervisor.learning.reward import XTE_TO, Outcome, RewardConfig
from supervisor.learning.vec_env import BatchedWaypointVecEnv, DomainRandomisation, VehicleGroups
from supervisor.policy import Contract, NumpyPolicy, PolicyMetadata

SHIPPED_EVOLVED = Path(__file__).resolve().parents[1] / "policies" / "evolved.npz"
CRITIC_EXTRA = 30  # values the critic sees beyond the contract's observations (PathRewardVecEnv.critic_state)
CRITIC_VEHICLE = 4  # task "flight": and the randomised vehicle's factors (mass, motor lag, the two gains) - 1
# the validation paths: fixed, never the evaluation's; `evolve`'s kind of path (5 legs of 0.25-1 box, turns up
# to 150 deg) in 0-7 N from any heading, judged by its default path fitness
VALIDATION_SEED = (777, 3)
VALIDATION_WIND = "0-7@0-360"
VALIDATION_LEGS = 4  # after the first (start -> first waypoint) leg
VALIDATION_MAX_TURN_DEG = 150.0
VALIDATION_FITNESS = PathFitness()
WIND_CURRICULUM_START = 0.3  # TD3Settings.wind_curriculum: the share of each drawn wind force flown at first
TASKS = ("legs", "flight")  # TD3Settings.task
# the flight task (issue 19): its winds, turns, legs, gusts and wind change; the validation flies such paths
FLIGHT_WIND = "0-20@0-360"
FLIGHT_MAX_TURN_DEG = 180.0
FLIGHT_MIN_LEG_M = 2.0  # .. a whole box
FLIGHT_GUSTS_RMS_N = (0.0, 3.0)
FLIGHT_WIND_CHANGE_S = (5.0, 40.0)  # seconds into the episode (an episode of 10 legs flies ~40-60 s)


@dataclass
class TD3Settings(PathSettings):
    """Everything a TD3 run depends on (with PathSettings'); stored in the model and in the exported policy.

    :param timesteps: environment transitions in total (n_envs per vector step)
    :param init: "evolved" (the shipped evolved.npz), "zero" (an actor whose output starts near 0 = PID-only),
        or the path of an .npz policy with this contract
    :param n_envs: legs flown in parallel on one batched simulator
    :param chain_legs: legs per episode (a random flat path)
    :param gamma: discount per RL step (0.9: a horizon of ~10 steps, ~3 s)
    :param actor_learning_rate: Adam step of the actor
    :param critic_learning_rate: Adam step of the twin critics
    :param actor_warmup: gradient steps with the actor frozen while the critic learns the initial actor's value
    :param policy_delay: critic updates per actor update (TD3's delayed policy update)
    :param gradient_steps: gradient steps per vector step (n_envs transitions)
    :param batch_size: replay minibatch
    :param buffer_size: replay buffer transitions
    :param tau: soft update of the target networks
    :param action_noise: std of the Gaussian exploration noise on the action (in [-1, 1] units)
    :param target_noise: TD3's target policy smoothing noise std
    :param target_noise_clip: its clip
    :param critic_width: hidden widths of each critic (ReLU)
    :param xte_weight: reward points per metre of cross-track error per second flown (k)
    :param time_cost: metres of cross-track error one second of flight is worth in the reward
    :param fail_penalty: reward points lost on tipping, leaving the box or timing out
    :param validate_every: environment transitions between validations (and checkpoints)
    :param validation_paths: random 5-leg paths of each validation
    :param select: "final" (the actor when training ends) or "best" (the best validated actor)
    :param anchor_weight: 0 (off), or the weight of a penalty on the actor's distance from its initial actor, in
        units of the critics' mean |Q| per mean squared action difference (TD3+BC's form, Fujimoto & Gu 2021:
        0.4 is its alpha 2.5): fine-tuning a good actor without first drifting away from it on critic errors
    :param task: "legs" (5-12 m legs, one wind per episode, the nominal vehicle) or "flight" (module docstring)
    :param randomise_every: task "flight": transitions of a group between two of its vehicles
        (DomainRandomisation.every)
    :param vehicle_groups: task "flight": the envs split into this many batches (VehicleGroups), each flying its
        own randomised vehicle
    :param max_grade: task "flight": legs climb or descend by a grade (rise over run) uniform in +-this, in training
        and validation (EpisodeConfig.max_grade); 0: flat, as every path was before
    :param xte_to: the reward's and the validation's error: "line" (the distance to the leg's line, the paper's
        XTE) or "path" (the distance to the planned path, the product's metric: the capture transient after a
        turn, on the path, costs nothing; RewardConfig.xte_to, PathFitness.deviation)
    :param wind_curriculum: 0 (off), or the fraction of the run over which every drawn mean wind force is scaled up
        from WIND_CURRICULUM_START of itself to all of it (a curriculum over wind strength); validation flies the
        full winds throughout
    """

    timesteps: int = 150_000
    init: str = "evolved"
    n_envs: int = 32
    chain_legs: int = 10
    gamma: float = 0.9
    actor_learning_rate: float = 1e-5
    critic_learning_rate: float = 3e-4
    actor_warmup: int = 15_000
    policy_delay: int = 4
    gradient_steps: int = 16
    batch_size: int = 512
    buffer_size: int = 500_000
    tau: float = 0.005
    action_noise: float = 0.1
    target_noise: float = 0.05
    target_noise_clip: float = 0.1
    critic_width: tuple[int, ...] = (256, 256)
    xte_weight: float = 10.0
    time_cost: float = 0.2
    fail_penalty: float = 100.0
    validate_every: int = 25_000
    validation_paths: int = 48
    select: str = "final"
    anchor_weight: float = 0.0
    task: str = "legs"
    max_grade: float = 0.0
    randomise_every: int = 4096
    vehicle_groups: int = 4
    xte_to: str = "line"
    wind_curriculum: float = 0.0

    def __post_init__(self) -> None:
        problems = self._problems()
        for name in ("timesteps", "n_envs", "chain_legs", "policy_delay", "gradient_steps", "batch_size",
                     "buffer_size", "validate_every", "validation_paths", "randomise_every",
                     "vehicle_groups"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}={getattr(self, name)!r} (expected >= 1)")
        if self.actor_warmup < 0:
            problems.append(f"actor_warmup={self.actor_warmup!r} (expected >= 0)")
        if not 0 < self.gamma < 1:
            problems.append(f"gamma={self.gamma!r} (expected 0 < gamma < 1)")
        if not 0 < self.tau <= 1:
            problems.append(f"tau={self.tau!r} (expected 0 < tau <= 1)")
        for name in ("actor_learning_rate", "critic_learning_rate"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected > 0)")
        for name in ("action_noise", "target_noise", "target_noise_clip", "xte_weight", "fail_penalty",
                     "anchor_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected a finite number >= 0)")
        if not math.isfinite(self.time_cost):  # may be negative: then slower flight pays while the error is low
            problems.append(f"time_cost={self.time_cost!r} (expected a finite number)")
        if not self.critic_width or any(int(w) < 1 for w in self.critic_width):
            problems.append(f"critic_width={self.critic_width!r} (expected widths >= 1)")
        if self.select not in ("final", "best"):
            problems.append(f"select={self.select!r} (expected 'final' or 'best')")
        if self.task == "flight" and self.vehicle_groups > self.n_envs:
            problems.append(f"vehicle_groups={self.vehicle_groups!r} (expected <= n_envs={self.n_envs})")
        if not (math.isfinite(self.max_grade) and 0 <= self.max_grade <= 1):
            problems.append(f"max_grade={self.max_grade!r} (expected 0..1, rise over run)")
        elif self.max_grade > 0 and self.task != "flight":
            problems.append(f"max_grade={self.max_grade!r}: sloped legs are the flight task's (task flight)")
        if self.task not in TASKS:
            problems.append(f"task={self.task!r} (expected one of {', '.join(TASKS)})")
        elif self.task == "flight" and self.bounding_box_m < FLIGHT_MIN_LEG_M:
            problems.append(f"task flight: a {self.bounding_box_m} m box is shorter than the {FLIGHT_MIN_LEG_M} m "
                            "shortest leg")
        if self.xte_to not in XTE_TO:
            problems.append(f"xte_to={self.xte_to!r} (expected one of {', '.join(XTE_TO)})")
        if not (math.isfinite(self.wind_curriculum) and 0 <= self.wind_curriculum <= 1):
            problems.append(f"wind_curriculum={self.wind_curriculum!r} (expected 0..1, a fraction of the run)")
        if problems:
            raise ValueError("invalid td3 settings: " + "; ".join(problems))
        self.critic_width = tuple(int(w) for w in self.critic_width)
        self._check_wind_and_contract()

    def episode_config(self) -> EpisodeConfig:
        """Training episodes: chained legs, the autopilot kept; the reward's xte term is read per second."""
        flight = {} if self.task != "flight" else dict(
            leg_length_m=(FLIGHT_MIN_LEG_M, self.bounding_box_m), gusts_rms_n_range=FLIGHT_GUSTS_RMS_N,
            wind_change_s=FLIGHT_WIND_CHANGE_S, max_grade=self.max_grade)
        return EpisodeConfig(contract=self.contract(),
                             reward=RewardConfig(bounding_box_m=self.bounding_box_m, xte_weight=1.0,
                                                 xte_to=self.xte_to),
                             wind=self.wind_spec(), params=dict(self.params), airframe=self.airframe,
                             keep_autopilot_state=True,
                             start="chain", max_turn_deg=self.max_turn_deg, chain_legs=self.chain_legs, **flight)

    def randomisation(self) -> DomainRandomisation | None:
        """The flight task's vehicle and gain randomisation (None for the legs task)."""
        return DomainRandomisation(every=self.randomise_every) if self.task == "flight" else None

    def validation_runs(self) -> list[RunSpec]:
        """The fixed validation paths of this box (VALIDATION_*; the flight task's: FLIGHT_* legs, turns, winds
        and gusts)."""
        rng = np.random.default_rng(VALIDATION_SEED)
        if self.task == "flight":
            return random_paths(rng, self.validation_paths, box_m=self.bounding_box_m, wind=FLIGHT_WIND,
                                legs_per_path=VALIDATION_LEGS, max_turn_deg=FLIGHT_MAX_TURN_DEG,
                                leg_length_m=(FLIGHT_MIN_LEG_M, self.bounding_box_m),
                                gusts_rms_n=FLIGHT_GUSTS_RMS_N, max_grade=self.max_grade)
        return random_paths(rng, self.validation_paths, box_m=self.bounding_box_m,
                            wind=VALIDATION_WIND, legs_per_path=VALIDATION_LEGS,
                            max_turn_deg=VALIDATION_MAX_TURN_DEG)


class PathRewardVecEnv(BatchedWaypointVecEnv):
    """The batched training legs with the path-following reward (module docstring); observations are the
    contract's values (12 for v1, 26 for v2) followed by CRITIC_EXTRA values only the critic uses (and, task
    "flight", CRITIC_VEHICLE more)."""

    def __init__(self, n_envs: int, settings: TD3Settings, seed: int) -> None:
        import gymnasium as gym

        super().__init__(n_envs, settings.episode_config(), seed, randomisation=settings.randomisation())
        # the flight task's legs are up to a box long: bound the corridor around the leg, not the box at its end
        self.legs.corridor_bounds = settings.task == "flight"
        self.xte_weight, self.time_cost, self.fail_penalty = (settings.xte_weight, settings.time_cost,
                                                              settings.fail_penalty)
        # the wind curriculum, counted in this env's own transitions (its share of the run's)
        self._curriculum_transitions = settings.wind_curriculum * settings.timesteps * n_envs / settings.n_envs
        self._transitions = 0
        if self._curriculum_transitions > 0:  # the first episodes' winds, drawn at reset
            self.legs.wind_scale = WIND_CURRICULUM_START
        n_obs = settings.contract().observation_size
        extra = CRITIC_EXTRA + (CRITIC_VEHICLE if self.randomisation is not None else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs + extra,), np.float32)

    def step_wait(self) -> Any:
        if self._curriculum_transitions > 0:  # the winds drawn in this step (new episodes, wind changes)
            done = min(1.0, self._transitions / self._curriculum_transitions)
            self.legs.wind_scale = WIND_CURRICULUM_START + (1.0 - WIND_CURRICULUM_START) * done
        self._transitions += self.num_envs
        return super().step_wait()

    def _reward(self, result: Any) -> np.ndarray:
        # result.terms.xte = -xte_end * dt (RewardConfig.xte_weight 1), result.terms.time = -dt
        reward = self.xte_weight * (result.terms.xte + self.time_cost * result.terms.time)
        failed = np.isin(result.outcome, (Outcome.TIPPED, Outcome.OUT_OF_BOUNDS, Outcome.TIMEOUT))
        return reward - self.fail_penalty * failed

    def _timeout_is_truncation(self) -> bool:
        return False  # a timeout is a missed leg here, penalised, not an episode cut short

    def _with_extra(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self.critic_state()], axis=1)

    def critic_state(self) -> np.ndarray:
        """(n, CRITIC_EXTRA): the leg's line (offset across and along it, its length and direction), the wind
        force, the autopilot's internal state, the legs left in the episode and the leg's time, roughly scaled
        to unit size."""
        legs, sim = self.legs, self.legs.sim
        pos = sim.position_ned_m
        rel = pos - legs.start_ned_m
        along = np.sum(rel * legs.u_hat, axis=1, keepdims=True)
        cross = rel - along * legs.u_hat
        length = np.linalg.norm(legs.target_ned_m - legs.start_ned_m, axis=1, keepdims=True)
        ctrl = sim.position_controller_state  # C_POS_T-relative layout: see BatchSim.position_controller_state
        parts = [np.clip(cross / 2.0, -3, 3), along / 20.0, length / 20.0, legs.u_hat, sim.wind_force_ned_n / 7.0,
                 np.clip((ctrl[:, 0:3] - pos) / 5.0, -3, 3), ctrl[:, 3:6] / 3.0, ctrl[:, 6:9] / 3.0,
                 ctrl[:, 9:12] / 3.0, ctrl[:, 12:15] / 3.0, ctrl[:, 15:17], (legs.chain_left / 10.0)[:, None],
                 (legs.elapsed_s / 20.0)[:, None]]
        if self.randomisation is not None:  # the vehicle flying now: what decides its error beside the wind
            factors = np.array(list(self.draws[-1].values()), float) - 1.0
            assert factors.shape == (CRITIC_VEHICLE,)
            parts.append(np.broadcast_to(factors, (self.num_envs, CRITIC_VEHICLE)))
        return np.nan_to_num(np.concatenate(parts, axis=1)).astype(np.float32)


def actor_policy(model: Any, contract: Contract, extra: dict[str, Any] | None = None) -> NumpyPolicy:
    """The TD3 actor as the numpy policy the daemon flies (float64 copies of its weights)."""
    return mlp_policy(model.actor.mu, PolicyMetadata(contract=contract, extra=extra or {}))


def _initial_actor(settings: TD3Settings) -> NumpyPolicy | None:
    """The policy the actor starts from (None = "zero"), checked against the run's contract and width; a v1
    policy starting a v2 run is widened (`widened`: zero weights on the new inputs, so it acts as before)."""
    if settings.init == "zero":
        return None
    path = SHIPPED_EVOLVED if settings.init == "evolved" else Path(settings.init)
    return starting_policy(path, settings.contract(), settings.net_width)


def training_env(settings: TD3Settings) -> PathRewardVecEnv | VehicleGroups:
    """The run's envs: one batch (task "legs"), or ``vehicle_groups`` batches of randomised vehicles ("flight")."""
    if settings.task != "flight":
        return PathRewardVecEnv(settings.n_envs, settings, settings.seed)
    sizes = [len(a) for a in np.array_split(np.arange(settings.n_envs), settings.vehicle_groups)]
    return VehicleGroups([PathRewardVecEnv(n, settings, settings.seed + 100_003 * k) for k, n in enumerate(sizes)])


def build_td3(settings: TD3Settings, env: PathRewardVecEnv | VehicleGroups) -> Any:
    """SB3's TD3 with the contract's actor (seeing the contract's observations) and a critic seeing them all."""
    import torch

    from supervisor.learning.sb3compat import folderless_logger, hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    n_obs = settings.contract().observation_size

    class FirstObservations(torch.nn.Module):
        """The actor's features: the contract's observations, not the critic's extra state."""

        def forward(self, obs: Any) -> Any:
            return obs[:, :n_obs]

    class WarmTD3(TD3):
        """TD3 whose actor learning rate is 0 for the first ``actor_warmup`` gradient steps (the critic learns the
        initial actor's value first) and ``actor_learning_rate`` afterwards; the critic keeps its own."""

        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)
            lr = 0.0 if self._n_updates < settings.actor_warmup else settings.actor_learning_rate
            for group in self.actor.optimizer.param_groups:
                group["lr"] = lr

    noise = (NormalActionNoise(np.zeros(3), settings.action_noise * np.ones(3)) if settings.action_noise > 0
             else None)
    model = WarmTD3(
        "MlpPolicy", env, learning_rate=settings.critic_learning_rate, buffer_size=settings.buffer_size,
        learning_starts=settings.n_envs, batch_size=settings.batch_size, tau=settings.tau, gamma=settings.gamma,
        train_freq=(1, "step"), gradient_steps=settings.gradient_steps, policy_delay=settings.policy_delay,
        action_noise=noise, target_policy_noise=settings.target_noise, target_noise_clip=settings.target_noise_clip,
        policy_kwargs=dict(net_arch=dict(pi=[settings.net_width] * 2, qf=list(settings.critic_width)),
                           activation_fn=torch.nn.ReLU),
        seed=settings.seed, device="cpu", verbose=0)
    folderless_logger(model, 0)
    # replace SB3's ReLU actor by the contract's MLP (the order of these draws is part of the seed's result)
    torch.manual_seed(settings.seed)
    model.actor.mu = actor_mlp(settings.net_width, n_obs)
    start = _initial_actor(settings)
    if start is None:
        with torch.no_grad():
            last = mlp_linears(model.actor.mu)[-1]
            last.weight.mul_(0.01)  # a small output layer, as SB3's PPO initialises it: action ~ 0
            last.bias.zero_()
    else:
        load_actor(model.actor.mu, start)
    model.actor.features_extractor = FirstObservations()
    model.actor_target.features_extractor = FirstObservations()
    model.actor_target.mu = actor_mlp(settings.net_width, n_obs)
    model.actor_target.load_state_dict(model.actor.state_dict())
    model.actor.optimizer = torch.optim.Adam(model.actor.parameters(), lr=settings.actor_learning_rate)
    model.actor_batch_norm_stats, model.actor_batch_norm_stats_target = [], []
    if settings.anchor_weight > 0:
        _anchor_actor(model, settings.anchor_weight, n_obs)
    return model


def _anchor_actor(model: Any, weight: float, n_obs: int) -> None:
    """TD3's actor loss is -Q1(s, actor(s)) through ``critic.q1_forward``, which nothing else calls: wrap it so
    that it also charges ``weight`` * mean |Q1| * mean over the action of (a - a0(s))^2, a0 a frozen copy of the
    initial actor (TD3+BC's regulariser with that actor in place of the data's actions)."""
    import copy

    import torch

    anchor = copy.deepcopy(model.actor.mu).requires_grad_(False)
    q1 = model.critic.q1_forward

    def anchored_q1(obs: Any, actions: Any) -> Any:
        q = q1(obs, actions)
        with torch.no_grad():
            a0 = anchor(obs[:, :n_obs])
        gap = torch.mean((actions - a0) ** 2, dim=1, keepdim=True)
        return q - weight * q.abs().mean().detach() * gap

    model.critic.q1_forward = anchored_q1


@dataclass
class TD3Result:
    model_path: Path
    wall_s: float
    timesteps: int
    validation: list[dict[str, float]]  # one row per validation: t, fitness, xte_m, time_ratio, completed
    selected_timesteps: int  # the validation row whose actor was written


def td3(settings: TD3Settings, output: str | Path, *, command: str = "", checkpoint_dir: str | Path | None = None,
        progress: Callable[[dict[str, float]], None] | None = None) -> TD3Result:
    """Train and save ``output`` (.zip, an SB3 PPO model holding the TD3 actor and the metadata)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from supervisor.learning import interrupt

    torch.set_num_threads(1)
    output = model_output(output)
    if checkpoint_dir is not None:
        checkpoint_dir = Path(checkpoint_dir)
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
    contract = settings.contract()
    env = training_env(settings)
    model = build_td3(settings, env)
    validation_runs = settings.validation_runs()
    validation_config = EpisodeConfig(contract=contract, params=dict(settings.params), airframe=settings.airframe)
    rows: list[dict[str, float]] = []
    actors: list[NumpyPolicy] = []  # the actor of each row

    def validate(timesteps: int) -> None:
        policy = actor_policy(model, contract)
        results = fly(validation_runs, policy.act, validation_config, seed=0)
        fitness = replace(VALIDATION_FITNESS, deviation=settings.xte_to)
        row = {"t": timesteps, "fitness": float(np.mean([fitness(r) for r in results])),
               "xte_m": float(np.mean([r.mean_xte_m for r in results])),
               "path_m": float(np.nanmean([r.path_deviation_mean_m for r in results])),
               "time_ratio": float(np.mean([r.time_ratio for r in results])),
               "completed": float(np.mean([r.completed for r in results])),
               "wall_s": time.perf_counter() - t0}
        rows.append(row)
        actors.append(policy)
        if checkpoint_dir is not None:
            policy.save(checkpoint_dir / f"actor_{len(rows):03d}_{timesteps:09d}.npz")
        if progress:
            progress(row)

    class Validation(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = 0

        def _on_step(self) -> bool:
            interrupt.check()  # a stop (Ctrl-C, SIGTERM) whose own KeyboardInterrupt was swallowed
            if self.num_timesteps >= self.next:
                validate(int(self.num_timesteps))
                self.next += settings.validate_every
            return True

    t0 = time.perf_counter()
    try:
        model.learn(settings.timesteps, callback=Validation())
    except KeyboardInterrupt:
        # Ctrl-C: keep the actor as it is now, beside (never over) the requested output
        partial = interrupted_path(output)
        _save_actor(partial, actor_policy(model, contract), settings, env, command, {
            "train_wall_s": time.perf_counter() - t0, "train_timesteps": int(model.num_timesteps),
            "selected_timesteps": int(model.num_timesteps), "validation": rows, "interrupted": True})
        raise KeyboardInterrupt(f"after {model.num_timesteps} steps; the partial model is {partial}") from None
    validate(int(model.num_timesteps))  # the final actor: SB3 trains once more after the last step's callback
    wall = time.perf_counter() - t0
    if settings.select == "best":  # the latest of the best: later actors have seen more
        index = max(range(len(rows)), key=lambda i: (rows[i]["fitness"], i))
    else:
        index = len(rows) - 1
    chosen = rows[index]
    _save_actor(output, actors[index], settings, env, command, {
        "train_wall_s": wall, "train_timesteps": int(model.num_timesteps), "selected_timesteps": int(chosen["t"]),
        "validation": rows})
    return TD3Result(output, wall, int(model.num_timesteps), rows, int(chosen["t"]))


def _save_actor(output: Path, policy: NumpyPolicy, settings: TD3Settings, env: PathRewardVecEnv | VehicleGroups,
                command: str, run: dict[str, Any]) -> None:
    """Write ``policy``'s weights as an SB3 PPO file (its value net unused), the format `supervisor export`
    reads, with the run's metadata."""
    ppo = settings.ppo_model(BatchedWaypointVecEnv(1, settings.episode_config()))
    set_actor_weights(ppo, policy_weights(policy))
    vehicles = {"vehicles": env.draws} if env.randomisation is not None else {}  # the drawn vehicles, in order
    save_with_metadata(ppo, output, run_metadata(settings, env.base_params, command, algorithm="td3", **run,
                                                 **vehicles))
