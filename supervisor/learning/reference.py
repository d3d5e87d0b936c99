"""Hand-written reference supervisors: what a setpoint-shifting controller can do, for comparison with RL.

They are not learned and not shipped for flight; `supervisor evaluate --reference NAME` flies them beside
PID-only and the policies, so a results page shows how far a learned policy is from a simple design.

* ``carrot`` sees exactly what a policy sees (the contract's 12 scaled observations) and shifts the
  setpoint from the leg target back towards the vehicle, to a point ``lookahead_m`` ahead of it on the
  straight line to the target, minus a damping term on the velocity across that line. It is a function of
  the observation alone, so a policy network could represent it.
* ``line`` (an oracle) also knows the leg's start, i.e. the line it is meant to hold, which the contract's
  observation does not carry: it puts the setpoint on that line ``lookahead_m`` ahead of the vehicle's
  projection, plus a proportional-derivative pull towards the line. It bounds what the contract's
  observation leaves out.

Both act through the contract's action (setpoint = target + box * scaling_factor * a, a in [-1, 1]^3), so
they are as limited in reach as a policy with the same contract. An offset beyond that reach is shortened as a
whole vector, not clipped per axis: per-axis clipping bends the setpoint off the leg's bearing whenever the
leg is not along an axis or a diagonal (the paper's square is, so it hides this: clipped per axis, the
carrot flew the square rotated by 30 deg at 2.8x PID-only's cross-track error instead of 0.5x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from supervisor.policy import Contract, rotation_body_to_ned, unscale_observation

REFERENCES = ("carrot", "line")


def decode_observation(observation: np.ndarray, contract: Contract) -> tuple[np.ndarray, np.ndarray]:
    """Position minus target (NED, m) and NED velocity (m/s) from scaled observations (k, 12), as far as the
    contract's clipping bounds keep them."""
    raw = unscale_observation(observation, contract)
    velocity_ned = np.einsum("...ij,...j->...i", rotation_body_to_ned(raw[..., 6:9]), raw[..., 3:6])
    return raw[..., 0:3], velocity_ned


def _across(v: np.ndarray, unit: np.ndarray) -> np.ndarray:
    return v - np.sum(v * unit, axis=-1, keepdims=True) * unit


def line_lead_offset_m(start_ned_m: np.ndarray, target_ned_m: np.ndarray, position_ned_m: np.ndarray,
                       lookahead_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The setpoint offset (k, 3) from the leg's target back along its line to ``lookahead_m`` beyond the
    vehicle's projection on it (never beyond the target), and the leg's unit vectors (k, 3)."""
    leg = target_ned_m - start_ned_m
    length = np.linalg.norm(leg, axis=-1, keepdims=True)
    unit = leg / np.maximum(length, 1e-9)
    along = np.sum((position_ned_m - start_ned_m) * unit, axis=-1, keepdims=True)
    return -np.maximum(length - along - lookahead_m, 0.0) * unit, unit


def _to_action(offset_m: np.ndarray, contract: Contract) -> np.ndarray:
    """Offsets (k, 3) in m -> actions in the cube [-1, 1]^3, shortened as vectors so their direction holds."""
    a = offset_m / contract.max_offset_m
    return a / np.maximum(1.0, np.max(np.abs(a), axis=-1, keepdims=True))


@dataclass(frozen=True)
class Carrot:
    """Observation-only reference (see the module docstring). Defaults: the best damping of a grid on the square
    and the rotated square in 5 N (lookahead 1.5-3 m, damping 0.3-0.7 s) with the paper's scaling factor 0.12,
    at the lookahead that costs ~15 % more time than PID-only (1.5 m: 0.05 m less error, 25 % more time)."""

    contract: Contract
    lookahead_m: float = 2.0
    damping_s: float = 0.7

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        rel, velocity = decode_observation(observation, self.contract)
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        to_target = -rel / np.maximum(dist, 1e-9)
        # the point lookahead_m ahead of the vehicle on its straight line to the target, as an offset
        offset = rel * (np.maximum(dist - self.lookahead_m, 0.0) / np.maximum(dist, 1e-9))
        offset -= self.damping_s * _across(velocity, to_target)
        return _to_action(offset, self.contract)


@dataclass(frozen=True)
class LineOracle:
    """Reference that knows the leg's line (see the module docstring); flown by ``fly`` with the leg state.
    Defaults: best of a grid like the carrot's (lookahead 2-3 m, cross gain 0.5-1, damping 0.4-0.7 s)."""

    contract: Contract
    lookahead_m: float = 2.0
    cross_gain: float = 1.0  # m of setpoint shift per m off the line
    damping_s: float = 0.7  # m of setpoint shift per m/s across the line
    needs_leg = True  # fly() passes start, target, position and velocity (NED)

    def __call__(self, observation: np.ndarray, start_ned_m: np.ndarray, target_ned_m: np.ndarray,
                 position_ned_m: np.ndarray, velocity_ned_mps: np.ndarray) -> np.ndarray:
        # setpoint on the line lookahead_m beyond the vehicle's projection (never beyond the target) ...
        offset, unit = line_lead_offset_m(start_ned_m, target_ned_m, position_ned_m, self.lookahead_m)
        # ... pulled across the line against the vehicle's offset and its velocity across it
        offset -= (self.cross_gain * _across(position_ned_m - start_ned_m, unit)
                   + self.damping_s * _across(velocity_ned_mps, unit))
        return _to_action(offset, self.contract)


def reference_controller(name: str, contract: Contract) -> Carrot | LineOracle:
    if name == "carrot":
        return Carrot(contract)
    if name == "line":
        return LineOracle(contract)
    raise ValueError(f"unknown reference controller {name!r} (expected one of {', '.join(REFERENCES)})")
