"""The SB3 PPO-format .zip every algorithm writes (train's PPO, evolve's and td3's actors): how it is built,
saved whole or not at all, and loaded with the run record `supervisor export` carries into the policy."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from mission.atomicfile import write_atomic

METADATA_ATTR = "supervisor_metadata"  # saved inside the SB3 .zip (SB3 stores plain instance attributes)


def build_ppo(env: Any, *, net_width: int, seed: int, log_std_init: float = 0.0, tensorboard_log: str | None = None,
              verbose: int = 0, **hyper: Any) -> Any:
    """A fresh SB3 PPO with the paper's architecture (policy and value nets 2 x ``net_width`` tanh) on ``env``,
    seeded by ``seed``; ``hyper`` are PPO's training settings (SB3's defaults where not given: they do not
    change the initial weights, so evolve and td3 start from the actor train would start from)."""
    import torch

    from supervisor.learning.sb3compat import folderless_logger, hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3 import PPO

    policy_kwargs = dict(net_arch=dict(pi=[net_width, net_width], vf=[net_width, net_width]),
                         activation_fn=torch.nn.Tanh, log_std_init=log_std_init)
    with warnings.catch_warnings():
        # a rollout that is not a multiple of the minibatch only makes the last minibatch smaller
        warnings.filterwarnings("ignore", message=".*mini-batch size.*")
        model = PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, device="cpu",
                    tensorboard_log=tensorboard_log, verbose=verbose, **hyper)
    if tensorboard_log is None:  # with one, SB3's own logger writes the run's folder under it
        folderless_logger(model, verbose)
    return model


def model_output(output: str | Path) -> Path:
    """``output`` as a model file to train into: refused unless a .zip, its directory made.

    :raises ValueError: not a .zip
    """
    output = Path(output)
    if output.suffix != ".zip":
        raise ValueError(f"{output}: the model is an SB3 .zip (export it to .npz with `supervisor export`)")
    output.parent.mkdir(parents=True, exist_ok=True)
    return output


def interrupted_path(output: Path) -> Path:
    """Where an interrupted run keeps what it learnt: NAME_interrupted.zip, beside (never over) ``output``."""
    return output.with_name(output.stem + "_interrupted.zip")


def save_model(model: Any, output: Path) -> None:
    """Write the SB3 .zip whole or not at all: to a temporary file, then renamed over ``output`` (an
    interrupted or failed save never truncates an existing model)."""
    write_atomic(output, model.save)


def save_with_metadata(model: Any, output: Path, metadata: dict[str, Any]) -> None:
    """Store ``metadata`` (run_metadata) in the model, then save it (save_model)."""
    setattr(model, METADATA_ATTR, metadata)
    save_model(model, output)


def load_model(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """Load an SB3 .zip written by ``train``, ``evolve`` or ``td3`` and its metadata; raises ValueError with the
    reason."""
    from supervisor.learning.sb3compat import hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3 import PPO

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a model file")
    if not path.is_file():
        raise ValueError(f"{path}: no such model file")
    foreign = _foreign_algorithm(path)
    if foreign:  # refused before SB3 unpickles its policy class (and fails on a constructor argument)
        raise ValueError(f"{path}: an SB3 {foreign} model, not the PPO-format .zip that `supervisor train`, "
                         "`evolve` and `td3` write (export reads only those)")
    try:
        model = PPO.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds for a corrupt zip
        raise ValueError(f"{path}: not a loadable SB3 PPO model ({type(exc).__name__}: {exc})") from None
    meta = getattr(model, METADATA_ATTR, None)
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: no training metadata inside (was it written by `supervisor train`?)")
    return model, meta


def _foreign_algorithm(path: Path) -> str:
    """The algorithm of an SB3 .zip whose policy is not PPO's actor-critic (e.g. "TD3" for a file SB3's own
    TD3 wrote), from the policy class's module in the zip's JSON; "" for PPO's (and A2C's, the same policy
    class) or when the file does not say."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        module = str(data["policy_class"]["__module__"])
    except Exception:  # not a zip, no data, another layout: SB3's own loader reports it
        return ""
    parts = module.split(".")
    if len(parts) == 3 and parts[0] == "stable_baselines3" and parts[2] == "policies" and parts[1] != "common":
        return parts[1].upper()
    return ""
