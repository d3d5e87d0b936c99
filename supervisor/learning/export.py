"""Export a trained SB3 PPO model to the numpy policy file the daemon flies (``supervisor.policy``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from supervisor.policy import Contract, ContractError, NumpyPolicy, PolicyMetadata

EXPORT_TOLERANCE = 1e-6


def numpy_policy_from_model(model: Any, metadata: PolicyMetadata) -> NumpyPolicy:
    """Copy the actor (mlp_extractor.policy_net + action_net) of an SB3 MlpPolicy into a NumpyPolicy.

    Refuses policies whose inference numpy could not reproduce: observation normalisation, image or dict
    features, or activations other than tanh / ReLU.
    """
    import torch

    from supervisor.learning.sb3compat import hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    extractor = policy.features_extractor if policy.share_features_extractor else policy.pi_features_extractor
    size = metadata.contract.observation_size
    if not isinstance(extractor, FlattenExtractor) or policy.observation_space.shape != (size,):
        raise ContractError(f"only flat MLP policies over the {size} observations of contract "
                            f"v{metadata.contract.version} can be exported")
    weights, biases, activations = [], [], set()
    for layer in list(policy.mlp_extractor.policy_net) + [policy.action_net]:
        if isinstance(layer, torch.nn.Linear):
            weights.append(layer.weight.detach().cpu().double().numpy().copy())
            biases.append(layer.bias.detach().cpu().double().numpy().copy())
        elif isinstance(layer, torch.nn.Tanh):
            activations.add("tanh")
        elif isinstance(layer, torch.nn.ReLU):
            activations.add("relu")
        else:
            raise ContractError(f"cannot export layer {type(layer).__name__}")
    if len(activations) > 1:
        raise ContractError(f"mixed activations {sorted(activations)} cannot be exported")
    return NumpyPolicy(weights, biases, activations.pop() if activations else "tanh", metadata)


def max_export_error(model: Any, policy: NumpyPolicy, n_samples: int = 2000, seed: int = 0,
                     sb3_precision: str = "float64") -> float:
    """Largest |numpy action - SB3 deterministic action| over random observations in (and beyond) [-1, 1].

    By default SB3's policy is evaluated in float64 (on a copy), so the figure measures the export itself.
    SB3's own float32 actions carry rounding of up to ~1e-6 for policies with larger weights (seen on
    behaviour-cloned ones), which is no export error; ``sb3_precision="float32"`` compares with those.
    """
    import copy

    import torch

    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.2, 1.2, size=(n_samples, policy.contract.observation_size)).astype(np.float32)
    if sb3_precision == "float32":
        sb3_action, _ = model.predict(obs, deterministic=True)
    elif sb3_precision == "float64":
        # predict()'s deterministic path for a flat Box policy (SB3 casts observations to float32 on the way,
        # hence by hand): the mean action of the actor, clipped to the action space
        actor = copy.deepcopy(model.policy).double()
        with torch.no_grad():
            mean = actor.action_net(actor.mlp_extractor.forward_actor(torch.as_tensor(obs, dtype=torch.float64)))
        sb3_action = np.clip(mean.numpy(), model.action_space.low, model.action_space.high)
    else:
        raise ValueError(f"sb3_precision={sb3_precision!r}: expected 'float32' or 'float64'")
    return float(np.max(np.abs(policy.act(obs) - np.asarray(sb3_action, dtype=np.float64))))


# what evolve and td3 record of a run beside train's keys (td3 --task flight: its randomised vehicles), carried
# into the policy file
RUN_RECORD_KEYS = ("algorithm", "selected_timesteps", "validation", "fitness_history", "interrupted",
                   "checkpoint", "iterations_done", "airframe", "vehicles", "rounds")


def export(model_path: str | Path, output: str | Path) -> tuple[NumpyPolicy, float]:
    """Export ``model_path`` (.zip from ``supervisor train``) to ``output`` (.npz) after checking that numpy
    inference equals SB3's deterministic action (its actor evaluated in float64, see max_export_error) to
    EXPORT_TOLERANCE. Returns the policy and that error."""
    from supervisor.learning.common.model_file import load_model

    model, meta = load_model(model_path)
    if not isinstance(meta.get("contract"), dict):
        raise ContractError(f"{model_path}: its training metadata has no policy contract (was it written by "
                            "`supervisor train`, `evolve` or `td3`?)")
    try:
        metadata = PolicyMetadata(
            contract=Contract.from_dict(meta["contract"]),
            gains={str(k): float(v) for k, v in (meta.get("gains") or {}).items()},
            wind=dict(meta.get("wind") or {}),
            command=str(meta.get("command") or ""),
            seed=meta.get("seed"),
            extra={"settings": meta.get("settings", {}), "source": Path(model_path).name,
                   "train_wall_s": meta.get("train_wall_s"), "train_timesteps": meta.get("train_timesteps"),
                   **{k: meta[k] for k in RUN_RECORD_KEYS if k in meta}},
        )
    except ContractError as exc:
        raise ContractError(f"{model_path}: {exc}") from None
    except (TypeError, ValueError, AttributeError) as exc:  # a contract field or a gain of the wrong type
        raise ContractError(f"{model_path}: unusable training metadata ({type(exc).__name__}: {exc})") from None
    policy = numpy_policy_from_model(model, metadata)
    error = max_export_error(model, policy)
    if not error <= EXPORT_TOLERANCE:
        raise ContractError(f"numpy inference differs from SB3 by {error:.3g} (> {EXPORT_TOLERANCE}); not exported")
    output = Path(output)
    if output.suffix != ".npz":
        raise ValueError(f"{output}: policy files are .npz")
    output.parent.mkdir(parents=True, exist_ok=True)
    policy.save(output)
    NumpyPolicy.load(output)  # what the daemon will do: fail here, not in flight
    return policy, error
