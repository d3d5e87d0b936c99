"""What a policy sees, for every contract version: the one function the simulator and the daemon both call.

``contract_observation`` takes plain arrays, batched over (..., 3) — the simulator passes N vehicles, the daemon a
batch of one built from LOCAL_POSITION_NED, ATTITUDE and its leg plan — and returns the scaled observation.

* v1 (the paper's, 12 values): position minus the leg's end (NED, m); velocity in the body frame (FRD, m/s);
  roll, pitch, yaw (rad); body rates p, q, r (rad/s).
* v2 (26 values): v1's 12, then the leg frame — cross-track offset from the leg's line (NED, m: position minus its
  projection on the line through start and end), along-track distance to go (m, to the end along the leg's
  direction, negative past it), the leg's unit direction (NED) — then a preview of the next leg (its unit
  direction and length, m; zeros on the last leg) and the previous action (the policy's last output, zeros at a
  flight's or an episode's start).

Every value is clipped to the contract's bounds and min-max scaled to [-1, 1]; the v2 bounds are symmetric, so
the preview's "no next leg" zeros stay zeros once scaled. This module imports numpy alone: it is on the daemon's
flight path.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

V1_NAMES = (
    "x_err_m", "y_err_m", "z_err_m",
    "u_mps", "v_mps", "w_mps",
    "roll_rad", "pitch_rad", "yaw_rad",
    "p_radps", "q_radps", "r_radps",
)  # fmt: skip
V2_NAMES = V1_NAMES + (
    "cross_track_n_m", "cross_track_e_m", "cross_track_d_m",
    "along_to_go_m",
    "leg_dir_n", "leg_dir_e", "leg_dir_d",
    "next_dir_n", "next_dir_e", "next_dir_d",
    "next_length_m",
    "prev_action_n", "prev_action_e", "prev_action_d",
)  # fmt: skip
#: contract version -> the name of every observation entry, in order (checked against a file's metadata on load)
OBSERVATION_LAYOUTS: dict[int, tuple[str, ...]] = {1: V1_NAMES, 2: V2_NAMES}
CONTRACT_VERSIONS = tuple(sorted(OBSERVATION_LAYOUTS))


class ContractError(ValueError):
    """A policy file or configuration that does not satisfy the policy contract."""


def observation_names(version: int) -> tuple[str, ...]:
    """The layout of a contract version; ContractError naming the version for one this build does not know."""
    try:
        return OBSERVATION_LAYOUTS[version]
    except (KeyError, TypeError):
        raise ContractError(f"contract version {version!r} (this build understands "
                            f"{', '.join(map(str, CONTRACT_VERSIONS))})") from None


def default_observation_bounds(bounding_box_m: float = 20.0, version: int = 1,
                               angle_max_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds for min-max scaling. v1: position / box, velocity / 3 m/s, roll and pitch / (pi/12) as in the
    paper's code; yaw over its full range; body rates / (pi/2) rad/s (beyond what the cascade commands).
    v2 adds: cross-track, distance to go and the next leg's length / box (a planned leg is at most a box
    long); unit directions and the previous action / 1. With ``angle_max_rad`` (the autopilot's ANGLE_MAX), a
    v2 contract bounds roll and pitch by it where it exceeds pi/12: a vehicle allowed 30 deg leans past 15 deg
    near its tilt limit, and a policy whose lean input clips at 15 deg cannot see how close to the limit it is."""
    names = observation_names(version)
    b = bounding_box_m
    lean = math.pi / 12
    if version >= 2 and angle_max_rad is not None:
        if not (math.isfinite(angle_max_rad) and 0 < angle_max_rad < math.pi / 2):
            raise ValueError(f"angle_max_rad={angle_max_rad!r} (expected 0 < ANGLE_MAX < pi/2)")
        if angle_max_rad > lean * (1.0 + 1e-9):  # ANGLE_MAX 1500 cdeg keeps the paper's pi/12 to the bit
            lean = angle_max_rad
    half = [b, b, b, 3.0, 3.0, 3.0, lean, lean, math.pi, math.pi / 2, math.pi / 2, math.pi / 2]
    if version >= 2:
        half += [b, b, b, b, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, b, 1.0, 1.0, 1.0]
    h = np.array(half, dtype=np.float64)
    assert h.shape == (len(names),)
    return -h, h.copy()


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
    """The 12 unscaled v1 values (..., 12), from NED position/velocity, Euler angles, body rates.

    The body velocity is derived from NED velocity and attitude here, so that the simulator and the daemon
    (which receives LOCAL_POSITION_NED's NED velocity and ATTITUDE) compute it the same way.
    """
    pos_err = np.asarray(position_ned_m, float) - np.asarray(target_ned_m, float)
    v_body = velocity_ned_to_body(euler_rad, velocity_ned_mps)
    euler = np.asarray(euler_rad, float)
    # yaw wrapped to [-pi, pi) so that ArduPilot's [0, 2pi) yaw and ours agree
    yaw = (euler[..., 2:3] + math.pi) % (2 * math.pi) - math.pi
    return np.concatenate([pos_err, v_body, euler[..., 0:2], yaw, np.asarray(rates_body_radps, float)], axis=-1)


