"""TD3 (SB3) on the deterministic 12-128-128-3 tanh actor, chained legs, a path-fitness-like reward.

The record of a one-off experiment for issue 5 (supervisor/learning/results_notes.md, "TD3"): not part of the
package, not run by the tests, kept so the runs in the notes can be repeated. Run from the repository root:
  OMP_NUM_THREADS=1 .venv/bin/python docs/experiments/td3_path.py --name NAME [options]
(outputs under --out, default /tmp/td3/runs/NAME).

Env: the repo's BatchedWaypointVecEnv (N legs on one BatchSim) with start="chain" (legs chained like a path,
autopilot kept) and keep_autopilot_state. Reward (replaces the paper's, whose unsigned advance term has a
hole a deterministic optimiser finds): per RL step  -k * (xte_end + c_time) * step_time  (xte = distance from
the leg's line at the step's end, step_time the seconds flown), -fail on tipped/out of bounds/timeout; this
is the per-second derivative of ES's path fitness (-100 mean XTE - 20 (T/Tmin - 1)) with c_time = 0.2.

Actor: SB3 TD3's actor with its last Tanh replaced by Hardtanh (= NumpyPolicy's clip), hidden Tanh, so the
exported .npz is exactly the trained actor. Initialised from evolved.npz (--init evolved) or with a zero
output layer (--init zero: action 0 = PID-only). The actor is frozen for --actor-warmup gradient steps
while the critic learns the initial actor's Q.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from supervisor.learning.sb3compat import hide_legacy_gym  # noqa: E402

hide_legacy_gym()
from stable_baselines3 import TD3  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise  # noqa: E402

from supervisor.learning.batch import EpisodeConfig  # noqa: E402
from supervisor.learning.env import step_info  # noqa: E402
from supervisor.learning.evolve import EvolveSettings, path_fitness, random_paths  # noqa: E402
from supervisor.learning.fly import fly  # noqa: E402
from supervisor.learning.reward import Outcome, RewardConfig  # noqa: E402
from supervisor.learning.vec_env import BatchedWaypointVecEnv  # noqa: E402
from supervisor.learning.wind import WindSpec  # noqa: E402
from supervisor.policy import Contract, NumpyPolicy, PolicyMetadata  # noqa: E402

EVOLVED = Path(__file__).resolve().parents[2] / "supervisor" / "policies" / "evolved.npz"


N_PRIV = 30


class PathRewardVecEnv(BatchedWaypointVecEnv):
    """BatchedWaypointVecEnv with the path-fitness reward (see the module docstring). With priv=True the
    observation is the 12 contract values followed by N_PRIV privileged values for the critic only (the
    leg's line, the wind, the autopilot's internal state, the chain's progress); the actor sees the first 12."""

    def __init__(self, n_envs, config, seed, k, c_time, fail, priv=False):
        super().__init__(n_envs, config, seed)
        self.k, self.c_time, self.fail, self.priv = k, c_time, fail, priv
        if priv:
            import gymnasium as gym
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (12 + N_PRIV,), np.float32)

    def privileged(self):
        from sim_bridge.autopilot import C_ACC_D, C_ACC_T, C_POS_T, C_VEL_D, C_VEL_T, C_VXY_I
        L, s = self.legs, self.legs.sim
        pos = s.position_ned_m
        rel = pos - L.start_ned_m
        u = L.u_hat
        along = np.sum(rel * u, axis=1, keepdims=True)
        cross = rel - along * u
        length = np.linalg.norm(L.target_ned_m - L.start_ned_m, axis=1, keepdims=True)
        c = s._ctrl
        f = [np.clip(cross / 2.0, -3, 3), along / 20.0, length / 20.0, u, s.wind_force_ned_n / 7.0,
             np.clip((c[:, C_POS_T:C_POS_T + 3] - pos) / 5.0, -3, 3), c[:, C_VEL_D:C_VEL_D + 3] / 3.0,
             c[:, C_ACC_D:C_ACC_D + 3] / 3.0, c[:, C_VEL_T:C_VEL_T + 3] / 3.0, c[:, C_ACC_T:C_ACC_T + 3] / 3.0,
             c[:, C_VXY_I:C_VXY_I + 2] / 1.0, (L.chain_left / 10.0)[:, None], (L.elapsed_s / 20.0)[:, None]]
        out = np.concatenate(f, axis=1)
        assert out.shape[1] == N_PRIV, out.shape
        return np.nan_to_num(out).astype(np.float32)

    def _aug(self, obs, priv):
        return np.concatenate([obs, priv], axis=1) if self.priv else obs

    def reset(self):
        obs = super().reset()
        return self._aug(obs, self.privileged()) if self.priv else obs

    def step_wait(self):
        result = self.legs.rl_step(self._actions)
        obs = result.observation.copy()
        outcome = result.outcome
        # terms.xte = -1 * xte_end * step_time (RewardConfig.xte_weight = 1), terms.time = -step_time
        reward = self.k * (result.terms.xte + self.c_time * result.terms.time)
        bad = (outcome == Outcome.TIPPED) | (outcome == Outcome.OUT_OF_BOUNDS) | (outcome == Outcome.TIMEOUT)
        reward = reward - self.fail * bad
        dones = outcome != Outcome.RUNNING
        self._return += reward
        self._steps += 1
        self._time[dones] += self.legs.elapsed_s[dones]
        if dones.any() and self.config.start == "chain":
            more = self.legs.continue_chain(dones, self._rng)
            if more.any():
                obs[more] = self.legs.observe(more)
                dones = dones & ~more
        infos = []
        priv_end = self.privileged() if self.priv else None
        for i in range(self.num_envs):
            info = step_info(result, i)
            if dones[i]:
                info["terminal_observation"] = (np.concatenate([result.observation[i], priv_end[i]]) if self.priv
                                                else result.observation[i].copy())
                info["TimeLimit.truncated"] = False  # a timeout is a missed leg here, penalised, not truncated
                info["episode"] = {"r": float(self._return[i]), "l": int(self._steps[i]), "t": float(self._time[i])}
            infos.append(info)
        if dones.any():
            self.episodes_done += int(dones.sum())
            self._return[dones] = 0.0
            self._steps[dones] = 0
            self._time[dones] = 0.0
            self.legs.spawn_training(dones, self._rng)
            obs[dones] = self.legs.observe(dones)
        if self.priv:
            obs = self._aug(obs, self.privileged())
        return obs, reward.astype(np.float32), dones, infos


