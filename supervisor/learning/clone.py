"""`supervisor clone`: a contract v2 actor taught by a teacher it can see the reason for (behaviour cloning with
DAgger, Ross et al. 2011): the teacher is a v1 policy's horizontal action plus what only the leg's line and the
next leg tell (SlopedTeacher: the slope feed-forward, the pass-through, the corner lead, cross-track feedback).

Why: every training path was flat, and the Langley path's deviation is 93 % vertical. On a sloped leg ArduPilot
shapes the vertical and the horizontal move to the leg's end separately; the vertical, the shorter and the
faster, is done first, so the vehicle flies above a climbing leg's line (below a descending one's) by up to
0.75 m. A v1 policy cannot tell (it sees only the target); a v2 one sees the leg's direction and the distance to
go. The slope feed-forward sets the setpoint's height to the line's ``slope_lookahead_m`` beyond the vehicle's
projection onto the leg (zero on a flat leg and on the steep climb of an approach).

DAgger: round 0 flies the teacher, every later round the student of the round before; every observation flown is
labelled with the teacher's action and kept; the student (initialised as the v1 policy widened) is fitted to all
of them by Adam on the squared action error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.learning.common.actor import (
    actor_mlp,
    load_actor,
    mlp_policy,
    policy_weights,
    set_actor_weights,
    starting_policy,
)
from supervisor.learning.common.model_file import model_output, save_with_metadata
from supervisor.learning.common.paths import PathSettings, random_paths
from supervisor.learning.common.settings import run_metadata
from supervisor.learning.fly import fly
from supervisor.learning.reference import line_lead_offset_m
from supervisor.learning.td3 import FLIGHT_GUSTS_RMS_N, FLIGHT_MAX_TURN_DEG, FLIGHT_MIN_LEG_M, FLIGHT_WIND
from supervisor.observation import observation_names, scale_observation, unscale_observation
from supervisor.policy import Contract, NumpyPolicy

PASS_SHARPNESS = 16  # SlopedTeacher's pass-through: cos(turn)^16 is 1 straight on, 0.5 at 17 deg, 0.1 at 30 deg
CORNER_RAMP_RAD = (math.radians(20.0), math.radians(80.0))  # SlopedTeacher's corner lead: none below, all above


class SlopedTeacher:
    """A v1 policy's horizontal action plus the line's and the next leg's corrections (module docstring), for ``fly``.

    :param policy: the v1 policy (sees the first 12 values of the v2 observation, the paper's, scaled alike)
    :param contract: the v2 contract flown (its max offset scales the offsets in m into action units)
    :param slope_lookahead_m: the setpoint's height is the line's this far beyond the vehicle's projection
    :param max_grade: no feed-forward on a leg steeper than this (rise over run): a climb or descent to a
        waypoint's height (the approach from wherever the vehicle is), not a path's slope to hold
    :param pass_through: the setpoint is put this far (in action units, along the leg) ahead when the next leg
        goes on in the leg's direction, times cos(turn)^PASS_SHARPNESS: where the planner split a long line
        into legs, the autopilot would otherwise slow down towards every leg's end (the v1 policy, which sees
        only its target, slows down more); nothing at a turn
    :param corner_lead: over the last ``corner_distance_m`` of a leg that ends in a turn, the setpoint leads up to
        this far (action units) along the next leg, ramped in with the distance to go and weighted by the turn
        (linear in its angle over CORNER_RAMP_RAD: nothing up to 20 deg, all from 80 deg): the turn begins before
        the capture sphere, as ArduPilot's own corner blending does, instead of braking to the waypoint
    :param corner_distance_m: where the corner lead begins, m before the leg's end
    :param cross_track_gain: the horizontal setpoint is also shifted back across the leg's line by this times the
        vehicle's horizontal cross-track offset c (m per m) near the line: the line only a v2 policy sees
    :param cross_track_limit_m: the largest such shift, m: K e / (1 + K |e| / limit) for gain K. Stiff on the few
        centimetres a steady wind leaves, gentle on the capture sphere's 0.6 m at a leg's start, where a linear gain
        as stiff cuts the corner (inf: linear)
    :param cross_track_damping_s: the offset fed back is e = c + D dc/dt, the horizontal cross-track offset c plus
        this times its rate (the vehicle's velocity across the line): the shift leans against the vehicle's
        drift across the new leg's line after a turn before the offset has grown, instead of after
    :param corner_brake: in strong wind, before a turn, the setpoint is pulled back along the leg by up to this
        (action units), over the last ``corner_brake_distance_m`` in a hump that is zero at both ends (never short
        of the capture sphere: the vehicle always reaches the waypoint), weighted by the turn as the corner lead
        and by the wind load: a vehicle leaning more than ``corner_brake_lean`` of ANGLE_MAX (its steady lean is
        the wind's) has little tilt left to turn with and slows down for the corner instead of overshooting it
    :param corner_brake_distance_m: where the brake begins, m before the leg's end
    :param corner_brake_lean: the fraction of ANGLE_MAX's tangent above which the brake comes in, fully at 1
    :param angle_max_rad: the autopilot's ANGLE_MAX (the wind load's scale)
    :param policy_vertical: keep the v1 policy's own vertical action under the feed-forward. Off by default: the
        v1 policies learnt their vertical action on flat single legs, and without it the teacher keeps closer
        to the path on every scenario (the results notes)
    """

    needs_leg = True  # fly() passes start, target, position and velocity (NED)

    def __init__(self, policy: NumpyPolicy, contract: Contract, slope_lookahead_m: float,
                 max_grade: float = math.inf, pass_through: float = 0.0, corner_lead: float = 0.0,
                 corner_distance_m: float = 2.0, cross_track_gain: float = 0.0,
                 cross_track_limit_m: float = math.inf, cross_track_damping_s: float = 0.0,
                 corner_brake: float = 0.0, corner_brake_distance_m: float = 4.0, corner_brake_lean: float = 0.8,
                 angle_max_rad: float = math.radians(15.0), policy_vertical: bool = False) -> None:
        self.policy = policy
        self.contract = contract
        self.lookahead_m = slope_lookahead_m
        self.max_grade = max_grade
        self.pass_through = pass_through
        self.corner_lead, self.corner_distance_m = corner_lead, corner_distance_m
        self.cross_track_gain, self.cross_track_limit_m = cross_track_gain, cross_track_limit_m
        self.cross_track_damping_s = cross_track_damping_s
        self.corner_brake, self.corner_brake_distance_m = corner_brake, corner_brake_distance_m
        self.corner_brake_lean, self.tan_angle_max = corner_brake_lean, math.tan(angle_max_rad)
        self.policy_vertical = policy_vertical
        self.n_shared = policy.contract.observation_size
        self._rescale = not (np.array_equal(contract.obs_low[:self.n_shared], policy.contract.obs_low)
                             and np.array_equal(contract.obs_high[:self.n_shared], policy.contract.obs_high))
        names = observation_names(contract.version)
        self._leg_dir = [names.index(f"leg_dir_{a}") for a in "ned"]
        self._next_dir = [names.index(f"next_dir_{a}") for a in "ned"]
        self._to_go = names.index("along_to_go_m")
        self._cross_track = [names.index(f"cross_track_{a}_m") for a in "ne"]
        self._roll, self._pitch = names.index("roll_rad"), names.index("pitch_rad")

    def __call__(self, observation: np.ndarray, start_ned_m: np.ndarray, target_ned_m: np.ndarray,
                 position_ned_m: np.ndarray, velocity_ned_mps: np.ndarray) -> np.ndarray:
        corrected = self.pass_through > 0 or self.corner_lead > 0 or self.cross_track_gain > 0 \
            or self.corner_brake > 0
        raw = unscale_observation(observation, self.contract) if corrected or self._rescale else None
        shared = np.asarray(observation)[:, :self.n_shared]
        if self._rescale:  # the v1 policy sees its inputs scaled as it was trained
            shared = scale_observation(raw[:, :self.n_shared], self.policy.contract)
        action = np.array(self.policy.act(shared), dtype=float)
        # only the vertical part of ref-line's lead along the line: zero on a level leg
        lead, _ = line_lead_offset_m(start_ned_m, target_ned_m, position_ned_m, self.lookahead_m)
        leg = np.asarray(target_ned_m, float) - np.asarray(start_ned_m, float)
        on_slope = np.abs(leg[:, 2]) <= self.max_grade * np.linalg.norm(leg[:, :2], axis=-1)
        own = action[:, 2] if self.policy_vertical else 0.0
        action[:, 2] = np.clip(own + np.where(on_slope, lead[:, 2], 0.0) / self.contract.max_offset_m, -1.0, 1.0)
        if corrected:
            unit, following = raw[:, self._leg_dir], raw[:, self._next_dir]  # zeros after the last leg
            cos_turn = np.sum(unit * following, axis=-1, keepdims=True)
            straight = np.clip(cos_turn, 0.0, 1.0) ** PASS_SHARPNESS
            low, high = CORNER_RAMP_RAD
            turn = np.arccos(np.clip(cos_turn, -1.0, 1.0))
            turning = np.clip((turn - low) / (high - low), 0.0, 1.0) * np.any(following != 0.0, axis=-1, keepdims=True)

            def ramp_in(distance_m: float) -> np.ndarray:  # 0 at distance_m before the leg's end, 1 at it
                return np.clip(1.0 - raw[:, [self._to_go]] / distance_m, 0.0, 1.0)

            shift = self.pass_through * straight * unit \
                + self.corner_lead * turning * ramp_in(self.corner_distance_m) * following
            if self.corner_brake > 0:
                near_brake = ramp_in(self.corner_brake_distance_m)
                tan_lean = np.hypot(np.tan(raw[:, [self._roll]]), np.tan(raw[:, [self._pitch]]))
                load = np.clip((tan_lean / self.tan_angle_max - self.corner_brake_lean)
                               / (1.0 - self.corner_brake_lean), 0.0, 1.0)
                shift -= self.corner_brake * turning * 4.0 * near_brake * (1.0 - near_brake) * load * unit
            velocity = np.asarray(velocity_ned_mps, float)
            across = velocity - np.sum(velocity * unit, axis=-1, keepdims=True) * unit  # dc/dt for the leg's line
            off_line = raw[:, self._cross_track] + self.cross_track_damping_s * across[:, :2]
            stiffness = 1.0 + self.cross_track_gain * np.linalg.norm(off_line, axis=-1, keepdims=True) \
                / self.cross_track_limit_m
            shift[:, :2] -= self.cross_track_gain * off_line / stiffness / self.contract.max_offset_m
            action = np.clip(action + shift, -1.0, 1.0)
        return action


class _Recorder:
    """Flies the teacher (no student yet) or the student, and keeps every observation with the teacher's label."""

    needs_leg = True

    def __init__(self, teacher: SlopedTeacher, student: NumpyPolicy | None) -> None:
        self.teacher, self.student = teacher, student
        self.observations: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def __call__(self, observation: np.ndarray, *leg: np.ndarray) -> np.ndarray:
        label = self.teacher(observation, *leg)
        self.observations.append(np.array(observation, dtype=np.float32))
        self.labels.append(label.astype(np.float32))
        return label if self.student is None else self.student.act(observation)


@dataclass
class CloneSettings(PathSettings):
    """`supervisor clone` (module docstring); the paths are the flight task's, sloped.

    :param teacher: the v1 policy file whose horizontal actions (plus SlopedTeacher's corrections) are cloned; it
        also starts the student, widened
    :param slope_lookahead_m: the feed-forward's lookahead (SlopedTeacher)
    :param slope_max_grade: no feed-forward on legs steeper than this (SlopedTeacher's max_grade)
    :param pass_through: the teacher's setpoint lead where the next leg goes straight on (SlopedTeacher)
    :param corner_lead: the teacher's setpoint lead along the next leg before a turn (SlopedTeacher)
    :param corner_distance_m: where that lead begins, m before the leg's end
    :param cross_track_gain: the teacher's setpoint shift back across the line per m off it, near it (SlopedTeacher)
    :param cross_track_limit_m: the largest such shift (SlopedTeacher)
    :param cross_track_damping_s: the offset fed back leads by this times its rate (SlopedTeacher)
    :param corner_brake: the teacher's pull back along the leg before a turn in strong wind (SlopedTeacher)
    :param corner_brake_distance_m: where that brake begins, m before the leg's end
    :param corner_brake_lean: the fraction of ANGLE_MAX's tangent above which it comes in (SlopedTeacher)
    :param policy_vertical: the teacher keeps its v1 policy's vertical action (SlopedTeacher)
    :param rounds: DAgger rounds (round 0 flies the teacher)
    :param paths_per_round: random flights per round (6 legs of 2 m to a box, turns to 180 deg, winds 0-20 N
        from any heading with 0-3 N rms gusts, grades up to max_grade)
    :param epochs: passes over the aggregated data after each round
    :param learning_rate: Adam's step
    :param batch_size: observations per gradient step
    :param max_grade: the paths' legs climb or descend by a grade (rise over run) uniform in +-this
    """

    contract_version: int = 2
    wind: str = FLIGHT_WIND
    max_turn_deg: float = FLIGHT_MAX_TURN_DEG
    teacher: str = "supervisor/policies/td3.npz"
    slope_lookahead_m: float = 1.0
    slope_max_grade: float = 0.2
    pass_through: float = 0.7
    corner_lead: float = 0.5
    corner_distance_m: float = 1.25
    cross_track_gain: float = 4.5
    cross_track_limit_m: float = 0.5
    cross_track_damping_s: float = 0.5
    corner_brake: float = 0.0
    corner_brake_distance_m: float = 4.0
    corner_brake_lean: float = 0.8
    policy_vertical: bool = False
    rounds: int = 8
    paths_per_round: int = 256
    epochs: int = 40
    learning_rate: float = 1e-3
    batch_size: int = 1024
    max_grade: float = 0.1

    def __post_init__(self) -> None:
        problems = self._problems()
        if self.contract_version < 2:
            problems.append(f"contract_version={self.contract_version!r} (the student sees the leg: 2 or later)")
        for name in ("rounds", "paths_per_round", "epochs", "batch_size"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}={getattr(self, name)!r} (expected >= 1)")
        for name, lowest in (("slope_lookahead_m", 0.0), ("learning_rate", 1e-12)):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= lowest):
                problems.append(f"{name}={getattr(self, name)!r} (expected a finite number >= {lowest:g})")
        if not (self.slope_max_grade >= 0):  # inf (no limit) allowed, NaN not
            problems.append(f"slope_max_grade={self.slope_max_grade!r} (expected a number >= 0, or inf)")
        for name in ("pass_through", "corner_lead", "corner_brake"):
            if not (math.isfinite(getattr(self, name)) and 0 <= getattr(self, name) <= 1):
                problems.append(f"{name}={getattr(self, name)!r} (expected 0..1, action units)")
        if not (math.isfinite(self.cross_track_gain) and 0 <= self.cross_track_gain <= 10):
            problems.append(f"cross_track_gain={self.cross_track_gain!r} (expected 0..10, m per m)")
        if not (math.isfinite(self.cross_track_damping_s) and 0 <= self.cross_track_damping_s <= 5):
            problems.append(f"cross_track_damping_s={self.cross_track_damping_s!r} (expected 0..5, s)")
        if not (0 <= self.corner_brake_lean < 1):
            problems.append(f"corner_brake_lean={self.corner_brake_lean!r} (expected 0 <= lean < 1, of ANGLE_MAX)")
        if not (self.cross_track_limit_m > 0):  # inf (linear) allowed, NaN not
            problems.append(f"cross_track_limit_m={self.cross_track_limit_m!r} (expected a number > 0, or inf)")
        for name in ("corner_distance_m", "corner_brake_distance_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                problems.append(f"{name}={getattr(self, name)!r} (expected a finite number > 0)")
        if not (math.isfinite(self.max_grade) and 0 <= self.max_grade <= 1):
            problems.append(f"max_grade={self.max_grade!r} (expected 0..1, rise over run)")
        if problems:
            raise ValueError("invalid clone settings: " + "; ".join(problems))
        self._check_wind_and_contract()

    def paths(self, rng: np.random.Generator) -> list[Any]:
        return random_paths(rng, self.paths_per_round, box_m=self.bounding_box_m, wind=self.wind, legs_per_path=6,
                            max_turn_deg=self.max_turn_deg, leg_length_m=(FLIGHT_MIN_LEG_M, self.bounding_box_m),
                            gusts_rms_n=FLIGHT_GUSTS_RMS_N, max_grade=self.max_grade)


@dataclass
class CloneResult:
    model_path: Path
    wall_s: float
    rounds: list[dict[str, float]]  # per round: samples kept, the student's fitted error, its flown deviation


def _fit(net: Any, observations: np.ndarray, labels: np.ndarray, settings: CloneSettings,
         rng: np.random.Generator) -> float:
    """Adam on the squared error of the clipped action for ``epochs`` passes; returns the final mean error."""
    import torch

    x, y = torch.as_tensor(observations), torch.as_tensor(labels)
    optimiser = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    for _ in range(settings.epochs):
        order = torch.as_tensor(rng.permutation(len(x)))
        for k in range(0, len(x), settings.batch_size):
            idx = order[k:k + settings.batch_size]
            loss = torch.mean((torch.clamp(net(x[idx]), -1.0, 1.0) - y[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        return float(torch.mean((torch.clamp(net(x), -1.0, 1.0) - y) ** 2))


def clone(settings: CloneSettings, output: str | Path, *, command: str = "",
          progress: Callable[[dict[str, float]], None] | None = None) -> CloneResult:
    """Run DAgger and save ``output`` (.zip, an SB3 PPO model holding the student actor and the metadata)."""
    import torch

    from supervisor.learning import interrupt
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    torch.set_num_threads(1)
    torch.manual_seed(settings.seed)
    output = model_output(output)
    config = settings.episode_config()
    contract = config.contract
    start = starting_policy(settings.teacher, contract, settings.net_width)
    teacher = SlopedTeacher(NumpyPolicy.load(settings.teacher), contract, settings.slope_lookahead_m,
                            settings.slope_max_grade, settings.pass_through, settings.corner_lead,
                            settings.corner_distance_m, settings.cross_track_gain, settings.cross_track_limit_m,
                            settings.cross_track_damping_s, settings.corner_brake, settings.corner_brake_distance_m,
                            settings.corner_brake_lean, settings.angle_max_rad(), settings.policy_vertical)
    net = actor_mlp(settings.net_width, contract.observation_size)[:-1]  # unclipped: _fit clips in its loss
    load_actor(net, start)
    rng = np.random.default_rng([settings.seed, 3])
    observations: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    rows: list[dict[str, float]] = []
    student: NumpyPolicy | None = None
    t0 = time.perf_counter()
    for r in range(settings.rounds):
        interrupt.check()
        recorder = _Recorder(teacher, student)
        flown = fly(settings.paths(np.random.default_rng([settings.seed, 4, r])), recorder, config, seed=settings.seed)
        deviation = np.array([f.path_deviation_mean_m for f in flown])
        # a flight that never reached its first waypoint has no path deviation: counted apart
        mean_deviation = float(np.nanmean(deviation)) if np.isfinite(deviation).any() else math.nan
        observations += recorder.observations
        labels += recorder.labels
        error = _fit(net, np.concatenate(observations), np.concatenate(labels), settings, rng)
        student = mlp_policy(net, start.metadata)
        rows.append({"round": r, "samples": float(sum(len(o) for o in observations)), "fit_mse": error,
                     "flown": "teacher" if r == 0 else "student",  # type: ignore[dict-item]
                     "flown_path_deviation_m": mean_deviation,
                     "flown_incomplete": float(sum(not f.completed for f in flown)),
                     "wall_s": time.perf_counter() - t0})
        if progress:
            progress(rows[-1])
    assert student is not None
    env = BatchedWaypointVecEnv(1, config, seed=settings.seed)
    model = settings.ppo_model(env)
    set_actor_weights(model, policy_weights(student))
    wall = time.perf_counter() - t0
    save_with_metadata(model, output, run_metadata(settings, env.legs.sim.params, command, algorithm="clone",
                                                   train_wall_s=wall, train_timesteps=None, rounds=rows))
    return CloneResult(output, wall, rows)
