"""One-off experiment (results notes, "The alternatives issue 19 names"): TD3 fine-tuning on the flight task with
memory (the observation now and the two before it), and TD3 residuals on a base controller, then the judge that
scored every row of that table (the validation set: seed 1, square and rotated square in 5 N, 96 random paths,
Langley; mean path deviation / PID-only's speed sweep read at the controller's own flight time).

    .venv/bin/python docs/experiments/td3_alternatives.py train memory /tmp/mem        # 90 k transitions (or: STEPS)
    .venv/bin/python docs/experiments/td3_alternatives.py train residual-line /tmp/resl
    .venv/bin/python docs/experiments/td3_alternatives.py train residual-teacher /tmp/rest
    .venv/bin/python docs/experiments/td3_alternatives.py judge memory /tmp/mem.ckpt/actor_005_000090016.npz
    .venv/bin/python docs/experiments/td3_alternatives.py judge policy supervisor/policies/td3_v2.npz

The rows the CLI makes itself (plain, `--wind-curriculum 0.5`, `--xte-to path`) are
`supervisor td3 --contract-version 2 --init supervisor/policies/td3_v2.npz --task flight --max-grade 0.1
--anchor-weight 3 --actor-warmup 8000 --actor-learning-rate 2e-5 --timesteps 90000 --select best --seed 0
--checkpoint-dir DIR [--wind-curriculum 0.5] [--xte-to path] -o OUT.zip`, judged with ``judge policy``.

Neither memory nor a residual is a contract the daemon flies (the contract refuses ``history`` > 0; a residual's
base is not in the file), so this script patches `supervisor.learning.td3` in its own process: the envs stack the
observations (or add the base's action), the actor and the validation flights see the same, and the actors are
saved as plain arrays. Deterministic for its arguments within one venv.
"""

from __future__ import annotations

import math
import sys

import numpy as np

import supervisor.learning.td3 as td3_module
from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.clone import CloneSettings, SlopedTeacher
from supervisor.learning.fly import fly
from supervisor.learning.reference import reference_controller
from supervisor.policy import NumpyPolicy

STEPS = 90_000
HISTORY = 3  # memory: the observation now and the two before it
START = "supervisor/policies/td3_v2.npz"


def settings(mode: str, steps: int = STEPS) -> td3_module.TD3Settings:
    common = dict(contract_version=2, task="flight", max_grade=0.1, actor_warmup=8000, timesteps=steps,
                  select="best", seed=0)
    if mode == "memory":
        return td3_module.TD3Settings(init=START, anchor_weight=3.0, actor_learning_rate=2e-5, **common)
    return td3_module.TD3Settings(init="zero", anchor_weight=1.0, actor_learning_rate=5e-5, **common)


def base_controller(mode: str, contract):  # noqa: ANN001, ANN201 - a leg-aware controller for fly()
    """The residual's base: ref-line, or the clone's teacher with its corner brake (K 0.7 over 4 m above 0.8)."""
    if mode == "residual-line":
        return reference_controller("line", contract)
    c = CloneSettings()
    return SlopedTeacher(NumpyPolicy.load(c.teacher), contract, c.slope_lookahead_m, c.slope_max_grade,
                         c.pass_through, c.corner_lead, c.corner_distance_m, c.cross_track_gain,
                         c.cross_track_limit_m, c.cross_track_damping_s, 0.7, 4.0, 0.8, math.radians(15.0))


class Residual:
    """The base's action plus ``act``'s, clipped (fly() passes the leg)."""

    needs_leg = True

    def __init__(self, base, act) -> None:  # noqa: ANN001
        self.base, self.act = base, act

    def __call__(self, observation: np.ndarray, *leg: np.ndarray) -> np.ndarray:
        action = self.base(observation, *leg)
        return action if self.act is None else np.clip(action + self.act(observation), -1.0, 1.0)


