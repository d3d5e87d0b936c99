"""The gymnasium environment of the paper's training phase: one episode = one leg to the origin of the box.

Registered as ``rl_supervisor/Waypoint-v0`` when this module is imported (the one deliberate import-time
action here; idempotent), so ``gymnasium.make("supervisor.learning.env:rl_supervisor/Waypoint-v0")`` works.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.reward import Outcome
from supervisor.policy import ACTION_SIZE, OBSERVATION_SIZE, Contract

ENV_ID = "rl_supervisor/Waypoint-v0"


def observation_space(contract: Contract | None = None) -> gym.spaces.Box:
    """The observation space of a contract (v1's 12 values without one)."""
    size = OBSERVATION_SIZE if contract is None else contract.observation_size
    return gym.spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)


def action_space() -> gym.spaces.Box:
    return gym.spaces.Box(-1.0, 1.0, shape=(ACTION_SIZE,), dtype=np.float32)


def step_info(result: Any, i: int) -> dict[str, Any]:
    """The per-step info dict: outcome name and the reward's terms (for logging and tests)."""
    outcome = Outcome(int(result.outcome[i]))
    return {
        "outcome": outcome.name.lower(),
        "is_success": outcome == Outcome.REACHED,
        "reward_time": float(result.terms.time[i]),
        "reward_turn": float(result.terms.turn[i]),
        "reward_advance": float(result.terms.advance[i]),
        "reward_cross": float(result.terms.cross[i]),
        "reward_xte": float(np.broadcast_to(result.terms.xte, result.terms.cross.shape)[i]),
        "reward_terminal": float(result.terminal[i]),
    }


class WaypointEnv(gym.Env):
    """One vehicle flying from a random state in the box to its centre, supervised through the contract.

    terminated = reached, tipped or out of bounds; truncated = the 20 s timeout.

    :param config: episode configuration (contract, reward, wind, start distribution, autopilot params)
    :param sim_seed: seeds the simulator's turbulence generators
    """

    metadata = {"render_modes": []}

    def __init__(self, config: EpisodeConfig | None = None, sim_seed: int = 0) -> None:
        super().__init__()
        self.config = config or EpisodeConfig()
        self.observation_space = observation_space(self.config.contract)
        self.action_space = action_space()
        self._sim_seed = sim_seed
        self.legs = LegBatch(1, self.config, seed=sim_seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            # a fresh simulator: the cascade's loop phase and the gust generator restart too, so the same seed
            # gives the same episode bit for bit (gymnasium's determinism contract)
            self.legs = LegBatch(1, self.config, seed=self._sim_seed + seed)
        self.legs.spawn_training(0, self.np_random)
        return self.legs.observe(0)[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.legs.running[0]:
            raise RuntimeError("step() after the episode ended: call reset() first")
        result = self.legs.rl_step(np.asarray(action, dtype=np.float64).reshape(1, ACTION_SIZE))
        outcome = int(result.outcome[0])
        terminated = outcome in (Outcome.REACHED, Outcome.TIPPED, Outcome.OUT_OF_BOUNDS)
        truncated = outcome == Outcome.TIMEOUT
        obs = result.observation[0]
        if terminated and self.config.start == "chain" and self.legs.continue_chain(np.ones(1, bool),
                                                                                    self.np_random)[0]:
            terminated, obs = False, self.legs.observe(0)[0]  # the next leg of the chain begins here
        return obs, float(result.reward[0]), terminated, truncated, step_info(result, 0)


def register_env() -> None:
    """Register ENV_ID with gymnasium (idempotent)."""
    if ENV_ID not in gym.envs.registry:
        gym.register(id=ENV_ID, entry_point="supervisor.learning.env:WaypointEnv")


register_env()