class WarmTD3(TD3):
    """TD3 whose actor learning rate is 0 for the first actor_warmup gradient steps (critic warm-up) and
    actor_lr afterwards (the critic keeps the model's learning rate)."""

    actor_warmup = 0
    actor_lr = 1e-4

    def _update_learning_rate(self, optimizers):
        super()._update_learning_rate(optimizers)
        lr = 0.0 if self._n_updates < self.actor_warmup else self.actor_lr
        for g in self.actor.optimizer.param_groups:
            g["lr"] = lr


class First12(torch.nn.Module):
    """The actor's features: the 12 contract observations (the critic sees the privileged rest too)."""

    def forward(self, obs):
        return obs[:, :12]


def make_actor_mu(width=128):
    return torch.nn.Sequential(torch.nn.Linear(12, width), torch.nn.Tanh(), torch.nn.Linear(width, width),
                               torch.nn.Tanh(), torch.nn.Linear(width, 3), torch.nn.Hardtanh())


def actor_linears(model):
    return [m for m in model.actor.mu if isinstance(m, torch.nn.Linear)]


def numpy_policy(model, contract, meta_extra):
    ws = [m.weight.detach().double().numpy().copy() for m in actor_linears(model)]
    bs = [m.bias.detach().double().numpy().copy() for m in actor_linears(model)]
    return NumpyPolicy(ws, bs, "tanh", PolicyMetadata(contract=contract, extra=meta_extra))