def _unit_and_length(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors and lengths of (..., 3) vectors; zeros for a zero-length one."""
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    unit = np.divide(d, length, out=np.zeros_like(d), where=length > 0)
    return unit, length


def leg_frame(position_ned_m: np.ndarray, leg_start_ned_m: np.ndarray, leg_end_ned_m: np.ndarray,
              next_end_ned_m: np.ndarray | None = None) -> np.ndarray:
    """v2's leg values (..., 11): cross-track offset (3), along-track distance to go (1), leg direction (3),
    next leg's direction (3) and length (1). ``next_end_ned_m`` is the next leg's end (the next leg runs from
    this leg's end to it): None, or rows of NaN, on the last leg, which give zeros."""
    p = np.asarray(position_ned_m, float)
    start = np.asarray(leg_start_ned_m, float)
    end = np.asarray(leg_end_ned_m, float)
    u, _ = _unit_and_length(end - start)
    rel = p - start
    offset = rel - np.sum(rel * u, axis=-1, keepdims=True) * u
    to_go = np.sum((end - p) * u, axis=-1, keepdims=True)
    if next_end_ned_m is None:
        shape = np.broadcast_shapes(p.shape, end.shape)
        next_dir, next_len = np.zeros(shape), np.zeros(shape[:-1] + (1,))
    else:
        nxt = np.asarray(next_end_ned_m, float)
        d = nxt - end
        present = np.all(np.isfinite(d), axis=-1, keepdims=True)
        next_dir, next_len = _unit_and_length(np.where(present, d, 0.0))
    shape = np.broadcast_shapes(offset.shape, next_dir.shape)
    parts = [offset, to_go, u, next_dir, next_len]
    return np.concatenate([np.broadcast_to(x, shape[:-1] + (x.shape[-1],)) for x in parts], axis=-1)


def raw_contract_observation(
    version: int,
    position_ned_m: np.ndarray,
    velocity_ned_mps: np.ndarray,
    euler_rad: np.ndarray,
    rates_body_radps: np.ndarray,
    leg_start_ned_m: np.ndarray,
    leg_end_ned_m: np.ndarray,
    next_end_ned_m: np.ndarray | None = None,
    previous_action: np.ndarray | None = None,
) -> np.ndarray:
    """The unscaled observation (..., n) of a contract version (n = len(observation_names(version)))."""
    names = observation_names(version)
    v1 = raw_observation(position_ned_m, velocity_ned_mps, euler_rad, rates_body_radps, leg_end_ned_m)
    if version == 1:
        return v1
    frame = leg_frame(position_ned_m, leg_start_ned_m, leg_end_ned_m, next_end_ned_m)
    prev = np.zeros(v1.shape[:-1] + (3,)) if previous_action is None else \
        np.broadcast_to(np.asarray(previous_action, float), v1.shape[:-1] + (3,))
    raw = np.concatenate([v1, np.broadcast_to(frame, v1.shape[:-1] + (frame.shape[-1],)), prev], axis=-1)
    assert raw.shape[-1] == len(names)
    return raw


def scale_observation(raw: np.ndarray, contract: Any) -> np.ndarray:
    """Clip to the contract's bounds and min-max scale to [-1, 1]. Non-finite input stays non-finite."""
    lo = np.asarray(contract.obs_low)
    hi = np.asarray(contract.obs_high)
    clipped = np.clip(raw, lo, hi)
    return (2.0 * (clipped - lo) / (hi - lo) - 1.0).astype(np.float32)


def unscale_observation(observation: np.ndarray, contract: Any) -> np.ndarray:
    """The inverse of scale_observation: raw values, as far as the clipping bounds kept them."""
    lo = np.asarray(contract.obs_low)
    hi = np.asarray(contract.obs_high)
    return lo + (np.asarray(observation, np.float64) + 1.0) * 0.5 * (hi - lo)


def contract_observation(
    contract: Any,
    position_ned_m: np.ndarray,
    velocity_ned_mps: np.ndarray,
    euler_rad: np.ndarray,
    rates_body_radps: np.ndarray,
    leg_start_ned_m: np.ndarray,
    leg_end_ned_m: np.ndarray,
    next_end_ned_m: np.ndarray | None = None,
    previous_action: np.ndarray | None = None,
) -> np.ndarray:
    """The scaled observation (..., n) float32 in [-1, 1] that a policy of ``contract`` sees, in training and in
    flight alike. v1 ignores the leg's start, the preview and the previous action."""
    raw = raw_contract_observation(contract.version, position_ned_m, velocity_ned_mps, euler_rad, rates_body_radps,
                                   leg_start_ned_m, leg_end_ned_m, next_end_ned_m, previous_action)
    return scale_observation(raw, contract)
