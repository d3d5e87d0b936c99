"""An SB3 VecEnv whose N environments are N vehicles of ONE BatchSim, stepped as one numpy batch.

No subprocesses, no per-env Python loop over physics: one ``LegBatch.rl_step`` advances all N legs. Ended
legs are re-spawned at once (SB3's auto-reset), their last observation in ``infos[i]["terminal_observation"]``
and ``TimeLimit.truncated`` set on timeouts, as SB3's own VecEnvs do.

Domain randomisation (``DomainRandomisation``): one BatchSim flies one airframe and one parameter set (its kernels
read one airframe vector), so a vehicle per env is not possible. The vehicle (mass, motor lag) and the gains are
redrawn for the whole batch every ``every`` transitions, by building a new BatchSim and cutting every episode there
(a truncation: TD3/PPO bootstrap its value; the first leg after it starts from a zeroed autopilot); and
``VehicleGroups`` flies a few such batches side by side as one VecEnv, so that several vehicles fly at once and
their draws are staggered. Both are cheap: a draw is one BatchSim construction, and the physics of a few small
batches is still ~2 % of a TD3 run (its gradient steps are the rest, docs/benchmarks.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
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


@dataclass(frozen=True)
class DomainRandomisation:
    """The vehicle and autopilot redrawn every ``every`` transitions (module docstring): the airframe's mass and
    motor time constant scaled (sim_bridge.airframe.scaled_airframe: inertia and thrust kept, as a payload), the
    named gains scaled, each factor uniform in its range.

    :param every: transitions (over all envs) between draws
    :param mass_scale: the vehicle's mass factor range (+-20 %)
    :param motor_lag_scale: the motor time constant's factor range (up to the mismatch scenario's x2)
    :param gain_scale: the gains' factor range (+-20 %), one factor per gain
    :param gains: the ArduPilot parameters scaled
    """

    every: int = 4096
    mass_scale: tuple[float, float] = (0.8, 1.2)
    motor_lag_scale: tuple[float, float] = (0.75, 2.0)
    gain_scale: tuple[float, float] = (0.8, 1.2)
    gains: tuple[str, ...] = ("PSC_POSXY_P", "PSC_VELXY_P")

    def __post_init__(self) -> None:
        if int(self.every) < 1:
            raise ValueError(f"randomisation every={self.every!r}: expected >= 1 transitions")
        for name in ("mass_scale", "motor_lag_scale", "gain_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"randomisation {name}={getattr(self, name)!r}: expected 0 < lo <= hi")


class OneObjectVecEnv(VecEnv):
    """SB3's VecEnv plumbing where one object holds every env, so attribute access goes to it."""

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