class Stacked:
    """An MLP over HISTORY stacked observations (fly() passes the run indices, so each run keeps its own)."""

    needs_index = True

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray]) -> None:
        self.weights, self.biases, self.past = weights, biases, {}

    def act(self, x: np.ndarray) -> np.ndarray:
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            x = np.tanh(x) if i < len(self.weights) - 1 else x
        return np.clip(x, -1.0, 1.0)

    def __call__(self, observation: np.ndarray, index: np.ndarray) -> np.ndarray:
        rows = []
        for o, i in zip(observation, index, strict=True):
            past = self.past.get(int(i), [o] * (HISTORY - 1))
            rows.append(np.concatenate([o, *past]))
            self.past[int(i)] = [o, *past[:-1]]
        return self.act(np.array(rows))

    def save(self, path: str) -> None:
        np.savez(path, *self.weights, *self.biases)

    @classmethod
    def load(cls, path: str) -> Stacked:
        z = np.load(path)
        arrays = [z[f"arr_{i}"] for i in range(len(z.files))]
        return cls(arrays[:len(arrays) // 2], arrays[len(arrays) // 2:])


def patch_memory(s: td3_module.TD3Settings) -> None:
    import gymnasium as gym
    import torch

    from supervisor.learning.common.actor import actor_mlp, mlp_linears

    n_obs = s.contract().observation_size
    n_in = n_obs * HISTORY
    env_class, build = td3_module.PathRewardVecEnv, td3_module.build_td3
    init, reset, step_wait = env_class.__init__, env_class.reset, env_class.step_wait

    def stacked(c: np.ndarray, past: list[np.ndarray], extra: np.ndarray) -> np.ndarray:
        return np.concatenate([c, *past, extra], axis=1).astype(np.float32)

    def new_init(self, n_envs, settings, seed) -> None:  # noqa: ANN001
        init(self, n_envs, settings, seed)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.observation_space.shape[0] + n_in - n_obs,),
                                                np.float32)

    # self._last: the observation the last action was taken on; self._past: the HISTORY - 1 before it
    def new_reset(self):  # noqa: ANN001, ANN202
        obs = reset(self)
        c = obs[:, :n_obs]
        self._last, self._past = c.copy(), [c.copy() for _ in range(HISTORY - 1)]
        return stacked(c, self._past, obs[:, n_obs:])

    def new_step_wait(self):  # noqa: ANN001, ANN202
        obs, reward, done, infos = step_wait(self)
        c = obs[:, :n_obs]
        past = [self._last, *self._past[:-1]]
        for i in np.flatnonzero(done):  # the episode's last observation, with its own past
            t = infos[i]["terminal_observation"]
            infos[i]["terminal_observation"] = np.concatenate([t[:n_obs], *(p[i] for p in past),
                                                               t[n_obs:]]).astype(np.float32)
        past = [np.where(done[:, None], c, p) for p in past]  # a new episode: no past yet
        self._last, self._past = c.copy(), past
        return stacked(c, past, obs[:, n_obs:]), reward, done, infos

    def new_build(settings, env):  # noqa: ANN001, ANN202
        model = build(settings, env)  # the 26-input actor started as td3_v2; widened here, new columns 0
        for net in (model.actor, model.actor_target):
            wide = actor_mlp(settings.net_width, n_in)
            with torch.no_grad():
                for old, new in zip(mlp_linears(net.mu), mlp_linears(wide), strict=True):
                    if old.weight.shape == new.weight.shape:
                        new.weight.copy_(old.weight)
                    else:
                        new.weight.zero_()
                        new.weight[:, :n_obs] = old.weight
                    new.bias.copy_(old.bias)
            net.mu = wide

            class FirstInputs(torch.nn.Module):
                def forward(self, obs):  # noqa: ANN001, ANN202
                    return obs[:, :n_in]

            net.features_extractor = FirstInputs()
        model.actor.optimizer = torch.optim.Adam(model.actor.parameters(), lr=settings.actor_learning_rate)
        # td3's anchor again, on the stacked actor: the plain critic's q1 back first (build's reads 26 inputs)
        model.critic.q1_forward = type(model.critic).q1_forward.__get__(model.critic)
        td3_module._anchor_actor(model, settings.anchor_weight, n_in)
        return model

    env_class.__init__, env_class.reset, env_class.step_wait = new_init, new_reset, new_step_wait
    td3_module.build_td3 = new_build
    td3_module.actor_policy = lambda model, contract, extra=None: Stacked(
        [m.weight.detach().double().numpy().copy() for m in mlp_linears(model.actor.mu)],
        [m.bias.detach().double().numpy().copy() for m in mlp_linears(model.actor.mu)])
    td3_module._save_actor = lambda output, policy, *args, **kw: policy.save(f"{output}.npz")
    td3_module.fly = lambda runs, controller, config, seed=0, **kw: fly(
        runs, Stacked(controller.__self__.weights, controller.__self__.biases), config, seed=seed, **kw)


