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
    v1's 12 values, scaled alike): its first layer's columns for the 12 shared inputs copied, zeros for the new
    ones, so the widened actor's action is the v1 actor's whatever the new inputs are.

    :raises ValueError: the policy is not v1, or the shared inputs are scaled differently (a different box)
    """
    mine = policy.contract
    if mine.version != 1 or contract.version < 2:
        raise ValueError(f"widening a contract v{mine.version} actor to v{contract.version}: only v1 -> v2+ is defined")
    n_shared = mine.observation_size
    if contract.observation_names[:n_shared] != mine.observation_names:
        raise ValueError(f"contract v{contract.version}'s observation does not start with v1's")
    if not (np.allclose(contract.obs_low[:n_shared], mine.obs_low) and np.allclose(contract.obs_high[:n_shared],
                                                                                   mine.obs_high)):
        raise ValueError("the v1 actor's observation bounds differ from the new contract's first "
                         f"{n_shared}: its inputs would be scaled differently")
    first = np.zeros((policy.weights[0].shape[0], contract.observation_size))
    first[:, :n_shared] = policy.weights[0]
    extra = {"widened_from": {"version": mine.version, "sha256": policy.sha256, "source": policy.source}}
    return NumpyPolicy([first, *policy.weights[1:]], list(policy.biases), policy.activation,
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
    shapes = [w.shape for w in policy.weights]
    n_obs = mine.observation_size
    if shapes != [(width, n_obs), (width, width), (3, width)] or policy.activation != "tanh":
        raise ValueError(f"--init {path}: a {policy.activation} MLP of layers {shapes}, not the "
                         f"{n_obs}-{width}-{width}-3 tanh actor")
    return policy
