"""The policy contract: the one place where training and flight agree on what a policy sees and does.

Both the gymnasium environment (``supervisor.learning``) and the flying daemon call these functions, so a
policy cannot see one thing in training and another in flight (DESIGN.md section 2).

* observation (12 values): position minus the leg target (NED, m); velocity in the body frame (FRD, m/s);
  roll, pitch, yaw (rad); body rates p, q, r (rad/s). Each is clipped to fixed bounds and min-max scaled
  to [-1, 1]. The bounds travel inside every exported policy file.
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

CONTRACT_VERSION = 1
OBSERVATION_SIZE = 12
ACTION_SIZE = 3
PHYSICS_DT_S = 0.01

OBSERVATION_NAMES = (
    "x_err_m", "y_err_m", "z_err_m",
    "u_mps", "v_mps", "w_mps",
    "roll_rad", "pitch_rad", "yaw_rad",
    "p_radps", "q_radps", "r_radps",
)  # fmt: skip


def default_observation_bounds(bounding_box_m: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Bounds for min-max scaling: position / box, velocity / 3 m/s, roll and pitch / (pi/12) as in the
    paper's code; yaw over its full range; body rates / (pi/2) rad/s (beyond what the cascade commands)."""
    half = np.array(
        [bounding_box_m, bounding_box_m, bounding_box_m,
         3.0, 3.0, 3.0,
         math.pi / 12, math.pi / 12, math.pi,
         math.pi / 2, math.pi / 2, math.pi / 2],
        dtype=np.float64,
    )  # fmt: skip
    return -half, half.copy()


class ContractError(ValueError):
    """A policy file or configuration that does not satisfy the policy contract."""


@dataclass(frozen=True)
class Contract:
    """The numbers that training and flight must share. Stored in every exported policy file."""

    bounding_box_m: float = 20.0
    scaling_factor: float = 0.12
    steps_u: int = 31
    dt_s: float = PHYSICS_DT_S
    obs_low: tuple[float, ...] = field(default_factory=lambda: tuple(default_observation_bounds()[0]))
    obs_high: tuple[float, ...] = field(default_factory=lambda: tuple(default_observation_bounds()[1]))
    version: int = CONTRACT_VERSION

    def __post_init__(self) -> None:
        problems = []
        if self.version != CONTRACT_VERSION:
            problems.append(f"contract version {self.version} (this build understands {CONTRACT_VERSION})")
        if not (math.isfinite(self.bounding_box_m) and self.bounding_box_m > 0):
            problems.append(f"bounding_box_m={self.bounding_box_m!r} (expected > 0)")
        if not (math.isfinite(self.scaling_factor) and 0 < self.scaling_factor <= 1):
            problems.append(f"scaling_factor={self.scaling_factor!r} (expected in (0, 1])")
        if int(self.steps_u) != self.steps_u or self.steps_u < 1:
            problems.append(f"steps_u={self.steps_u!r} (expected an integer >= 1)")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            problems.append(f"dt_s={self.dt_s!r} (expected > 0)")
        lo, hi = np.asarray(self.obs_low, float), np.asarray(self.obs_high, float)
        if lo.shape != (OBSERVATION_SIZE,) or hi.shape != (OBSERVATION_SIZE,):
            problems.append(f"observation bounds of shape {lo.shape}/{hi.shape} (expected 12 each)")
        elif not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            problems.append("observation bounds must be finite with high > low")
        if problems:
            raise ContractError("invalid policy contract: " + "; ".join(problems))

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
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Contract:
        known = {"bounding_box_m", "scaling_factor", "steps_u", "dt_s", "obs_low", "obs_high", "version"}
        unknown = set(d) - known
        if unknown:
            raise ContractError(f"unknown contract fields: {sorted(unknown)}")
        kw = dict(d)
        for key in ("obs_low", "obs_high"):
            if key in kw:
                kw[key] = tuple(float(v) for v in kw[key])
        if "steps_u" in kw:
            kw["steps_u"] = int(kw["steps_u"])
        return cls(**kw)

    @classmethod
    def with_box(cls, bounding_box_m: float, **kw: Any) -> Contract:
        lo, hi = default_observation_bounds(bounding_box_m)
        return cls(bounding_box_m=bounding_box_m, obs_low=tuple(lo), obs_high=tuple(hi), **kw)


