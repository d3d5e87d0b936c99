"""An SB3 VecEnv whose N environments are N vehicles of ONE BatchSim, stepped as one numpy batch.

No subprocesses, no per-env Python loop over physics: one ``LegBatch.rl_step`` advances all N legs. Ended
legs are re-spawned at once (SB3's auto-reset), their last observation in ``infos[i]["terminal_observation"]``
and ``TimeLimit.truncated`` set on timeouts, as SB3's own VecEnvs do.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.env import action_space, observation_space, step_info
from supervisor.learning.reward import Outcome
from supervisor.learning.sb3compat import hide_legacy_gym

hide_legacy_gym()  # before stable_baselines3 is imported
from stable_baselines3.common.vec_env.base_vec_env import (  # noqa: E402
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)


class BatchedWaypointVecEnv(VecEnv):
    """N training legs on one batched simulator.

    :param n_envs: number of parallel legs (vehicles)
    :param config: episode configuration shared by all of them
    :param seed: seeds the episode draws (starts, velocities, winds) and the simulator's turbulence
    """

    render_mode = None  # nothing to render; declared so SB3 does not warn

    def __init__(self, n_envs: int, config: EpisodeConfig | None = None, seed: int = 0) -> None:
        config = config or EpisodeConfig()
        super().__init__(n_envs, observation_space(config.contract), action_space())
        self.config = config
        self.legs = LegBatch(n_envs, self.config, seed=seed)
        self._rng = np.random.default_rng(seed)
        self._actions = np.zeros((n_envs, 3))
        self.episodes_done = 0
        self._return = np.zeros(n_envs)  # over every leg of an episode (start="chain" has several)
        self._steps = np.zeros(n_envs, dtype=np.int64)
        self._time = np.zeros(n_envs)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        self._rng = np.random.default_rng(seed)
        return [seed] * self.num_envs

    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:
            self._rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self.legs.spawn_training(None, self._rng)
        self._return[:] = 0.0
        self._steps[:] = 0
        self._time[:] = 0.0
        return self._with_extra(self.legs.observe())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 3)

    # -- what a subclass may change: the reward, whether a timeout is a truncation, extra (critic) observations --
    def _reward(self, result: Any) -> np.ndarray:
        """The reward of each env for this RL step (the paper's, as LegBatch computes it)."""
        return result.reward

    def _timeout_is_truncation(self) -> bool:
        """SB3 bootstraps a truncated episode's value; a reward that penalises the timeout says False."""
        return True

    def _with_extra(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the learner sees them, from the contract's values and the simulator's state now."""
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        result = self.legs.rl_step(self._actions)
        obs = result.observation.copy()
        outcome = result.outcome
        dones = outcome != Outcome.RUNNING
        reward = self._reward(result)
        self._return += reward
        self._steps += 1
        self._time[dones] += self.legs.elapsed_s[dones]  # elapsed_s restarts per leg: add each leg's as it ends
        if dones.any() and self.config.start == "chain":
            more = self.legs.continue_chain(dones, self._rng)
            if more.any():
                obs[more] = self.legs.observe(more)
                dones = dones & ~more
        infos: list[dict[str, Any]] = []
        terminal = self._with_extra(result.observation) if dones.any() else None  # before the ended legs respawn
        for i in range(self.num_envs):
            info = step_info(result, i)
            if dones[i]:
                info["terminal_observation"] = terminal[i].copy()
                info["TimeLimit.truncated"] = bool(outcome[i] == Outcome.TIMEOUT and self._timeout_is_truncation())
                info["episode"] = {"r": float(self._return[i]), "l": int(self._steps[i]), "t": float(self._time[i])}
            infos.append(info)
        if dones.any():
            self.episodes_done += int(dones.sum())
            self._return[dones] = 0.0
            self._steps[dones] = 0
            self._time[dones] = 0.0
            self.legs.spawn_training(dones, self._rng)
            obs[dones] = self.legs.observe(dones)
        return self._with_extra(obs), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    # -- SB3 plumbing: one object holds every env, so attribute access goes to it --------------------------
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