def patch_residual(s: td3_module.TD3Settings, mode: str) -> None:
    contract = s.contract()
    base = base_controller(mode, contract)
    n_obs = contract.observation_size
    env_class = td3_module.PathRewardVecEnv
    reset, step_wait = env_class.reset, env_class.step_wait

    def new_reset(self):  # noqa: ANN001, ANN202
        obs = reset(self)
        self._seen = obs[:, :n_obs].astype(np.float64)
        return obs

    def new_step_async(self, actions: np.ndarray) -> None:
        legs, sim = self.legs, self.legs.sim
        action = base(self._seen, legs.start_ned_m, legs.target_ned_m, sim.position_ned_m, sim.velocity_ned_mps)
        self._actions = np.clip(action + np.asarray(actions, float).reshape(self.num_envs, 3), -1.0, 1.0)

    def new_step_wait(self):  # noqa: ANN001, ANN202
        out = step_wait(self)
        self._seen = out[0][:, :n_obs].astype(np.float64)
        return out

    env_class.reset, env_class.step_async, env_class.step_wait = new_reset, new_step_async, new_step_wait
    td3_module.fly = lambda runs, controller, config, seed=0, **kw: fly(runs, Residual(base, controller), config,
                                                                         seed=seed, **kw)


def train(mode: str, output: str, steps: str = str(STEPS)) -> None:
    s = settings(mode, int(steps))
    if mode == "memory":
        patch_memory(s)
    else:
        patch_residual(s, mode)
    result = td3_module.td3(s, output + ".zip", command=" ".join(sys.argv), checkpoint_dir=output + ".ckpt",
                            progress=lambda row: print({k: round(v, 4) for k, v in row.items()}, flush=True))
    print(f"{result.timesteps} steps in {result.wall_s:.0f} s; checkpoints in {output}.ckpt", flush=True)


def judge(kind: str, path: str) -> None:
    import supervisor.learning.evaluate as ev
    from sim_bridge.params import default_params
    from supervisor.learning.evaluate.equal_time import judged, read
    from supervisor.learning.reward import RewardConfig

    contract = NumpyPolicy.load(START).contract
    if kind == "policy":
        controller = NumpyPolicy.load(path).act
    elif kind == "memory":
        controller = None  # a fresh memory per scenario (below)
    else:
        controller = Residual(base_controller(kind, contract), None if path == "none" else NumpyPolicy.load(path).act)
    limits = default_params()
    v_max, a_max = limits["WPNAV_SPEED"] / 100, limits["WPNAV_ACCEL"] / 100

    def flown(runs, ctl, params):  # noqa: ANN001, ANN202
        config = EpisodeConfig(contract=contract, reward=RewardConfig(bounding_box_m=20.0), params=params)
        results = fly(runs, ctl, config, seed=0, v_max_mps=v_max, a_max_mpss=a_max, capture_transient_m=1.0)
        return float(np.mean([r.time_ratio for r in results])), float(np.mean([r.path_deviation_mean_m
                                                                               for r in results]))

    cells = []
    for scenario, kw in (("square", dict(square_starts=3)), ("rotated", dict(rotated_starts=2)),
                         ("random", dict(random_paths=96)), ("langley", {})):
        runs = [r for c in ev.build_conditions([scenario], 20.0, seed=1, **kw) if judged(scenario)(c) for r in c.runs]
        curve = [flown(runs, pid.act, pid.params) for pid in (ev.pid_controller(contract, {}, v)
                                                              for v in (None, 2.5, 2.0))]
        ctl = Stacked.load(path) if kind == "memory" else controller
        t, d = flown(runs, ctl, {})
        cells.append(f"{scenario} {d / read(curve, t).value:.3f} (time {t / curve[0][0]:.3f})")
    print(f"{kind} {path}: " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    if not (len(sys.argv) == 4 or (len(sys.argv) == 5 and sys.argv[1] == "train")) \
            or sys.argv[1] not in ("train", "judge"):
        raise SystemExit(__doc__)
    (train if sys.argv[1] == "train" else judge)(*sys.argv[2:])