# --- observation --------------------------------------------------------------------------------------


def rotation_body_to_ned(euler_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices R (..., 3, 3) with v_ned = R @ v_body, from ZYX Euler angles (roll, pitch, yaw)."""
    e = np.asarray(euler_rad, dtype=np.float64)
    cr, sr = np.cos(e[..., 0]), np.sin(e[..., 0])
    cp, sp = np.cos(e[..., 1]), np.sin(e[..., 1])
    cy, sy = np.cos(e[..., 2]), np.sin(e[..., 2])
    r = np.empty(e.shape[:-1] + (3, 3))
    r[..., 0, 0] = cp * cy
    r[..., 0, 1] = sr * sp * cy - cr * sy
    r[..., 0, 2] = cr * sp * cy + sr * sy
    r[..., 1, 0] = cp * sy
    r[..., 1, 1] = sr * sp * sy + cr * cy
    r[..., 1, 2] = cr * sp * sy - sr * cy
    r[..., 2, 0] = -sp
    r[..., 2, 1] = sr * cp
    r[..., 2, 2] = cr * cp
    return r


def velocity_ned_to_body(euler_rad: np.ndarray, velocity_ned_mps: np.ndarray) -> np.ndarray:
    """Body-frame (FRD) velocity from NED velocity and attitude: v_body = R^T v_ned. Batched over (..., 3)."""
    r = rotation_body_to_ned(euler_rad)
    return np.einsum("...ji,...j->...i", r, np.asarray(velocity_ned_mps, dtype=np.float64))


def raw_observation(
    position_ned_m: np.ndarray,
    velocity_ned_mps: np.ndarray,
    euler_rad: np.ndarray,
    rates_body_radps: np.ndarray,
    target_ned_m: np.ndarray,
) -> np.ndarray:
    """The 12 unscaled observation values (..., 12), from NED position/velocity, Euler angles, body rates.

    The body velocity is derived from NED velocity and attitude here, so that the simulator and the daemon
    (which receives LOCAL_POSITION_NED's NED velocity and ATTITUDE) compute it the same way.
    """
    pos_err = np.asarray(position_ned_m, float) - np.asarray(target_ned_m, float)
    v_body = velocity_ned_to_body(euler_rad, velocity_ned_mps)
    euler = np.asarray(euler_rad, float)
    # yaw wrapped to [-pi, pi) so that ArduPilot's [0, 2pi) yaw and ours agree
    yaw = (euler[..., 2:3] + math.pi) % (2 * math.pi) - math.pi
    return np.concatenate([pos_err, v_body, euler[..., 0:2], yaw, np.asarray(rates_body_radps, float)], axis=-1)


def scale_observation(raw: np.ndarray, contract: Contract) -> np.ndarray:
    """Clip to the contract's bounds and min-max scale to [-1, 1]. Non-finite input stays non-finite."""
    lo = np.asarray(contract.obs_low)
    hi = np.asarray(contract.obs_high)
    clipped = np.clip(raw, lo, hi)
    return (2.0 * (clipped - lo) / (hi - lo) - 1.0).astype(np.float32)


def unscale_observation(observation: np.ndarray, contract: Contract) -> np.ndarray:
    """The inverse of scale_observation: raw values (..., 12), as far as the clipping bounds kept them."""
    lo = np.asarray(contract.obs_low)
    hi = np.asarray(contract.obs_high)
    return lo + (np.asarray(observation, np.float64) + 1.0) * 0.5 * (hi - lo)


def build_observation(
    position_ned_m: np.ndarray,
    velocity_ned_mps: np.ndarray,
    euler_rad: np.ndarray,
    rates_body_radps: np.ndarray,
    target_ned_m: np.ndarray,
    contract: Contract,
) -> np.ndarray:
    """Scaled observation (..., 12) float32 in [-1, 1]: what every policy sees, in training and in flight."""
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
        size = OBSERVATION_SIZE
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            if w.dtype.kind not in "fiu" or b.dtype.kind not in "fiu":  # strings, objects, complex: no network
                raise ContractError(f"layer {i}: weight dtype {w.dtype} / bias dtype {b.dtype}, not real numbers")
            if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
                raise ContractError(f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from {size}")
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
        """Action(s) in [-1, 1]^3 for scaled observation(s) of shape (12,) or (N, 12)."""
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
