"""N supervised legs on one batched simulator: the engine under the gymnasium env, the SB3 VecEnv and evaluation.

Every vehicle i of one ``BatchSim(n)`` flies its own leg (start -> target). A policy action is taken at the
leg's start and then every ``steps_u`` physics steps, through the shared contract (``supervisor.policy``):
observation = ``contract_observation(state, leg, next leg, previous action)``, setpoint =
``setpoint_from_action(target, a)``, held in between. Termination (reached / tipped / out of bounds / timeout)
is checked every physics step, so a fast vehicle cannot fly through the 0.635 m capture sphere between two
actions; an RL step that ends inside its hold is closed at that instant (its time term is the time actually flown).

The autopilot is never reset here: chaining legs (``begin`` on a vehicle that is flying) keeps every
integrator, as a real ArduPilot does when the supervisor moves on to the next waypoint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sim_bridge.core import BatchSim
from supervisor.learning.reward import (
    Outcome,
    RewardConfig,
    StepTerms,
    classify,
    cross_track_error_m,
    path_distance_m,
    segment_distance_m,
    step_terms,
    terminal_reward,
    unit_vectors,
)
from supervisor.learning.wind import WindSpec
from supervisor.policy import Contract, contract_observation, setpoint_from_action

# Training legs fly to a target this high (NED z = -50 m) so that a start anywhere in the box, and the
# out-of-bounds margin below it, stay clear of the ground (z = 0). The policy only sees target-relative
# positions, so the altitude is invisible to it.
TRAINING_TARGET_NED_M = np.array([0.0, 0.0, -50.0])

START_KINDS = ("box", "corner", "mixed", "chain")  # EpisodeConfig.start
# corner starts: the leg's length as a fraction of the box (the square's 10 m sides are 0.5 of the 20 m box)
CORNER_LENGTH_FRACTION = (0.25, 0.6)


@dataclass(frozen=True)
class EpisodeConfig:
    """What a training/evaluation episode (one leg) is.

    :param contract: the policy contract (box, scaling factor, steps_u, observation bounds)
    :param reward: terminal conditions and rewards; its box must equal the contract's
    :param wind: wind conditions drawn per episode
    :param start_speed_mps: initial velocity uniform in +-this per axis (NED)
    :param start_yaw_rad: initial yaw uniform in +-this (0: always facing north, as in the paper)
    :param params: ArduPilot-named autopilot parameters overriding the simulator defaults
    :param check_every: physics steps between termination checks (1 = every step; must divide steps_u)
    :param keep_autopilot_state: False (the paper): every episode starts with the autopilot's integrators
        and filters zeroed. True: the teleport to the next start keeps them, so a policy trains against an
        autopilot that has already trimmed out the wind, as in a mission's later legs and in real flight
        (a vehicle hovers in the wind before its mission starts).
    :param start: the start distribution. "box" (the paper): position uniform in +-box/2 per axis around
        the target, velocity uniform in +-start_speed_mps per axis. "corner" (chained legs of a flat path):
        the leg is horizontal, from a virtual previous waypoint 0.25-0.6 box away in a random direction; the
        vehicle has just captured that waypoint (inside the capture sphere, on the side it came from),
        flying along the previous leg, which meets the new one at a turn angle uniform in +-max_turn_deg,
        at a speed uniform in [0, 2 * start_speed_mps]. "mixed": each episode draws box or corner with
        probability 1/2. "chain": an episode is chain_legs legs of a random flat path, the first from a
        corner start; reaching a leg's target (its +box*20 bonus paid) begins the next leg from there, turned
        by up to max_turn_deg, without ending the episode, so arriving fast pays for the next leg's overshoot.
    :param max_turn_deg: corner and chain starts: the largest turn between the previous leg and the new one
    :param chain_legs: legs per episode with start="chain" (4: the square's)
    :param leg_length_m: corner and chain starts: each leg's length uniform in (lo, hi) m; None: 0.25-0.6 box
        (CORNER_LENGTH_FRACTION). The flight task (`supervisor td3 --task flight`): 2 m to a whole box
    :param gusts_rms_n_range: gusts (rms N, the simulator's turbulence) uniform in (lo, hi) per episode; None: the
        wind spec's fixed gusts_rms_n
    :param wind_change_s: the wind of an episode changes once, to a new draw from ``wind``, at a time uniform in
        (lo, hi) s of the episode's flight (BatchedWaypointVecEnv; an episode ending first keeps its wind); None:
        one wind per episode
    :param airframe: the simulated vehicle's airframe file (sim_bridge/airframes/*.yaml) or a mapping of its fields
        (sim_bridge.airframe.scaled_airframe: a heavier vehicle, slower motors); None: the T-18
    :param max_grade: chain starts: each leg after the first climbs or descends by a grade (rise over run)
        uniform in +-this, the way a mission's waypoints change altitude (Langley's 15 m over 315 m is 0.048);
        0: flat legs (and the draws of a seed exactly as before this setting)
    """

    contract: Contract = field(default_factory=Contract)
    reward: RewardConfig = field(default_factory=RewardConfig)
    wind: WindSpec = field(default_factory=lambda: WindSpec.parse("0"))
    start_speed_mps: float = 1.5
    start_yaw_rad: float = 0.0
    params: Mapping[str, float] = field(default_factory=dict)
    check_every: int = 1
    keep_autopilot_state: bool = False
    start: str = "box"
    max_turn_deg: float = 180.0
    chain_legs: int = 4
    airframe: str | Mapping[str, object] | None = None
    leg_length_m: tuple[float, float] | None = None
    gusts_rms_n_range: tuple[float, float] | None = None
    wind_change_s: tuple[float, float] | None = None
    max_grade: float = 0.0

    def __post_init__(self) -> None:
        for name, lowest in (("leg_length_m", 0.0), ("gusts_rms_n_range", 0.0), ("wind_change_s", 0.0)):
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = (float(v) for v in value)
            if not (math.isfinite(lo) and math.isfinite(hi) and lowest <= lo <= hi) or (name == "leg_length_m"
                                                                                        and lo <= 0):
                raise ValueError(f"{name}={value!r}: expected (lo, hi) with {lowest:g} <= lo <= hi, finite"
                                 + (" and lo > 0" if name == "leg_length_m" else ""))
        if self.chain_legs < 1:
            raise ValueError(f"chain_legs={self.chain_legs!r}: expected >= 1")
        if self.start not in START_KINDS:
            raise ValueError(f"start={self.start!r}: expected one of {', '.join(START_KINDS)}")
        if not (math.isfinite(self.max_turn_deg) and 0 <= self.max_turn_deg <= 180):
            raise ValueError(f"max_turn_deg={self.max_turn_deg!r}: expected 0..180")
        if not (math.isfinite(self.max_grade) and 0 <= self.max_grade <= 1):
            raise ValueError(f"max_grade={self.max_grade!r}: expected 0..1 (rise over run)")
        if not math.isclose(self.reward.bounding_box_m, self.contract.bounding_box_m):
            raise ValueError(
                f"reward box {self.reward.bounding_box_m} m != contract box {self.contract.bounding_box_m} m"
            )
        if self.check_every < 1 or self.contract.steps_u % self.check_every:
            raise ValueError(f"check_every={self.check_every} must be >= 1 and divide steps_u={self.contract.steps_u}")
        if not (math.isfinite(self.start_speed_mps) and self.start_speed_mps >= 0):
            raise ValueError(f"start_speed_mps={self.start_speed_mps!r}: expected >= 0")

    def with_(self, **kw: Any) -> EpisodeConfig:
        return replace(self, **kw)


def _horizontal(bearing_rad: np.ndarray) -> np.ndarray:
    """Unit vectors (k, 3) in the horizontal plane, bearing measured from north towards east."""
    return np.stack([np.cos(bearing_rad), np.sin(bearing_rad), np.zeros_like(bearing_rad)], axis=-1)


CHAIN_ALTITUDE_BAND_M = 20.0  # sloped chains stay within this of TRAINING_TARGET_NED_M's altitude


def chain_steps(rng: np.random.Generator, start_ned_m: np.ndarray, bearing_rad: np.ndarray, length_m: np.ndarray,
                max_grade: float) -> np.ndarray:
    """The (k, 3) steps from ``start_ned_m`` to the next chain targets: ``length_m`` along ``bearing_rad``
    horizontally and, with ``max_grade`` > 0, a climb or descent of a grade uniform in +-max_grade (turned
    back towards TRAINING_TARGET_NED_M's altitude where it would leave CHAIN_ALTITUDE_BAND_M of it)."""
    step = length_m[:, None] * _horizontal(bearing_rad)
    if max_grade > 0:  # drawn only then: flat chains keep the draws they had
        rise = length_m * rng.uniform(-max_grade, max_grade, size=len(length_m))
        leaves = np.abs(start_ned_m[:, 2] + rise - TRAINING_TARGET_NED_M[2]) > CHAIN_ALTITUDE_BAND_M
        step[:, 2] = np.where(leaves, -rise, rise)
    return step


def leg_lengths_m(rng: np.random.Generator, k: int, box_m: float,
                  leg_length_m: tuple[float, float] | None = None) -> np.ndarray:
    """k leg lengths of corner and chain starts: uniform in ``leg_length_m`` (m), or in CORNER_LENGTH_FRACTION
    of the box when None."""
    if leg_length_m is None:
        return box_m * rng.uniform(*CORNER_LENGTH_FRACTION, size=k)
    return rng.uniform(*leg_length_m, size=k)


def corner_starts(rng: np.random.Generator, k: int, box_m: float, start_speed_mps: float,
                  max_turn_deg: float = 180.0, reach_radius_m: float = 0.635,
                  leg_length_m: tuple[float, float] | None = None) -> tuple[np.ndarray, ...]:
    """k "corner" starts (EpisodeConfig.start) for legs to TRAINING_TARGET_NED_M: the leg's start (the
    previous waypoint), the vehicle's position (just captured it) and velocity (along the previous leg),
    each (k, 3). Horizontal: no vertical offset or velocity."""
    length = leg_lengths_m(rng, k, box_m, leg_length_m)
    bearing = rng.uniform(-math.pi, math.pi, size=k)  # direction of the new leg
    turn = np.radians(rng.uniform(-max_turn_deg, max_turn_deg, size=k))
    prev = bearing - turn  # direction the vehicle was flying on the previous leg
    leg_dir = _horizontal(bearing)
    prev_dir = _horizontal(prev)
    leg_start = TRAINING_TARGET_NED_M - length[:, None] * leg_dir
    # captured: inside the sphere, on the side it came from (behind the waypoint along the previous leg)
    lateral = np.stack([-prev_dir[:, 1], prev_dir[:, 0], np.zeros(k)], axis=-1)
    back = rng.uniform(0.0, 1.0, size=k) * reach_radius_m
    side = rng.uniform(-0.5, 0.5, size=k) * np.sqrt(np.maximum(reach_radius_m ** 2 - back ** 2, 0.0))
    position = leg_start - back[:, None] * prev_dir + side[:, None] * lateral
    speed = rng.uniform(0.0, 2.0 * start_speed_mps, size=k)
    return leg_start, position, speed[:, None] * prev_dir


@dataclass
class StepResult:
    """One RL step for the vehicles it concerned (arrays over those vehicles)."""

    observation: np.ndarray  # (k, n) float32: at the step's end, or at the episode's end inside it
    reward: np.ndarray  # (k,)
    outcome: np.ndarray  # (k,) Outcome values
    terms: StepTerms
    terminal: np.ndarray  # (k,) the terminal bonus/penalty included in reward


def _as_mask(idx: Any, n: int) -> np.ndarray:
    if idx is None:
        return np.ones(n, dtype=bool)
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return mask


class LegBatch:
    """N legs flown at once on one BatchSim.

    :param n: number of vehicles
    :param config: episode configuration
    :param seed: seeds the simulator (turbulence) and nothing else; episode draws take an explicit rng
    :param sim: an existing BatchSim of size n to drive (else one is built with config.params)
    """

    def __init__(self, n: int, config: EpisodeConfig, seed: int = 0, sim: BatchSim | None = None) -> None:
        if n < 1:
            raise ValueError(f"n={n}: need at least one vehicle")
        self.n = n
        self.config = config
        self.sim = sim if sim is not None else BatchSim(n, params=dict(config.params), seed=seed,
                                                                airframe=config.airframe)
        if self.sim.n != n:
            raise ValueError(f"simulator holds {self.sim.n} vehicles, expected {n}")
        # the paper tips at 1.5 x its 15 deg ANGLE_MAX; an autopilot allowed to lean further (Copter's 30 deg)
        # is not tipped at a lean it is allowed: the limit follows the simulator's own ANGLE_MAX
        tip_limit_rad = 1.5 * math.radians(self.sim.params["ANGLE_MAX"] / 100.0)
        if tip_limit_rad > config.reward.tip_limit_rad + 1e-9:
            self.config = config = config.with_(reward=replace(config.reward, tip_limit_rad=tip_limit_rad))
        self.dt_s = float(self.sim.dt_s)
        if not math.isclose(self.dt_s, config.contract.dt_s):
            raise ValueError(f"simulator dt {self.dt_s} s differs from the contract's {config.contract.dt_s} s")
        self.start_ned_m = np.zeros((n, 3))
        self.target_ned_m = np.zeros((n, 3))
        self.next_end_ned_m = np.full((n, 3), np.nan)  # contract v2's preview: the next leg's end (NaN: last leg)
        self.previous_start_ned_m = np.full((n, 3), np.nan)  # a chained leg's previous leg's start (NaN: none)
        self.u_hat = np.zeros((n, 3))
        self.elapsed_s = np.zeros(n)
        self.hold_left = np.zeros(n, dtype=np.int64)
        self.outcome = np.full(n, int(Outcome.RUNNING), dtype=np.int64)
        self.episode_return = np.zeros(n)
        self.episode_steps = np.zeros(n, dtype=np.int64)
        self.last_action = np.zeros((n, 3))
        self._boundary_pos = np.zeros((n, 3))
        self._boundary_yaw = np.zeros(n)
        self._boundary_elapsed = np.zeros(n)
        self._end_pos = np.zeros((n, 3))
        self._end_euler = np.zeros((n, 3))
        self._end_obs = np.zeros((n, config.contract.observation_size), dtype=np.float32)
        # False: the paper's per-axis box bound (training). True: a corridor around each leg (chained legs)
        self.corridor_bounds = False
        self._spawned = np.zeros(n, dtype=bool)  # a vehicle's first spawn always starts from a zeroed autopilot
        self.chain_left = np.zeros(n, dtype=np.int64)  # start="chain": legs still to come in the episode
        self.wind_scale = 1.0  # every wind force drawn is scaled by this (a training run's wind curriculum)

    # -- legs ----------------------------------------------------------------------------------------------
    @property
    def running(self) -> np.ndarray:
        return self.outcome == Outcome.RUNNING

    def begin(self, idx: Any, start_ned_m: np.ndarray, target_ned_m: np.ndarray,
              next_end_ned_m: np.ndarray | None = None) -> None:
        """Start a new leg on the selected vehicles from their current state (the autopilot is untouched).
        The first action is due at once. ``next_end_ned_m``: where the leg after this one ends (contract v2's
        preview); None or NaN rows on a last leg."""
        mask = _as_mask(idx, self.n)
        self.start_ned_m[mask] = start_ned_m
        self.target_ned_m[mask] = target_ned_m
        self.next_end_ned_m[mask] = np.nan if next_end_ned_m is None else next_end_ned_m
        self.previous_start_ned_m[mask] = np.nan  # continue_chain sets it
        self.u_hat[mask] = unit_vectors(self.start_ned_m[mask], self.target_ned_m[mask])
        self.elapsed_s[mask] = 0.0
        self.hold_left[mask] = 0
        self.outcome[mask] = Outcome.RUNNING
        self.episode_return[mask] = 0.0
        self.episode_steps[mask] = 0
        self._boundary_pos[mask] = self.sim.position_ned_m[mask]
        self._boundary_yaw[mask] = self.sim.euler_rad[mask, 2]
        self._boundary_elapsed[mask] = 0.0

    def spawn_training(self, idx: Any, rng: np.random.Generator) -> None:
        """Teleport the selected vehicles to a random training start (airborne; the autopilot reset as the
        paper's episodes begin, unless config.keep_autopilot_state), draw their wind, and begin a leg to the
        training target."""
        mask = _as_mask(idx, self.n)
        k = int(mask.sum())
        if k == 0:
            return
        cfg = self.config
        half_box = cfg.contract.bounding_box_m / 2.0
        offset = rng.uniform(-half_box, half_box, size=(k, 3))
        velocity = rng.uniform(-cfg.start_speed_mps, cfg.start_speed_mps, size=(k, 3))
        yaw = rng.uniform(-cfg.start_yaw_rad, cfg.start_yaw_rad, size=k) if cfg.start_yaw_rad > 0 else np.zeros(k)
        force_n, heading_rad = self.draw_winds(rng, k)
        where = np.flatnonzero(mask)
        leg_start = TRAINING_TARGET_NED_M + offset
        position = leg_start.copy()
        if cfg.start != "box":
            corner = rng.random(k) < 0.5 if cfg.start == "mixed" else np.ones(k, dtype=bool)
            leg_start[corner], position[corner], velocity[corner] = corner_starts(
                rng, int(corner.sum()), cfg.contract.bounding_box_m, cfg.start_speed_mps, cfg.max_turn_deg,
                leg_length_m=cfg.leg_length_m)
        self.sim.reset(where, position_ned_m=position, velocity_ned_mps=velocity, yaw_rad=yaw, airborne=True,
                       reset_controller=not (cfg.keep_autopilot_state and self._spawned[where].all()))
        self._spawned[where] = True
        self.sim.set_wind(where, force_n=force_n, from_heading_rad=heading_rad)
        self.last_action[mask] = 0.0  # a new episode: no previous action (contract v2 observes it)
        if cfg.gusts_rms_n_range is not None:
            self.sim.set_turbulence(where, intensity=rng.uniform(*cfg.gusts_rms_n_range, size=k))
        elif cfg.wind.gusts_rms_n > 0:
            self.sim.set_turbulence(where, intensity=cfg.wind.gusts_rms_n)
        self.begin(mask, leg_start, np.broadcast_to(TRAINING_TARGET_NED_M, (k, 3)))
        self.chain_left[mask] = cfg.chain_legs - 1 if cfg.start == "chain" else 0
        if self._previews_chain:
            self._draw_next_ends(mask & (self.chain_left > 0), rng)

    def draw_winds(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        """k winds of the config's spec (force N, from heading rad), their force scaled by ``wind_scale``."""
        force_n, heading_rad = self.config.wind.sample(rng, k)
        return force_n * self.wind_scale, heading_rad

    @property
    def _previews_chain(self) -> bool:
        """start="chain" under contract v2: the next leg is drawn a leg ahead, so the policy sees it coming (v1
        draws it on arrival, as before v2, so v1 episodes stay what they were for a seed)."""
        return self.config.start == "chain" and self.config.contract.version >= 2

    def _chain_targets(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The end of the leg after the current one for the selected vehicles (k, 3): from the current target,
        turned by up to max_turn_deg from the current leg, leg_length_m long (0.25-0.6 box), sloped by up to
        max_grade."""
        cfg = self.config
        prev = np.arctan2(self.u_hat[mask, 1], self.u_hat[mask, 0])
        bearing = prev + np.radians(rng.uniform(-cfg.max_turn_deg, cfg.max_turn_deg, size=int(mask.sum())))
        length = leg_lengths_m(rng, len(bearing), cfg.contract.bounding_box_m, cfg.leg_length_m)
        start = self.target_ned_m[mask]
        return start + chain_steps(rng, start, bearing, length, cfg.max_grade)

    def _draw_next_ends(self, mask: np.ndarray, rng: np.random.Generator) -> None:
        """Contract v2's preview: the selected vehicles' next leg ends, drawn a leg ahead (_chain_targets)."""
        if mask.any():
            self.next_end_ned_m[mask] = self._chain_targets(mask, rng)

    def continue_chain(self, ended: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """start="chain": of the vehicles whose leg just ``ended``, those that reached it with legs to come begin
        the next one (_chain_targets) with the vehicle as it is. Returns the mask of vehicles that continued
        (their episode goes on)."""
        go = np.asarray(ended, bool) & (self.outcome == Outcome.REACHED) & (self.chain_left > 0)
        if not go.any():
            return go
        start = self.target_ned_m[go].copy()
        previous = self.start_ned_m[go].copy()
        if self._previews_chain:  # drawn a leg ahead (and the one after it now)
            self.begin(go, start, self.next_end_ned_m[go].copy())
            self._draw_next_ends(go & (self.chain_left > 1), rng)
        else:
            self.begin(go, start, self._chain_targets(go, rng))
        self.previous_start_ned_m[go] = previous
        self.chain_left[go] -= 1
        return go

    # -- policy interface --------------------------------------------------------------------------------
    def observe(self, idx: Any = None) -> np.ndarray:
        """Scaled observations (k, n) float32 of the selected vehicles, of their legs (the contract's version)."""
        mask = _as_mask(idx, self.n)
        s = self.sim
        return contract_observation(self.config.contract, s.position_ned_m[mask], s.velocity_ned_mps[mask],
                                    s.euler_rad[mask], s.rates_body_radps[mask], self.start_ned_m[mask],
                                    self.target_ned_m[mask], self.next_end_ned_m[mask], self.last_action[mask])

    def apply(self, idx: Any, action: np.ndarray) -> None:
        """Take an action on the selected vehicles: setpoint = target + box * scaling * a, held for steps_u."""
        mask = _as_mask(idx, self.n)
        if not mask.any():
            return
        a = np.clip(np.nan_to_num(np.asarray(action, float), nan=0.0), -1.0, 1.0)
        a = np.broadcast_to(a, (int(mask.sum()), 3))
        self.last_action[mask] = a
        setpoint = setpoint_from_action(self.target_ned_m[mask], a, self.config.contract)
        self.sim.set_target(np.flatnonzero(mask), position_ned_m=setpoint)
        self.hold_left[mask] = self.config.contract.steps_u

    # -- time ----------------------------------------------------------------------------------------------
    def advance(self, n_steps: int = 1) -> np.ndarray:
        """Step the physics n_steps and check the running legs; returns the mask of legs that ended now.
        The state at a leg's end is kept (end position/attitude/observation) for closing its RL step."""
        self.sim.step(n_steps)
        run = self.running
        self.elapsed_s[run] += n_steps * self.dt_s
        self.hold_left[run] -= n_steps
        if not run.any():
            return run
        s = self.sim
        pos = s.position_ned_m
        euler = s.euler_rad
        all_run = bool(run.all())
        err = pos - self.target_ned_m if all_run else pos[run] - self.target_ned_m[run]
        elapsed = self.elapsed_s if all_run else self.elapsed_s[run]
        cfg = self.config.reward
        if not self.corridor_bounds and not self._may_end(err, euler if all_run else euler[run], elapsed, cfg):
            return np.zeros(self.n, dtype=bool)  # the common case, decided with a few reductions
        corridor = segment_distance_m(pos[run], self.start_ned_m[run], self.target_ned_m[run]) \
            if self.corridor_bounds else None
        out = classify(err, euler[run], elapsed, cfg, corridor)
        ended = np.zeros(self.n, dtype=bool)
        ended[run] = out != Outcome.RUNNING
        if ended.any():
            self.outcome[run] = out
            self._end_pos[ended] = pos[ended]
            self._end_euler[ended] = euler[ended]
            self._end_obs[ended] = self.observe(ended)
        return ended

    def step_open(self) -> np.ndarray:
        """Mask of vehicles whose current RL step has simulated time in it (so closing it means something)."""
        return self.elapsed_s > self._boundary_elapsed + 1e-12

    @staticmethod
    def _may_end(err: np.ndarray, euler: np.ndarray, elapsed: np.ndarray, cfg: RewardConfig) -> bool:
        """A cheap necessary condition for classify() to end any leg (per-axis bounds only); False means
        every leg keeps running, so the full classification can be skipped."""
        return bool(np.einsum("ij,ij->i", err, err).min() < cfg.reach_radius_m ** 2
                    or np.abs(err).max() > cfg.bound_m or np.abs(euler[:, :2]).max() > cfg.tip_limit_rad
                    or elapsed.max() > cfg.timeout_s - 1e-9 or not np.isfinite(err).all()
                    or not np.isfinite(euler[:, :2]).all())

    def close_steps(self, idx: Any) -> StepResult:
        """Close the current RL step of the selected vehicles: reward from the last boundary to now (or to
        the leg's end), the terminal reward for legs that ended; then the boundary moves here."""
        mask = _as_mask(idx, self.n)
        ended = mask & ~self.running
        pos_now = self.sim.position_ned_m
        yaw_now = self.sim.euler_rad[:, 2]
        pos1 = np.where(ended[:, None], self._end_pos, pos_now)[mask]
        yaw1 = np.where(ended, self._end_euler[:, 2], yaw_now)[mask]
        step_time = self.elapsed_s[mask] - self._boundary_elapsed[mask]
        terms = step_terms(self._boundary_pos[mask], pos1, self._boundary_yaw[mask], yaw1, self.u_hat[mask],
                           step_time, self.config.reward.motion_scale, self.config.reward.cross_weight)
        if self.config.reward.xte_weight > 0:
            start, target = self.start_ned_m[mask], self.target_ned_m[mask]
            if self.config.reward.xte_to == "path":
                xte = path_distance_m(pos1, start, target, self.previous_start_ned_m[mask])
            else:
                xte = cross_track_error_m(pos1, start, target)
            terms = replace(terms, xte=-self.config.reward.xte_weight * xte * step_time)
        outcome = self.outcome[mask]
        distance = np.linalg.norm(pos1 - self.target_ned_m[mask], axis=-1)
        terminal = terminal_reward(outcome, distance, self.config.reward)
        reward = terms.total + terminal
        obs = np.where(ended[mask][:, None], self._end_obs[mask], self.observe(mask))
        self.episode_return[mask] += reward
        self.episode_steps[mask] += 1
        self._boundary_pos[mask] = pos1
        self._boundary_yaw[mask] = yaw1
        self._boundary_elapsed[mask] = self.elapsed_s[mask]
        return StepResult(obs.astype(np.float32), reward, outcome, terms, terminal)

    def rl_step(self, action: np.ndarray) -> StepResult:
        """One synchronous RL step for every running vehicle (the gym/VecEnv step): apply, hold steps_u
        physics steps (stopping early only when every leg has ended), close."""
        run = self.running
        self.apply(run, np.asarray(action, float)[run])
        chunk = self.config.check_every
        for _ in range(self.config.contract.steps_u // chunk):
            self.advance(chunk)
            if not self.running.any():
                break
        return self.close_steps(run)
