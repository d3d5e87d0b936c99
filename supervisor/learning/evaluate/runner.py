"""evaluate(): every condition flown by every controller, one batch per (scenario, controller), on identical
seeds; an interrupted evaluation hands back the scenarios every controller has flown."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sim_bridge.params import default_params
from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.evaluate.controllers import NamedController
from supervisor.learning.evaluate.scenarios import Condition, mismatched_airframe
from supervisor.learning.fly import RunResult, fly
from supervisor.learning.reward import RewardConfig

CAPTURE_TRANSIENT_M = 1.0  # fly()'s capture transient: the first metre of every leg after a waypoint


@dataclass
class Evaluation:
    controllers: list[str]
    conditions: list[Condition]
    results: dict[tuple[int, str], list[RunResult]]  # (condition index, controller) -> runs
    wall_s: float
    seed: int
    scaling_factors: dict[str, float]  # controller -> its contract's scaling factor


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during evaluate(): ``partial`` holds the scenarios flown by every controller (None if
    none was), so that the caller can keep them."""

    def __init__(self, partial: Evaluation | None) -> None:
        super().__init__()
        self.partial = partial


def evaluate(controllers: Sequence[NamedController], conditions: Sequence[Condition], seed: int = 0,
             progress: Callable[[str], None] | None = None, airframe: str | None = None) -> Evaluation:
    """Fly every condition with every controller; all runs of one (scenario, controller) in one batch.

    :param airframe: the simulated vehicle's airframe file (sim_bridge/airframes/*.yaml); None: the T-18

    :raises EvaluationInterrupted: on Ctrl-C / SIGTERM, with the scenarios completed so far
    """
    if not controllers:
        raise ValueError("nothing to evaluate: give at least one controller")
    # controllers may differ in scaling factor or steps_u (each flies its own contract) but not in the box:
    # the box sizes the scenarios' starts and the reward
    box_m = controllers[0].contract.bounding_box_m
    for c in controllers[1:]:
        if not math.isclose(c.contract.bounding_box_m, box_m):
            raise ValueError(f"controller {c.name} has a {c.contract.bounding_box_m} m bounding box, "
                             f"{controllers[0].name} {box_m} m: evaluate them separately")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise ValueError(f"controller names must differ (got {', '.join(names)})")
    reward = RewardConfig(bounding_box_m=box_m)
    # one yardstick for every controller's time: the kinematic minimum at the first controller's speed and
    # acceleration limits (a slowed baseline is slower against it, not "as fast" against its own)
    limits = {**default_params(), **controllers[0].params}
    v_max, a_max = limits["WPNAV_SPEED"] / 100.0, limits["WPNAV_ACCEL"] / 100.0
    t0 = time.perf_counter()
    results: dict[tuple[int, str], list[RunResult]] = {}
    by_scenario: dict[str, list[int]] = {}
    for i, cond in enumerate(conditions):
        by_scenario.setdefault(cond.scenario, []).append(i)
    done: list[str] = []  # scenarios flown by every controller
    try:
        for scenario, idxs in by_scenario.items():
            runs = [r for i in idxs for r in conditions[i].runs]
            mismatches = {conditions[i].mismatch for i in idxs}
            if len(mismatches) > 1:  # one simulator per (scenario, controller): one vehicle model
                raise ValueError(f"scenario {scenario}: its conditions fly different vehicle models")
            mismatch = mismatches.pop()
            vehicle = mismatched_airframe(airframe, *mismatch) if mismatch else airframe
            for ctl in controllers:
                cfg = EpisodeConfig(contract=ctl.contract, reward=reward, params=dict(ctl.params), airframe=vehicle)
                t1 = time.perf_counter()
                flown = fly(runs, ctl.act, cfg, seed=seed, v_max_mps=v_max, a_max_mpss=a_max,
                            capture_transient_m=CAPTURE_TRANSIENT_M)
                k = 0
                for i in idxs:
                    results[(i, ctl.name)] = flown[k:k + len(conditions[i].runs)]
                    k += len(conditions[i].runs)
                if ctl is controllers[-1]:
                    done.append(scenario)  # before its progress line: once that is out, the scenario is kept
                if progress:
                    progress(f"{scenario:8s} {ctl.name:14s} {len(runs):4d} runs in {time.perf_counter() - t1:6.1f} s")
    except KeyboardInterrupt:
        kept = [i for i, c in enumerate(conditions) if c.scenario in done]
        partial = Evaluation([c.name for c in controllers], [conditions[i] for i in kept],
                             {(j, c.name): results[(i, c.name)] for j, i in enumerate(kept) for c in controllers},
                             time.perf_counter() - t0, seed, {c.name: c.contract.scaling_factor for c in controllers})
        raise EvaluationInterrupted(partial if kept else None) from None
    return Evaluation([c.name for c in controllers], list(conditions), results, time.perf_counter() - t0, seed,
                      {c.name: c.contract.scaling_factor for c in controllers})
