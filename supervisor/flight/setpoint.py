"""One setpoint: observation → policy → guard → the position target to send, as one function.

``step`` returns what to send and what to report; sending and logging it is the leg loop's (run.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.legs import Leg
from supervisor.config import FlightSettings
from supervisor.guard import GuardLimits, guard_setpoint
from supervisor.policy import ACTION_SIZE, Contract, NumpyPolicy, contract_observation, setpoint_from_action
from supervisor.telemetry import Telemetry

# the policy's observation inputs as the telemetry holds them: (telemetry attribute, message, field names)
_OBSERVATION_INPUTS = (("position_ned_m", "LOCAL_POSITION_NED", ("x", "y", "z")),
                       ("velocity_ned_mps", "LOCAL_POSITION_NED", ("vx", "vy", "vz")),
                       ("euler_rad", "ATTITUDE", ("roll", "pitch", "yaw")),
                       ("rates_body_radps", "ATTITUDE", ("rollspeed", "pitchspeed", "yawspeed")))


@dataclass(frozen=True)
class Step:
    """One setpoint step's result.

    :param setpoint_ned_m: the position target to send, None for none (the guard held it back)
    :param yaw_rad: the yaw to send with it (None: leave yaw to the autopilot)
    :param offset_ned_m: the setpoint's offset from the leg target (the guard's rate limit's memory)
    :param observation: the policy's observation (None without a policy, or when it could not be built)
    :param action: the policy's action (None likewise)
    :param events: policy and guard reports, in order (each a repeating report)
    :param guarded: the guard intervened
    :param breach: '' or why the vehicle left the leg's corridor (the flight ends with a brake)
    :param previous_action: the action contract v2 sees at the next step
    :param inference_us: the policy's inference time (None when it did not act)
    """

    setpoint_ned_m: np.ndarray | None
    yaw_rad: float | None
    offset_ned_m: np.ndarray | None
    observation: np.ndarray | None
    action: np.ndarray | None
    events: tuple[str, ...]
    guarded: bool
    breach: str
    previous_action: np.ndarray
    inference_us: float | None


def step(contract: Contract, policy: NumpyPolicy | None, t: Telemetry, legs: Sequence[Leg], leg: Leg,
         limits: GuardLimits, prev_offset: np.ndarray | None, dt_s: float, yaw_hold_rad: float | None,
         previous_action: np.ndarray) -> Step:
    """Observation (telemetry, leg plan) → policy (None: the plain leg target) → guard. A policy that raises or
    returns non-finite numbers, or non-finite observation inputs, fly the plain leg target and are reported."""
    target = leg.target_ned_m
    obs = action = None
    inference_us = None
    events: list[str] = []
    candidate = target
    if policy is not None:
        try:
            bad = non_finite_inputs(t)
            if bad:  # a failed estimate: the observation is not built, and the input named
                raise ValueError(f"non-finite observation input {', '.join(bad)}")
            t0 = time.perf_counter()
            obs = leg_plan_observation(contract, t, legs, leg, previous_action)
            previous_action = np.zeros(ACTION_SIZE)  # unless the policy's action flies (below)
            action = policy.act(obs)
            inference_us = (time.perf_counter() - t0) * 1e6
            if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(action))):
                raise ValueError(f"non-finite {'observation' if not np.all(np.isfinite(obs)) else 'action'}")
            candidate = setpoint_from_action(target, action, contract)
            previous_action = np.clip(np.asarray(action, float).reshape(ACTION_SIZE), -1.0, 1.0)
        except Exception as exc:
            events.append(f"policy failed ({type(exc).__name__}: {exc}): flying the plain leg target")
            candidate = target
    verdict = guard_setpoint(candidate, leg.start_ned_m, target, t.position_ned_m, prev_offset, dt_s, limits,
                             yaw_rad=yaw_hold_rad)
    return Step(setpoint_ned_m=verdict.setpoint_ned_m, yaw_rad=verdict.yaw_rad, offset_ned_m=verdict.offset_ned_m,
                observation=obs, action=action, events=(*events, *verdict.events), guarded=bool(verdict.events),
                breach=verdict.events[0] if verdict.brake else "", previous_action=previous_action,
                inference_us=inference_us)


def guard_limits(contract: Contract, settings: FlightSettings, leg: Leg) -> GuardLimits:
    return GuardLimits(max_offset_m=contract.max_offset_m, max_offset_rate_mps=settings.max_offset_rate_mps,
                       corridor_half_width_m=float(leg.corridor_half_width_m))


def non_finite_inputs(t: Telemetry) -> list[str]:
    """The observation inputs that are not finite, named as their MAVLink message fields."""
    bad = []
    for attr, message, names in _OBSERVATION_INPUTS:
        values = getattr(t, attr).tolist()  # plain floats: this runs at every setpoint, on the latency path
        if not all(map(math.isfinite, values)):
            bad += [f"{message} {name}" for name, v in zip(names, values, strict=True) if not math.isfinite(v)]
    return bad


def leg_plan_observation(contract: Contract, telemetry: Telemetry, legs: Sequence[Leg], leg: Leg,
                         previous_action: np.ndarray) -> np.ndarray:
    """The policy's observation from telemetry (LOCAL_POSITION_NED, ATTITUDE) and the leg plan: the leg flown and
    the one after it (contract v2's preview; none after the plan's last leg)."""
    nxt = legs[leg.index + 1].target_ned_m if leg.index + 1 < len(legs) else None
    return contract_observation(contract, telemetry.position_ned_m, telemetry.velocity_ned_mps, telemetry.euler_rad,
                                telemetry.rates_body_radps, leg.start_ned_m, leg.target_ned_m, nxt, previous_action)


def yaw_to_hold(t: Telemetry, legs: Sequence[Leg]) -> tuple[float, str]:
    """The yaw this flight's setpoints hold: the vehicle's as the legs begin, and '' — or, for a non-finite
    ATTITUDE yaw (a failed attitude estimate, which would ride on every setpoint, and ArduPilot stops on a NaN
    target), the latest finite yaw heard instead, else the first leg's heading, and the report saying so."""
    yaw = float(t.euler_rad[2])
    if math.isfinite(yaw):
        return yaw, ""
    if t.last_finite_yaw_rx:
        held, what = t.last_finite_yaw_rad, f"the latest finite yaw, {t.age_s(t.last_finite_yaw_rx):.1f} s old"
    else:
        held, what = 0.0, "north: no finite yaw heard, no leg with a heading"
        for leg in legs:
            d = np.asarray(leg.target_ned_m, float) - np.asarray(leg.start_ned_m, float)
            if math.hypot(d[0], d[1]) > 1e-3:
                held, what = math.atan2(d[1], d[0]), f"the heading of leg {leg.index + 1} (no finite yaw heard)"
                break
    return held, f"ATTITUDE yaw is {yaw} as the legs begin: holding yaw {held:.3f} rad, {what}"
