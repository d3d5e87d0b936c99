"""The policy contract: the one place where training and flight agree on what a policy sees and does.

Both the gymnasium environment (``supervisor.learning``) and the flying daemon call these functions, so a
policy cannot see one thing in training and another in flight (DESIGN.md section 2).

* observation: contract v1 (the paper's 12 values) or v2 (v1 plus the leg frame, the next leg's preview and the
  previous action), built by ``supervisor.observation.contract_observation``; each value clipped to bounds and
  min-max scaled to [-1, 1]. The version, the layout's names and the bounds travel inside every policy file.
* action a in [-1, 1]^3 -> position setpoint = leg target + bounding_box * scaling_factor * a (NED, m),
  taken every ``steps_u`` physics steps of ``dt_s`` and held in between.
* inference uses numpy only (no torch), from an ``.npz`` file written by ``supervisor export``.

This module imports numpy alone: it is on the daemon's flight path.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mission.atomicfile import write_atomic
from supervisor.observation import (  # noqa: F401  (re-exported: the contract's names live here too)
    CONTRACT_VERSIONS,
    OBSERVATION_LAYOUTS,
    V1_NAMES,
    V2_NAMES,
    ContractError,
    contract_observation,
    default_observation_bounds,
    observation_names,
    raw_contract_observation,
    raw_observation,
    rotation_body_to_ned,
    scale_observation,
    unscale_observation,
    velocity_ned_to_body,
)

CONTRACT_VERSION = 1  # a new Contract's default (the paper's); CONTRACT_VERSIONS lists every version that flies
OBSERVATION_SIZE = len(V1_NAMES)  # v1's; a contract's own is Contract.observation_size
ACTION_SIZE = 3
PHYSICS_DT_S = 0.01

OBSERVATION_NAMES = V1_NAMES


@dataclass(frozen=True)
class Contract:
    """The numbers that training and flight must share. Stored in every exported policy file.

    Observation bounds left empty take the version's defaults for the box (``default_observation_bounds``).
    ``history`` is the number of past observations stacked after the current one (declared in the file; this
    build flies 0 only and refuses more by name).
    """

    bounding_box_m: float = 20.0
    scaling_factor: float = 0.12
    steps_u: int = 31
    dt_s: float = PHYSICS_DT_S
    obs_low: tuple[float, ...] = ()
    obs_high: tuple[float, ...] = ()
    version: int = CONTRACT_VERSION
    history: int = 0

    def __post_init__(self) -> None:
        problems = []
        if self.version not in CONTRACT_VERSIONS or isinstance(self.version, bool):
            raise ContractError(f"invalid policy contract: contract version {self.version!r} (this build "
                                f"understands {', '.join(map(str, CONTRACT_VERSIONS))})")
        if not (self.obs_low or self.obs_high) and math.isfinite(self.bounding_box_m) and self.bounding_box_m > 0:
            lo, hi = default_observation_bounds(self.bounding_box_m, self.version)
            object.__setattr__(self, "obs_low", tuple(float(v) for v in lo))
            object.__setattr__(self, "obs_high", tuple(float(v) for v in hi))
        if not (math.isfinite(self.bounding_box_m) and self.bounding_box_m > 0):
            problems.append(f"bounding_box_m={self.bounding_box_m!r} (expected > 0)")
        if not (math.isfinite(self.scaling_factor) and 0 < self.scaling_factor <= 1):
            problems.append(f"scaling_factor={self.scaling_factor!r} (expected in (0, 1])")
        if int(self.steps_u) != self.steps_u or self.steps_u < 1:
            problems.append(f"steps_u={self.steps_u!r} (expected an integer >= 1)")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            problems.append(f"dt_s={self.dt_s!r} (expected > 0)")
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 0:
            problems.append(f"history={self.history!r} (expected an integer >= 0)")
        elif self.history > 0:
            problems.append(f"history={self.history} stacked past observations (declared, but this build flies "
                            "history 0 only)")
        n = len(observation_names(self.version))
        lo, hi = np.asarray(self.obs_low, float), np.asarray(self.obs_high, float)
        if lo.shape != (n,) or hi.shape != (n,):
            problems.append(f"observation bounds of shape {lo.shape}/{hi.shape} (expected {n} each for "
                            f"contract v{self.version})")
        elif not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            problems.append("observation bounds must be finite with high > low")
        if problems:
            raise ContractError("invalid policy contract: " + "; ".join(problems))

    @property
    def observation_names(self) -> tuple[str, ...]:
        """The meaning of every observation entry, in order."""
        return observation_names(self.version)

    @property
    def observation_size(self) -> int:
        return len(self.observation_names) * (1 + self.history)

    @property
    def action_period_s(self) -> float:
        """1 / f_RL: the time a setpoint is held."""
        return self.steps_u * self.dt_s

    @property
    def max_offset_m(self) -> float:
        """The largest setpoint shift per axis a policy can ask for."""
        return self.bounding_box_m * self.scaling_factor

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["obs_low"] = [float(v) for v in self.obs_low]
        d["obs_high"] = [float(v) for v in self.obs_high]
        if self.version == 1 and self.history == 0:
            # the paper's layout, implied by the version: v1 files stay readable by daemons built before v2
            del d["history"]
        else:
            d["observation_names"] = list(self.observation_names)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Contract:
        known = {"bounding_box_m", "scaling_factor", "steps_u", "dt_s", "obs_low", "obs_high", "version", "history",
                 "observation_names"}
        unknown = set(d) - known
        if unknown:
            raise ContractError(f"unknown contract fields: {sorted(unknown)}")
        kw = dict(d)
        names = kw.pop("observation_names", None)  # v1 files written before v2 carry none: v1's layout
        version = kw.get("version", CONTRACT_VERSION)
        expected = observation_names(version)
        if names is not None and tuple(names) != expected:
            names = [str(x) for x in names]
            i = next((i for i, (a, b) in enumerate(zip(names, expected, strict=False)) if a != b),
                     min(len(names), len(expected)))
            raise ContractError(f"observation layout of {len(names)} entries is not contract v{version}'s "
                                f"{len(expected)}: entry {i} is {names[i] if i < len(names) else 'missing'!r}, "
                                f"v{version} has {expected[i] if i < len(expected) else 'none'!r}")
        for key in ("obs_low", "obs_high"):
            if key in kw:
                kw[key] = tuple(float(v) for v in kw[key])
        if "steps_u" in kw:
            kw["steps_u"] = int(kw["steps_u"])
        return cls(**kw)

    @classmethod
    def with_box(cls, bounding_box_m: float, **kw: Any) -> Contract:
        """A contract with the default observation bounds for this box (and ``version``, default v1)."""
        return cls(bounding_box_m=bounding_box_m, **kw)


# --- observation --------------------------------------------------------------------------------------


def build_observation(
    position_ned_m: np.ndarray,
    velocity_ned_mps: np.ndarray,
    euler_rad: np.ndarray,
    rates_body_radps: np.ndarray,
    target_ned_m: np.ndarray,
    contract: Contract,
) -> np.ndarray:
    """Scaled v1 observation (..., 12) float32 in [-1, 1], from the leg's target alone. A v2 contract needs the
    leg and the preview: ``contract_observation`` builds every version."""
    if contract.version != 1:
        raise ContractError(f"build_observation builds contract v1 only, not v{contract.version}: use "
                            "contract_observation with the leg's start, the next leg and the previous action")
    raw = raw_observation(position_ned_m, velocity_ned_mps, euler_rad, rates_body_radps, target_ned_m)
    return scale_observation(raw, contract)


def setpoint_from_action(target_ned_m: np.ndarray, action: np.ndarray, contract: Contract) -> np.ndarray:
    """Position setpoint = target + box * scaling_factor * clip(a, -1, 1)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.asarray(target_ned_m, dtype=np.float64) + contract.max_offset_m * a


