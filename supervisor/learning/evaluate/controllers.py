"""The controllers an evaluation flies: a policy file, PID-only (also slowed: what flying slower alone buys)
and the hand-written references; baselines are compared with, not judged by the goal."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from sim_bridge.params import validate
from supervisor.learning.fly import Controller, pid_only
from supervisor.policy import Contract, NumpyPolicy

REFERENCE_PREFIX = "ref-"
SLOW_PID_PREFIX = "pid@"  # PID-only flown at a lower WPNAV_SPEED: what slowing down alone buys


def is_baseline(name: str) -> bool:
    """PID-only, a slowed PID-only or a hand-written reference: compared with, not judged by the goal."""
    return name == "pid" or name.startswith((SLOW_PID_PREFIX, REFERENCE_PREFIX))


@dataclass
class NamedController:
    name: str
    act: Controller
    contract: Contract
    params: dict[str, float] = field(default_factory=dict)


def controller_from_policy(path: str | Path) -> NamedController:
    policy = NumpyPolicy.load(path)
    return NamedController(Path(path).stem, policy.act, policy.contract, dict(policy.metadata.gains))


def baseline_kind(name: str) -> str:
    return "Hand-written reference" if name.startswith(REFERENCE_PREFIX) else "Slowed PID-only baseline"


def pid_controller(contract: Contract, params: dict[str, float], speed_mps: float | None = None) -> NamedController:
    """PID-only (action 0) on the given gains; with ``speed_mps``, flown with WPNAV_SPEED lowered to it and named
    ``pid@SPEED``."""
    if speed_mps is None:
        return NamedController("pid", pid_only, contract, dict(params))
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"slowed baseline speed {speed_mps!r} m/s (expected > 0)")
    slowed = {**params, "WPNAV_SPEED": 100.0 * speed_mps}
    validate({"WPNAV_SPEED": slowed["WPNAV_SPEED"]})  # raises with ArduPilot's range on a speed out of it
    return NamedController(f"{SLOW_PID_PREFIX}{speed_mps:g}", pid_only, contract, slowed)


def reference_named(name: str, box_m: float, params: dict[str, float],
                    scaling_factor: float | None = None, lookahead_m: float | None = None) -> NamedController:
    """A hand-written reference supervisor (supervisor.learning.reference) with the paper's contract
    (scaling factor 0.12 unless given) for the box, on the given autopilot gains; named ``ref-NAME``, or
    ``ref-NAME@L`` with a lookahead of L m instead of its default (a point of the reference's time-deviation
    curve: a longer lookahead flies faster and farther from the path)."""
    from supervisor.learning.reference import reference_controller

    if lookahead_m is not None and not (math.isfinite(lookahead_m) and lookahead_m > 0):
        raise ValueError(f"reference lookahead {lookahead_m!r} m (expected > 0)")
    kw = {} if scaling_factor is None else {"scaling_factor": scaling_factor}
    contract = Contract.with_box(box_m, **kw)
    ctl = reference_controller(name, contract)
    label = f"{REFERENCE_PREFIX}{name}"
    if lookahead_m is not None:
        ctl = replace(ctl, lookahead_m=float(lookahead_m))
        label += f"@{lookahead_m:g}"
    return NamedController(label, ctl, contract, dict(params))