class Validate(BaseCallback):
    """Every `every` env steps: fly the current actor on fixed random validation paths (never the evaluation's),
    log ES's path fitness, and save the actor as an .npz."""

    def __init__(self, every, runs, es_settings, config, out_dir, contract, meta, log):
        super().__init__()
        self.every, self.runs, self.es, self.config = every, runs, es_settings, config
        self.out_dir, self.contract, self.meta, self.log = out_dir, contract, meta, log
        self.next = 0
        self.t0 = time.perf_counter()

    def evaluate_now(self):
        pol = numpy_policy(self.model, self.contract, dict(self.meta, timesteps=int(self.num_timesteps)))
        res = fly(self.runs, pol.act, self.config, seed=0)
        fit = float(np.mean([path_fitness(r, self.es) for r in res]))
        xte = float(np.mean([r.mean_xte_m for r in res]))
        tr = float(np.mean([r.time_ratio for r in res]))
        comp = float(np.mean([r.completed for r in res]))
        path = self.out_dir / f"ckpt_{int(self.num_timesteps):08d}.npz"
        pol.save(path)
        row = dict(t=int(self.num_timesteps), wall=round(time.perf_counter() - self.t0, 1), fitness=round(fit, 3),
                   xte=round(xte, 4), time_ratio=round(tr, 4), completed=comp, updates=int(self.model._n_updates))
        ep = self.model.ep_info_buffer
        if ep:
            row["ep_r"] = round(float(np.mean([e["r"] for e in ep])), 2)
        print(json.dumps(row), flush=True)
        with open(self.log, "a") as fh:
            fh.write(json.dumps(row) + "\n")

    def _on_step(self):
        if self.num_timesteps >= self.next:
            self.evaluate_now()
            self.next += self.every
        return True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--name", required=True)
    ap.add_argument("--init", choices=["evolved", "zero", "random"], default="evolved")
    ap.add_argument("--scaling", type=float, default=0.12)
    ap.add_argument("--wind", default="0-7@0-360")
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--timesteps", type=int, default=300_000)
    ap.add_argument("--gradient-steps", type=int, default=8, help="per vec step (n_envs transitions)")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--critic-lr", type=float, default=3e-4)
    ap.add_argument("--actor-lr", type=float, default=3e-5)
    ap.add_argument("--actor-warmup", type=int, default=5000, help="gradient steps with the actor frozen")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--policy-delay", type=int, default=2)
    ap.add_argument("--noise", type=float, default=0.05, help="exploration action noise std")
    ap.add_argument("--target-noise", type=float, default=0.05)
    ap.add_argument("--target-clip", type=float, default=0.1)
    ap.add_argument("--n-step", type=int, default=1)
    ap.add_argument("--k", type=float, default=10.0)
    ap.add_argument("--c-time", type=float, default=0.2)
    ap.add_argument("--fail", type=float, default=100.0)
    ap.add_argument("--chain-legs", type=int, default=6)
    ap.add_argument("--max-turn", type=float, default=150.0)
    ap.add_argument("--start", default="chain")
    ap.add_argument("--qf", default="256,256")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", default="", help="run dir whose model.zip (actor+critic) to start from")
    ap.add_argument("--priv", action="store_true", help="asymmetric: the critic also sees privileged state")
    ap.add_argument("--validate-every", type=int, default=25_000)
    ap.add_argument("--val-paths", type=int, default=48)
    ap.add_argument("--buffer", type=int, default=500_000)
    ap.add_argument("--out", default="/tmp/td3/runs", help="runs are written to OUT/NAME")
    args = ap.parse_args()

    out_dir = Path(args.out) / args.name
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "log.jsonl"
    log.write_text("")
    (out_dir / "args.json").write_text(json.dumps(vars(args), indent=1))
    contract = Contract.with_box(20.0, scaling_factor=args.scaling, steps_u=31)
    config = EpisodeConfig(contract=contract, reward=RewardConfig(bounding_box_m=20.0, xte_weight=1.0),
                           wind=WindSpec.parse(args.wind), keep_autopilot_state=True, start=args.start,
                           max_turn_deg=args.max_turn, chain_legs=args.chain_legs)
    env = PathRewardVecEnv(args.n_envs, config, args.seed, args.k, args.c_time, args.fail, args.priv)
    qf = [int(x) for x in args.qf.split(",")]
    model = WarmTD3(
        "MlpPolicy", env, learning_rate=args.critic_lr, buffer_size=args.buffer, learning_starts=args.n_envs,
        batch_size=args.batch, tau=args.tau, gamma=args.gamma, train_freq=(1, "step"),
        gradient_steps=args.gradient_steps, policy_delay=args.policy_delay,
        action_noise=NormalActionNoise(np.zeros(3), args.noise * np.ones(3)) if args.noise > 0 else None,
        target_policy_noise=args.target_noise, target_noise_clip=args.target_clip, n_steps=args.n_step,
        policy_kwargs=dict(net_arch=dict(pi=[128, 128], qf=qf), activation_fn=torch.nn.ReLU),
        seed=args.seed, device="cpu", verbose=0)
    model.actor_warmup = args.actor_warmup
    model.actor_lr = args.actor_lr
    # the contract's actor: tanh hidden layers, linear output clipped (Hardtanh = NumpyPolicy's clip)
    torch.manual_seed(args.seed)
    model.actor.mu = make_actor_mu()
    lin = actor_linears(model)
    if args.init == "evolved":
        ev = NumpyPolicy.load(EVOLVED)
        assert abs(ev.contract.scaling_factor - args.scaling) < 1e-12, "evolved is scaling 0.12"
        with torch.no_grad():
            for m, w, b in zip(lin, ev.weights, ev.biases, strict=True):
                m.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
                m.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
    elif args.init == "zero":
        with torch.no_grad():
            lin[-1].weight.mul_(0.01)  # SB3-PPO-like small output layer: action ~ 0 (PID-only)
            lin[-1].bias.zero_()
    if args.priv:
        model.actor.features_extractor = First12()
        model.actor_target.features_extractor = First12()
    model.actor_target.mu = make_actor_mu()
    model.actor_target.load_state_dict(model.actor.state_dict())
    if args.resume:  # actor and critic (and targets) from a previous run; the replay buffer starts empty
        from stable_baselines3.common.save_util import load_from_zip_file
        _, params, _ = load_from_zip_file(f"{args.resume}/model.zip", device="cpu")
        model.policy.load_state_dict(params["policy"])
    model.actor.optimizer = torch.optim.Adam(model.actor.parameters(), lr=args.actor_lr)
    model.actor_batch_norm_stats, model.actor_batch_norm_stats_target = [], []

    es = EvolveSettings(scaling_factor=args.scaling, wind="0-7@0-360", seed=12345)
    val_runs = random_paths(np.random.default_rng([777, 3]), args.val_paths, es)
    meta = dict(algorithm="td3", args=vars(args),
                command="python docs/experiments/td3_path.py " + " ".join(sys.argv[1:]))
    cb = Validate(args.validate_every, val_runs, es, EpisodeConfig(contract=contract), out_dir, contract, meta, log)
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=cb)
    cb.evaluate_now()
    wall = time.perf_counter() - t0
    pol = numpy_policy(model, contract, dict(meta, train_wall_s=wall))
    pol.save(out_dir / "final.npz")
    model.save(out_dir / "model.zip", exclude=["replay_buffer"])
    print(json.dumps(dict(done=True, wall_s=round(wall, 1))), flush=True)


if __name__ == "__main__":
    main()