class BatchedWaypointVecEnv(OneObjectVecEnv):
    """N training legs on one batched simulator.

    :param n_envs: number of parallel legs (vehicles)
    :param config: episode configuration shared by all of them
    :param seed: seeds the episode draws (starts, velocities, winds) and the simulator's turbulence
    :param randomisation: redraw the vehicle and gains every so many transitions (None: never)
    """

    render_mode = None  # nothing to render; declared so SB3 does not warn

    def __init__(self, n_envs: int, config: EpisodeConfig | None = None, seed: int = 0,
                 randomisation: DomainRandomisation | None = None) -> None:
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
        self._wind_change_at = np.full(n_envs, np.inf)  # episode seconds of its wind change (EpisodeConfig)
        self.randomisation = randomisation
        self._seed = seed
        self._base_airframe = config.airframe
        self.base_params = dict(self.legs.sim.params)  # the nominal gains (a draw scales some of them)
        self.draws: list[dict[str, float]] = []  # every vehicle drawn (the factors), in order
        self._since_draw = 0
        if randomisation is not None:
            missing = [g for g in randomisation.gains if g not in self.base_params]
            if missing:
                raise ValueError(f"randomisation: unknown autopilot parameter {missing[0]!r}")
            self._draw_vehicle()

    def _draw_vehicle(self) -> None:
        """A new vehicle and gains (DomainRandomisation) on a new BatchSim; its legs are spawned by the caller."""
        from sim_bridge.airframe import scaled_airframe

        r = self.randomisation
        assert r is not None
        mass, lag = self._rng.uniform(*r.mass_scale), self._rng.uniform(*r.motor_lag_scale)
        gains = {g: float(self._rng.uniform(*r.gain_scale)) for g in r.gains}
        params = {**self.config.params, **{g: self.base_params[g] * f for g, f in gains.items()}}
        corridor, wind_scale = self.legs.corridor_bounds, self.legs.wind_scale
        self.config = self.config.with_(airframe=scaled_airframe(self._base_airframe, mass_scale=mass,
                                                                 motor_lag_scale=lag), params=params)
        # each vehicle its own turbulence streams
        self.legs = LegBatch(self.num_envs, self.config, seed=self._seed + 7919 * (len(self.draws) + 1))
        self.legs.corridor_bounds, self.legs.wind_scale = corridor, wind_scale  # the run's, not the vehicle's
        self.draws.append({"mass_scale": float(mass), "motor_lag_scale": float(lag), **gains})
        self._since_draw = 0

    def _spawn(self, mask: np.ndarray | None) -> None:
        """New episodes on the selected envs (None: all), with their wind change's time when there is one."""
        self.legs.spawn_training(mask, self._rng)
        if self.config.wind_change_s is not None:
            k = self.num_envs if mask is None else int(np.sum(mask))
            self._wind_change_at[slice(None) if mask is None else mask] = self._rng.uniform(
                *self.config.wind_change_s, size=k)

    def _change_winds(self, running: np.ndarray) -> None:
        """The wind change of the running episodes that have flown past its time (once per episode)."""
        due = running & (self._time + self.legs.elapsed_s >= self._wind_change_at)
        if due.any():
            force_n, heading_rad = self.legs.draw_winds(self._rng, int(due.sum()))
            self.legs.sim.set_wind(np.flatnonzero(due), force_n=force_n, from_heading_rad=heading_rad)
            self._wind_change_at[due] = np.inf

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        self._rng = np.random.default_rng(seed)
        return [seed] * self.num_envs

    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:
            self._rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self._spawn(None)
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
        if self.config.wind_change_s is not None:
            self._change_winds(~dones)
        cut = np.zeros(self.num_envs, dtype=bool)  # episodes cut short by a new vehicle (DomainRandomisation)
        if self.randomisation is not None:
            self._since_draw += self.num_envs
            if self._since_draw >= self.randomisation.every:
                cut = ~dones
        ended = dones | cut
        infos: list[dict[str, Any]] = []
        terminal = None  # before the ended legs respawn
        if ended.any():
            terminal = self._with_extra(np.where(dones[:, None], result.observation, obs) if cut.any()
                                        else result.observation)
        for i in range(self.num_envs):
            info = step_info(result, i)
            if ended[i]:
                info["terminal_observation"] = terminal[i].copy()
                info["TimeLimit.truncated"] = bool(cut[i] or (outcome[i] == Outcome.TIMEOUT
                                                               and self._timeout_is_truncation()))
                t = self._time[i] + (self.legs.elapsed_s[i] if cut[i] else 0.0)
                info["episode"] = {"r": float(self._return[i]), "l": int(self._steps[i]), "t": float(t)}
            infos.append(info)
        if ended.any():
            self.episodes_done += int(ended.sum())
            self._return[ended] = 0.0
            self._steps[ended] = 0
            self._time[ended] = 0.0
            if cut.any():
                self._draw_vehicle()
                self._spawn(None)
                obs = self.legs.observe()
            else:
                self._spawn(dones)
                obs[dones] = self.legs.observe(dones)
        return self._with_extra(obs), reward.astype(np.float32), ended, infos

    def close(self) -> None:
        pass



class VehicleGroups(OneObjectVecEnv):
    """Several BatchedWaypointVecEnv side by side as one VecEnv (their envs in order): with DomainRandomisation,
    one vehicle per group at a time instead of one for every env, each group redrawing its own on its own count.
    A group is a whole numpy batch, so the physics costs a few batches instead of one; cheap beside TD3's gradient
    steps (98 % of a run, docs/benchmarks.md)."""

    render_mode = None

    def __init__(self, groups: Sequence[BatchedWaypointVecEnv]) -> None:
        if not groups:
            raise ValueError("VehicleGroups: no group")
        self.groups = list(groups)
        super().__init__(sum(g.num_envs for g in self.groups), self.groups[0].observation_space,
                         self.groups[0].action_space)
        bounds = np.cumsum([0] + [g.num_envs for g in self.groups])
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    # what td3 reads of its env
    @property
    def base_params(self) -> dict[str, float]:
        return self.groups[0].base_params

    @property
    def randomisation(self) -> DomainRandomisation | None:
        return self.groups[0].randomisation

    @property
    def draws(self) -> list[dict[str, float]]:
        return [{"group": k, **d} for k, g in enumerate(self.groups) for d in g.draws]

    @property
    def episodes_done(self) -> int:
        return sum(g.episodes_done for g in self.groups)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        out: list[int | None] = []
        for k, g in enumerate(self.groups):
            out += list(g.seed(None if seed is None else seed + 100_003 * k))
        return out

    def reset(self) -> VecEnvObs:
        return np.concatenate([g.reset() for g in self.groups])

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions).reshape(self.num_envs, -1)
        for g, s in zip(self.groups, self._slices, strict=True):
            g.step_async(actions[s])

    def step_wait(self) -> VecEnvStepReturn:
        parts = [g.step_wait() for g in self.groups]
        infos: list[dict[str, Any]] = []
        for p in parts:
            infos += p[3]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]), infos)

    def close(self) -> None:
        for g in self.groups:
            g.close()
