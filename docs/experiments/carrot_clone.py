"""One-off experiment (results notes, "TD3 from a clone of the carrot"): a DAgger clone of the carrot reference
as a contract policy, then scored on the two squares in 5 N from 8 headings beside PID-only and the carrot.

    .venv/bin/python docs/experiments/carrot_clone.py 1.5 1.0 /tmp/clone.npz    # lookahead m, damping s, output
    supervisor td3 --init /tmp/clone.npz --time-cost 0 --select best --checkpoint-dir /tmp/ck -o /tmp/td3c.zip

Round 0 flies the carrot itself on 256 random 5-leg paths (evolve's path generator, seed 0) and records its
observations; every later round flies the clone and labels what it saw with the carrot's action (DAgger, no
mixing). The 12-128-128-3 tanh MLP (the contract's actor) is fitted by MSE on every observation so far.
Deterministic for its arguments within one venv (seeded numpy and torch, CPU).
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from supervisor.learning.evaluate import NamedController, build_conditions, evaluate, pid_controller, pooled, summarise
from supervisor.learning.evolve import EvolveSettings
from supervisor.learning.fly import fly
from supervisor.learning.reference import Carrot
from supervisor.policy import NumpyPolicy, PolicyMetadata

ROUNDS, PATHS_PER_ROUND, EPOCHS, FINAL_EPOCHS, MINIBATCH = 5, 256, 30, 60, 512


def main(lookahead_m: float, damping_s: float, output: str) -> None:
    torch.manual_seed(0)
    settings = EvolveSettings(seed=0, legs_per_path=4)
    config = settings.episode_config()
    contract = config.contract
    teacher = Carrot(contract, lookahead_m=lookahead_m, damping_s=damping_s)
    rng = np.random.default_rng(0)
    net = torch.nn.Sequential(torch.nn.Linear(12, 128), torch.nn.Tanh(), torch.nn.Linear(128, 128), torch.nn.Tanh(),
                              torch.nn.Linear(128, 3)).double()
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)

    def student(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return np.clip(net(torch.as_tensor(obs, dtype=torch.float64)).numpy(), -1.0, 1.0)

    seen: list[np.ndarray] = []
    for round_k in range(ROUNDS):
        recorded: list[np.ndarray] = []
        pilot = teacher if round_k == 0 else student

        def recording(obs: np.ndarray, pilot=pilot, recorded=recorded) -> np.ndarray:
            recorded.append(obs.copy())
            return pilot(obs)

        fly(settings.paths(rng, PATHS_PER_ROUND), recording, config, seed=round_k)
        seen.append(np.concatenate(recorded))
        x = torch.as_tensor(np.concatenate(seen), dtype=torch.float64)
        y = torch.as_tensor(teacher(x.numpy()), dtype=torch.float64)
        for _ in range(FINAL_EPOCHS if round_k == ROUNDS - 1 else EPOCHS):
            order = torch.randperm(len(x))
            for i in range(0, len(x), MINIBATCH):
                b = order[i:i + MINIBATCH]
                loss = ((torch.clamp(net(x[b]), -1, 1) - y[b]) ** 2).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
        with torch.no_grad():
            mse = ((torch.clamp(net(x), -1, 1) - y) ** 2).mean().item()
        print(f"round {round_k}: {len(x)} observations, MSE {mse:.1e}", flush=True)

    layers = [m for m in net if isinstance(m, torch.nn.Linear)]
    clone = NumpyPolicy([m.weight.detach().numpy().copy() for m in layers],
                        [m.bias.detach().numpy().copy() for m in layers], "tanh",
                        PolicyMetadata(contract=contract, seed=0,
                                       command=f"docs/experiments/carrot_clone.py {lookahead_m} {damping_s} {output}"))
    clone.save(output)

    controllers = [pid_controller(contract, {}), NamedController("clone", clone.act, contract, {}),
                   NamedController("carrot", teacher, contract, {})]
    ev = evaluate(controllers, build_conditions(["square", "rotated"], contract.bounding_box_m, 0))
    for scenario in ("square", "rotated"):
        base = summarise(pooled(ev, scenario, "pid", lambda c: c.force_n > 0)).xte_mean_m
        for name in ("pid", "clone", "carrot"):
            s = summarise(pooled(ev, scenario, name, lambda c: c.force_n > 0))
            print(f"{scenario:8s} {name:7s} mean XTE {s.xte_mean_m:.3f} m ({s.xte_mean_m / base:.2f}x), "
                  f"time {s.time_ratio:.2f}, waypoints {s.waypoints}", flush=True)


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]), sys.argv[3])
