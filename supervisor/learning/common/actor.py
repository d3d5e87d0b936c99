"""The actor MLP as one flat weight vector: read from and written into a PPO model, split per layer, taken
from a numpy policy; how evolve searches the weights and how td3 hands its actor to the model file. And the actor
as a torch module (td3's, clone's student), to and from a numpy policy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from supervisor.policy import Contract, NumpyPolicy, PolicyMetadata


def unpack(flat: np.ndarray, shapes: list[tuple[int, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(K, D) flat weights -> per layer (W (K, out, in), b (K, out)); shapes are (out, in) per layer."""
    layers, k = [], 0
    for n_out, n_in in shapes:
        w = flat[:, k:k + n_out * n_in].reshape(-1, n_out, n_in)
        k += n_out * n_in
        layers.append((w, flat[:, k:k + n_out]))
        k += n_out
    if k != flat.shape[1]:
        raise ValueError(f"{flat.shape[1]} weights for layers {shapes} (expected {k})")
    return layers


def policy_weights(policy: NumpyPolicy) -> np.ndarray:
    """A numpy policy's weights in the flat layout (per layer W row by row, then b)."""
    return np.concatenate([np.concatenate([w.ravel(), b]) for w, b in zip(policy.weights, policy.biases, strict=True)])


def _actor_layers(model: Any) -> list[Any]:
    import torch

    policy = model.policy
    return [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [policy.action_net]


def get_actor_weights(model: Any) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """A PPO model's actor as (flat float64 weights, per-layer (out, in) shapes)."""
    layers = _actor_layers(model)
    flat = np.concatenate([np.concatenate([m.weight.detach().double().numpy().ravel(),
                                           m.bias.detach().double().numpy()]) for m in layers])
    return flat, [tuple(m.weight.shape) for m in layers]


def set_actor_weights(model: Any, flat: np.ndarray) -> None:
    """Replace a PPO model's actor weights by ``flat`` (get_actor_weights' layout)."""
    import torch

    layers = _actor_layers(model)
    for m, (w, b) in zip(layers, unpack(flat[None], [tuple(m.weight.shape) for m in layers]), strict=True):
        with torch.no_grad():
            m.weight.copy_(torch.as_tensor(w[0], dtype=m.weight.dtype))
            m.bias.copy_(torch.as_tensor(b[0], dtype=m.bias.dtype))


def actor_mlp(width: int, n_obs: int) -> Any:
    """The contract's actor in torch: two tanh layers of ``width``, the output clipped to +-1 as the daemon clips it
    (its last module; a caller that clips in its own loss takes ``actor_mlp(...)[:-1]``)."""
    import torch

    return torch.nn.Sequential(torch.nn.Linear(n_obs, width), torch.nn.Tanh(), torch.nn.Linear(width, width),
                               torch.nn.Tanh(), torch.nn.Linear(width, 3), torch.nn.Hardtanh())


def mlp_linears(mlp: Any) -> list[Any]:
    import torch

    return [m for m in mlp if isinstance(m, torch.nn.Linear)]


def load_actor(mlp: Any, policy: NumpyPolicy) -> None:
    """Copy ``policy``'s weights into the torch actor ``mlp`` (float32)."""
    import torch

    with torch.no_grad():
        for m, w, b in zip(mlp_linears(mlp), policy.weights, policy.biases, strict=True):
            m.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
            m.bias.copy_(torch.as_tensor(b, dtype=torch.float32))


def mlp_policy(mlp: Any, metadata: PolicyMetadata) -> NumpyPolicy:
    """The torch actor ``mlp`` as the numpy policy the daemon flies (float64 copies of its weights)."""
    layers = mlp_linears(mlp)
    return NumpyPolicy([m.weight.detach().double().numpy().copy() for m in layers],
                       [m.bias.detach().double().numpy().copy() for m in layers], "tanh", metadata)


def widened(policy: NumpyPolicy, contract: Contract) -> NumpyPolicy:
    """``policy`` (a contract v1 actor) as an actor of ``contract`` (a later version, whose observation starts with
    v1's 12 values): its first layer's columns for the 12 shared inputs copied, zeros for the new ones, so the
    widened actor's action is the v1 actor's whatever the new inputs are. A shared input the new contract bounds
    more widely (the lean of a vehicle allowed more than the paper's 15 deg) has its column and the bias rescaled,
    so within the v1 bounds the action is the v1 actor's; beyond them the widened actor sees on where the v1
    actor saw its clip.

    :raises ValueError: the policy is not v1, or a shared input is bounded more narrowly (a smaller box)
    """
    mine = policy.contract
    if mine.version != 1 or contract.version < 2:
        raise ValueError(f"widening a contract v{mine.version} actor to v{contract.version}: only v1 -> v2+ is defined")
    n_shared = mine.observation_size
    if contract.observation_names[:n_shared] != mine.observation_names:
        raise ValueError(f"contract v{contract.version}'s observation does not start with v1's")
    old_lo, old_hi = np.asarray(mine.obs_low, float), np.asarray(mine.obs_high, float)
    new_lo, new_hi = np.asarray(contract.obs_low[:n_shared], float), np.asarray(contract.obs_high[:n_shared], float)
    narrower = [name for name, a, b, c, d in zip(mine.observation_names, old_lo, old_hi, new_lo, new_hi, strict=True)
                if c > a + 1e-12 * abs(a) or d < b - 1e-12 * abs(b)]
    if narrower:
        raise ValueError(f"the new contract bounds {', '.join(narrower)} more narrowly than the v1 actor's: "
                         "it would lose inputs it was trained on")
    # scaled x = 2 (raw - lo) / (hi - lo) - 1 in each contract: x_v1 = gain * x_new + shift, exactly
    gain = (new_hi - new_lo) / (old_hi - old_lo)
    shift = (new_lo + new_hi - old_lo - old_hi) / (old_hi - old_lo)
    first = np.zeros((policy.weights[0].shape[0], contract.observation_size))
    first[:, :n_shared] = policy.weights[0] * gain
    biases = [policy.biases[0] + policy.weights[0] @ shift, *policy.biases[1:]]
    extra = {"widened_from": {"version": mine.version, "sha256": policy.sha256, "source": policy.source}}
    return NumpyPolicy([first, *policy.weights[1:]], biases, policy.activation,
                       PolicyMetadata(contract=contract, gains=dict(policy.metadata.gains), extra=extra))


def starting_policy(path: str | Path, contract: Contract, width: int) -> NumpyPolicy:
    """The policy file a run (`td3 --init`, `evolve --init`) starts its actor from, checked against the run's
    contract (box, scaling factor, steps_u) and its tanh actor's width; a v1 policy starting a v2 run is widened
    (zero weights on the new inputs, so it acts as before).

    :raises ValueError: naming the file and what does not match
    """
    policy = NumpyPolicy.load(path)
    mine, theirs = contract, policy.contract
    if (mine.bounding_box_m, mine.scaling_factor, mine.steps_u) != (theirs.bounding_box_m, theirs.scaling_factor,
                                                                   theirs.steps_u):
        raise ValueError(f"--init {path}: its contract (box {theirs.bounding_box_m} m, scaling "
                         f"{theirs.scaling_factor}, steps_u {theirs.steps_u}) is not this run's (box "
                         f"{mine.bounding_box_m} m, scaling {mine.scaling_factor}, steps_u {mine.steps_u})")
    if theirs.version != mine.version:
        if theirs.version != 1:
            raise ValueError(f"--init {path}: a contract v{theirs.version} policy cannot start a contract "
                             f"v{mine.version} run (only a v1 one can, widened)")
        try:
            policy = widened(policy, mine)
        except ValueError as exc:
            raise ValueError(f"--init {path}: {exc}") from None
    n_obs = mine.observation_size
    hidden = policy.weights[0].shape[0]
    if policy.activation == "tanh" and hidden < width and [w.shape for w in policy.weights] == [
            (hidden, n_obs), (hidden, hidden), (3, hidden)]:
        policy = broadened(policy, width)
    shapes = [w.shape for w in policy.weights]
    if shapes != [(width, n_obs), (width, width), (3, width)] or policy.activation != "tanh":
        raise ValueError(f"--init {path}: a {policy.activation} MLP of layers {shapes}, not the "
                         f"{n_obs}-{width}-{width}-3 tanh actor")
    return policy


def broadened(policy: NumpyPolicy, width: int, seed: int = 0) -> NumpyPolicy:
    """``policy`` (a two-hidden-layer MLP) with ``width`` units in each hidden layer: its own units kept, the new
    ones fed by small random weights (PyTorch's default range, seeded) and feeding nothing yet (zero outgoing
    weights), so the broadened actor acts exactly as ``policy`` does and a fit can use the new units at once.

    :raises ValueError: ``width`` is below the policy's hidden width
    """
    (w1, w2, w3), (b1, b2, b3) = policy.weights, policy.biases
    old, n_obs = w1.shape
    if width < old:
        raise ValueError(f"broadening a {old}-unit actor to {width} units: only more units are defined")
    rng = np.random.default_rng([seed, width])

    def fan_in(shape: tuple[int, int], n_in: int) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, shape) / np.sqrt(n_in)

    first = np.vstack([w1, fan_in((width - old, n_obs), n_obs)])
    second = np.zeros((width, width))
    second[:old, :old] = w2
    second[old:, :] = fan_in((width - old, width), width)
    out = np.zeros((3, width))
    out[:, :old] = w3
    biases = [np.concatenate([b1, fan_in((width - old,), n_obs)]),
              np.concatenate([b2, fan_in((width - old,), width)]), np.array(b3, float)]
    extra = {**policy.metadata.extra, "broadened_from": {"width": old, "sha256": policy.sha256}}
    return NumpyPolicy([first, second, out], biases, policy.activation,
                       PolicyMetadata(contract=policy.contract, gains=dict(policy.metadata.gains), extra=extra))