# --- numpy inference ------------------------------------------------------------------------------------

_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


@dataclass
class PolicyMetadata:
    """What an exported policy file says about itself, besides the weights."""

    contract: Contract
    gains: dict[str, float] = field(default_factory=dict)  # ArduPilot parameter names and units
    wind: dict[str, Any] = field(default_factory=dict)
    command: str = ""
    seed: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(
            {
                "contract": self.contract.to_dict(),
                "gains": self.gains,
                "wind": self.wind,
                "command": self.command,
                "seed": self.seed,
                "extra": self.extra,
            },
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> PolicyMetadata:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ContractError(f"policy metadata is not valid JSON: {exc}") from None
        if not isinstance(d, dict) or "contract" not in d:
            raise ContractError("policy metadata has no 'contract' section")
        return cls(
            contract=Contract.from_dict(d["contract"]),
            gains={str(k): float(v) for k, v in (d.get("gains") or {}).items()},
            wind=dict(d.get("wind") or {}),
            command=str(d.get("command") or ""),
            seed=d.get("seed"),
            extra=dict(d.get("extra") or {}),
        )


class NumpyPolicy:
    """A deterministic MLP actor (SB3 MlpPolicy's policy_net + action_net) evaluated with numpy.

    ``act`` returns the action clipped to [-1, 1], exactly as SB3's ``predict(deterministic=True)`` does
    for a Box action space.
    """

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], activation: str,
                 metadata: PolicyMetadata) -> None:
        if activation not in _ACTIVATIONS:
            raise ContractError(f"unknown activation {activation!r} (expected one of {sorted(_ACTIVATIONS)})")
        if len(weights) != len(biases) or not weights:
            raise ContractError("policy needs as many bias vectors as weight matrices, at least one layer")
        size = metadata.contract.observation_size
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            if w.dtype.kind not in "fiu" or b.dtype.kind not in "fiu":  # strings, objects, complex: no network
                raise ContractError(f"layer {i}: weight dtype {w.dtype} / bias dtype {b.dtype}, not real numbers")
            if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
                what = f" (the size of contract v{metadata.contract.version}'s observation)" if i == 0 else ""
                raise ContractError(f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from {size}{what}")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ContractError(f"layer {i} holds non-finite weights")
            size = w.shape[0]
        if size != ACTION_SIZE:
            raise ContractError(f"policy outputs {size} values, the contract needs {ACTION_SIZE}")
        self.weights = [np.ascontiguousarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float64) for b in biases]
        self.activation = activation
        self._act_fn = _ACTIVATIONS[activation]
        self.metadata = metadata
        self.source = ""  # the file it was loaded from, and that file's SHA-256 (set by ``load``)
        self.sha256 = ""

    @property
    def contract(self) -> Contract:
        return self.metadata.contract

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Action(s) in [-1, 1]^3 for scaled observation(s) of shape (n,) or (N, n), n = contract.observation_size."""
        x = np.asarray(observation, dtype=np.float64)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i != last:
                x = self._act_fn(x)
        return np.clip(x, -1.0, 1.0)

    def save(self, path: str | Path) -> None:
        """Write weights and metadata to an ``.npz`` file, whole or not at all."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"] = w
            arrays[f"b{i}"] = b
        arrays["activation"] = np.array(self.activation)
        arrays["metadata"] = np.array(self.metadata.to_json())
        write_atomic(path, lambda fh: np.savez(fh, **arrays))  # a full disk, Ctrl-C: the old file stays

    @classmethod
    def load(cls, path: str | Path) -> NumpyPolicy:
        """Load and validate a policy file; raises ContractError with the reason when it is unusable."""
        path = Path(path)
        try:
            raw = path.read_bytes()  # one read: the hash is of exactly the bytes whose weights are loaded
            if not raw.startswith((b"PK\x03\x04", b"PK\x05\x06")):
                # else numpy takes it for a pickle and suggests loading it with allow_pickle, which we never do
                raise ContractError(f"{path}: not a policy file (not an .npz archive; `supervisor export` "
                                    "writes one)")
            with np.load(io.BytesIO(raw), allow_pickle=False) as data:
                files = set(data.files)
                if "metadata" not in files or "activation" not in files:
                    raise ContractError(f"{path}: not a policy file (no metadata/activation entries)")
                n_layers = sum(1 for f in files if f.startswith("w") and f[1:].isdigit())
                weights = [data[f"w{i}"] for i in range(n_layers)]
                biases = [data[f"b{i}"] for i in range(n_layers)]
                activation = str(data["activation"])
                metadata = PolicyMetadata.from_json(str(data["metadata"]))
        except ContractError as exc:
            raise ContractError(f"{path}: {exc}") if not str(exc).startswith(str(path)) else exc from None
        except FileNotFoundError:
            raise ContractError(f"{path}: no such policy file") from None
        except KeyError as exc:
            raise ContractError(f"{path}: policy file lacks entry {exc}") from None
        except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ... a corrupt file
            raise ContractError(f"{path}: unreadable policy file ({type(exc).__name__}: {exc})") from None
        try:
            policy = cls(weights, biases, activation, metadata)
        except ContractError as exc:
            raise ContractError(f"{path}: {exc}") from None
        policy.source = str(path)
        policy.sha256 = hashlib.sha256(raw).hexdigest()
        return policy

    def identity(self) -> dict[str, Any]:
        """Which policy this is, for flight logs: file, content hash and how it was made."""
        return {"path": self.source, "sha256": self.sha256, "command": self.metadata.command,
                "seed": self.metadata.seed, "wind": self.metadata.wind}
