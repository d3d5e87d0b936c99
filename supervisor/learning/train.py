"""PPO training of a supervisory policy on the batched environment (the paper's training phase).

Defaults are the paper's best 5 N @ 90 deg run (Table 3): batch 128, learning rate 0.003, 3 epochs,
a rollout of ~826 RL steps per update, scaling factor 0.12, steps_u 31; policy and value nets 2 x 128 tanh.
The rollout size is the total over the batch of N parallel legs (n_steps per env = round(826 / N)), so
one PPO update sees the same amount of experience whatever N is.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.common.model_file import build_ppo, interrupted_path, model_output, save_with_metadata
from supervisor.learning.common.settings import RunSettings, run_metadata
from supervisor.learning.reward import RewardConfig
from supervisor.learning.wind import WindSpec


@dataclass
class TrainSettings(RunSettings):
    """Everything a training run depends on (with RunSettings'); stored in the model and in the exported policy.

    :param gusts_rms_n: rms gust force (N), 0 = none
    :param timesteps: total RL steps (over all parallel legs)
    :param n_envs: legs flown in parallel on one batched simulator
    :param rollout_steps: RL steps per PPO update, over all envs (paper: ~826)
    :param batch_size: PPO minibatch (paper: 128)
    :param learning_rate: Adam step (paper: 0.003)
    :param n_epochs: PPO epochs per update (paper: 3)
    :param gamma: discount (SB3 default 0.99)
    :param gae_lambda: GAE lambda (SB3 default 0.95)
    :param ent_coef: entropy bonus (SB3 default 0)
    :param log_std_init: initial log std of the Gaussian policy (SB3 default 0)
    :param start_speed_mps: initial velocity of an episode uniform in +-this per axis (paper: 1.5)
    :param keep_autopilot_state: episodes start with the autopilot's integrators as the last episode left
        them (trimmed for the wind) instead of zeroed (the paper); see EpisodeConfig
    :param start: episode start distribution, "box" (the paper), "corner", "mixed" or "chain"; see EpisodeConfig
    :param cross_weight: factor on the reward's cross-track term (1: the paper's)
    :param xte_weight: weight of the cross-track offset penalty (0: off, the paper's); see RewardConfig
    """

    gusts_rms_n: float = 0.0
    timesteps: int = 200_000
    n_envs: int = 16
    rollout_steps: int = 826
    batch_size: int = 128
    learning_rate: float = 0.003
    n_epochs: int = 3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    log_std_init: float = 0.0
    start_speed_mps: float = 1.5
    keep_autopilot_state: bool = False
    start: str = "box"
    cross_weight: float = 1.0
    xte_weight: float = 0.0

    def __post_init__(self) -> None:
        problems = self._problems()
        for name in ("timesteps", "n_envs", "rollout_steps", "batch_size", "n_epochs"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}={getattr(self, name)!r} (expected >= 1)")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            problems.append(f"learning_rate={self.learning_rate!r} (expected > 0)")
        if not 0 < self.gamma <= 1:
            problems.append(f"gamma={self.gamma!r} (expected in (0, 1])")
        if int(self.batch_size) == 1:  # SB3 normalises advantages over a minibatch: one sample has no spread
            problems.append("batch_size=1 (expected >= 2)")
        if not (math.isfinite(self.ent_coef) and self.ent_coef >= 0):
            problems.append(f"ent_coef={self.ent_coef!r} (expected a finite number >= 0)")
        if not (math.isfinite(self.log_std_init) and -20 <= self.log_std_init <= 5):
            problems.append(f"log_std_init={self.log_std_init!r} (expected -20..5: a std from 2e-9 to 148)")
        for name in ("cross_weight", "xte_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected a finite number >= 0)")
        if problems:
            raise ValueError("invalid training settings: " + "; ".join(problems))
        self.wind_spec()  # raises on a bad spec

    @property
    def n_steps_per_env(self) -> int:
        return max(2, round(self.rollout_steps / self.n_envs))

    def wind_spec(self) -> WindSpec:
        return WindSpec.parse(self.wind, self.gusts_rms_n)

    def episode_config(self) -> EpisodeConfig:
        reward = RewardConfig(bounding_box_m=self.bounding_box_m, cross_weight=self.cross_weight,
                              xte_weight=self.xte_weight)
        return EpisodeConfig(contract=self.contract(), reward=reward,
                             wind=self.wind_spec(), params=dict(self.params), airframe=self.airframe,
                             start_speed_mps=self.start_speed_mps, keep_autopilot_state=self.keep_autopilot_state,
                             start=self.start)


def build_model(settings: TrainSettings, env: Any, tensorboard_log: str | None = None, verbose: int = 0) -> Any:
    """A fresh SB3 PPO with the paper's architecture on ``env``, trained by ``settings``."""
    return build_ppo(env, net_width=settings.net_width, seed=settings.seed, log_std_init=settings.log_std_init,
                     tensorboard_log=tensorboard_log, verbose=verbose, learning_rate=settings.learning_rate,
                     n_steps=settings.n_steps_per_env, batch_size=settings.batch_size, n_epochs=settings.n_epochs,
                     gamma=settings.gamma, gae_lambda=settings.gae_lambda, ent_coef=settings.ent_coef)


@dataclass
class TrainResult:
    model_path: Path
    wall_s: float
    timesteps: int
    episodes: int
    mean_return_last: float  # mean episode return over the last 100 training episodes
    success_last: float  # fraction reached over the last 100 training episodes


def train(settings: TrainSettings, output: str | Path, *, command: str = "", progress_bar: bool = False,
          tensorboard_log: str | None = None, checkpoint_every: int = 0, verbose: int = 0) -> TrainResult:
    """Train and save ``output`` (.zip). Checkpoints (every ``checkpoint_every`` RL steps, 0 = none) go to
    ``<output stem>_checkpoints/``."""
    import torch

    from supervisor.learning.sb3compat import hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    torch.set_num_threads(1)  # small MLP: threads cost more than they give on a shared 2-core machine
    output = model_output(output)
    env = BatchedWaypointVecEnv(settings.n_envs, settings.episode_config(), seed=settings.seed)
    model = build_model(settings, env, tensorboard_log=tensorboard_log, verbose=verbose)
    t0 = time.perf_counter()

    class Checkpoint(CheckpointCallback):
        """SB3's checkpoints, each with the training metadata as of its step inside, so that `supervisor export`
        takes a checkpoint as it takes the final model; written whole or not at all, as the model is (SB3
        writes in place: a Ctrl-C, SIGTERM or full disk during the save left a truncated .zip)."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                meta = run_metadata(settings, env.legs.sim.params, command, train_wall_s=time.perf_counter() - t0,
                                    train_timesteps=int(self.model.num_timesteps), checkpoint=True)
                save_with_metadata(self.model, Path(self._checkpoint_path(extension="zip")), meta)
            return True

    callbacks = [stop_callback()]
    if checkpoint_every > 0:
        callbacks.append(Checkpoint(max(1, checkpoint_every // settings.n_envs),
                                    str(output.with_name(output.stem + "_checkpoints")), output.stem))
    try:
        model.learn(settings.timesteps, callback=CallbackList(callbacks), progress_bar=progress_bar)
    except KeyboardInterrupt:
        # Ctrl-C: keep what was learnt, beside (never over) the requested output
        partial = interrupted_path(output)
        save_with_metadata(model, partial, run_metadata(settings, env.legs.sim.params, command,
                                                        train_wall_s=time.perf_counter() - t0,
                                                        train_timesteps=int(model.num_timesteps), interrupted=True))
        raise KeyboardInterrupt(f"after {model.num_timesteps} RL steps; the partial model is {partial}") from None
    except ValueError:
        # a diverged policy: torch refuses its NaN action mean with a multi-line tensor dump that names no cause
        if weights_finite(model):
            raise
        kept = (f"; the checkpoints up to then are in {output.stem}_checkpoints/" if checkpoint_every > 0 else "")
        raise ValueError(f"training diverged after {model.num_timesteps} RL steps: the policy's weights are no "
                         f"longer finite (try a lower --learning-rate than {settings.learning_rate:g}){kept}; "
                         "nothing saved") from None
    wall = time.perf_counter() - t0
    save_with_metadata(model, output, run_metadata(settings, env.legs.sim.params, command, train_wall_s=wall,
                                                   train_timesteps=int(model.num_timesteps)))
    returns = [ep["r"] for ep in model.ep_info_buffer] if model.ep_info_buffer else [math.nan]
    successes = list(model.ep_success_buffer) if model.ep_success_buffer else [math.nan]
    return TrainResult(output, wall, int(model.num_timesteps), env.episodes_done, float(np.mean(returns)),
                       float(np.mean(successes)))


def stop_callback() -> Any:
    """An SB3 callback that ends learn() with KeyboardInterrupt once a stop (Ctrl-C, SIGTERM) has arrived
    (supervisor.learning.interrupt): the signal's own exception may have been swallowed where it landed."""
    from stable_baselines3.common.callbacks import BaseCallback

    from supervisor.learning import interrupt

    class StopOnSignal(BaseCallback):
        def _on_step(self) -> bool:
            interrupt.check()
            return True

    return StopOnSignal()


def weights_finite(model: Any) -> bool:
    """Every weight of the SB3 model's policy is finite (a diverged run's are NaN)."""
    import torch

    return all(bool(torch.isfinite(p).all()) for p in model.policy.parameters())


def settings_from_metadata(meta: dict[str, Any]) -> TrainSettings:
    return TrainSettings(**meta["settings"])


def dump_settings(settings: TrainSettings) -> str:
    return json.dumps(asdict(settings), sort_keys=True)
