"""BatchSim: N Tarot T-18 octorotors, each under its own ArduPilot-style cascade and wind, stepped as one.

THIS FILE FIXES THE PUBLIC API that the MAVLink endpoint (sim_bridge/endpoint), the training environment
(supervisor/learning) and the tests code against. The bodies are filled in by the simulator-core work;
signatures and semantics below do not change without updating every caller.

Conventions: SI units, NED earth frame (x north, y east, z down; z = 0 is the ground, so altitude is -z),
FRD body frame, radians. A single vehicle is a batch of one. ``idx`` arguments select vehicles: None = all,
an int, a slice, an index array or a boolean mask of length n. Array arguments broadcast against the
selected vehicles (shape (3,) applies to all of them, (k, 3) one row each).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

IndexLike = None | int | slice | np.ndarray


@dataclass(frozen=True)
class SimOptions:
    """Switchable parts of the physics (all on by default except drag's quadratic term, see airframe)."""

    motor_lag: bool = True  # first-order rotor-speed lag (time constant in the airframe table)
    body_drag: bool = True  # linear + quadratic drag on the body against the air (wind-relative)
    ground_contact: bool = True  # the vehicle rests on z = 0 instead of falling through
    dt_s: float = 0.01  # physics step (RK4, float64, no state rounding)


class BatchSim:
    """N vehicles, their autopilots and their winds. Deterministic: same seed -> same trajectories, bit for bit.

    :param n: number of vehicles (>= 1)
    :param params: ArduPilot-named parameters in ArduPilot units (PSC_POSXY_P, ATC_RAT_RLL_P, ANGLE_MAX in
        centidegrees, WPNAV_SPEED in cm/s, ...), overriding the shipped defaults (sim_bridge.params).
        The same set applies to all vehicles (set_params changes it for all).
    :param seed: seeds the turbulence generators (vehicle i uses a stream derived from (seed, i)).
    :param options: physics switches.

    Every vehicle starts disarmed, landed at the origin, yaw 0, controller state zero.
    """

    n: int
    dt_s: float
    time_s: float  # simulated seconds since construction (common to the batch)

    def __init__(self, n: int = 1, params: Mapping[str, float] | None = None, *, seed: int = 0,
                 options: SimOptions | None = None) -> None:
        raise NotImplementedError

    # -- configuration --------------------------------------------------------------------------------
    @property
    def params(self) -> dict[str, float]:
        """A copy of the current parameter set (ArduPilot names and units)."""
        raise NotImplementedError

    def set_params(self, updates: Mapping[str, float]) -> None:
        """Change parameters at any instant (unknown names or out-of-range values raise ValueError naming
        them). Controller state is kept."""
        raise NotImplementedError

    # -- state control ----------------------------------------------------------------------------------
    def reset(self, idx: IndexLike = None, *, position_ned_m: np.ndarray | None = None,
              velocity_ned_mps: np.ndarray | None = None, yaw_rad: np.ndarray | float | None = None,
              airborne: bool = False, reset_controller: bool = True) -> None:
        """Teleport selected vehicles. ``airborne=True`` puts them armed, in flight, rotors at the speed that
        balances gravity at the given attitude (level), holding their current position as target (a training
        episode's start); otherwise disarmed and landed. ``reset_controller`` zeroes integrators/filters."""
        raise NotImplementedError

    def arm(self, idx: IndexLike = None) -> None:
        """Spin up motors (idle) for selected vehicles; they stay landed until a target lifts them."""
        raise NotImplementedError

    def disarm(self, idx: IndexLike = None) -> None:
        """Stop motors at once (rotor speed command 0); controller state is reset."""
        raise NotImplementedError

    def set_target(self, idx: IndexLike = None, *, position_ned_m: np.ndarray | None = None,
                   velocity_ned_mps: np.ndarray | None = None, accel_ned_mpss: np.ndarray | None = None,
                   yaw_rad: np.ndarray | float | None = None,
                   yaw_rate_radps: np.ndarray | float | None = None) -> None:
        """The GUIDED-style target, as ArduPilot's position controller takes it.

        position only -> fly to and hold it; velocity only -> track it; position + velocity -> position with
        velocity feed-forward; acceleration only -> feed-forward acceleration, velocity target 0. A NaN in a
        position component leaves that axis velocity-controlled (e.g. LAND: xy position, z velocity).
        yaw_rad holds a heading, yaw_rate_radps turns at a rate; neither given -> yaw held where it is.
        Speeds are limited by WPNAV_SPEED / PILOT_SPEED_UP / PILOT_SPEED_DN (or WPNAV_SPEED_UP/DN),
        tilt by ANGLE_MAX, whatever the target asks."""
        raise NotImplementedError

    def brake(self, idx: IndexLike = None) -> None:
        """Stop as quickly as the acceleration limit allows and hold the stopping point (BRAKE/LOITER)."""
        raise NotImplementedError

    def set_wind(self, idx: IndexLike = None, *, force_n: np.ndarray | float = 0.0,
                 from_heading_rad: np.ndarray | float = 0.0) -> None:
        """Constant horizontal force of ``force_n`` newtons coming FROM ``from_heading_rad`` (clockwise from
        north, like SIM_WIND_DIR), applied in the earth frame: F_ned = -force * (cos h, sin h, 0)."""
        raise NotImplementedError

    def set_wind_speed(self, idx: IndexLike = None, *, speed_mps: np.ndarray | float = 0.0,
                       from_heading_rad: np.ndarray | float = 0.0) -> None:
        """Wind given as air speed: the body-drag model turns the relative air velocity into force."""
        raise NotImplementedError

    def set_turbulence(self, idx: IndexLike = None, *, intensity: np.ndarray | float = 0.0) -> None:
        """Seeded Dryden-type gusts on top of the mean wind (intensity: rms force in N, or rms speed in m/s
        when the wind is given as speed). 0 turns them off."""
        raise NotImplementedError

    # -- time -----------------------------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> None:
        """Advance every vehicle by n_steps physics steps of dt_s (the cascade runs at its configured rates
        inside: position/velocity every 1/(rate) s, attitude/rate every step at 100 Hz)."""
        raise NotImplementedError

    # -- state (read-only arrays of shape (n, ...), float64) -------------------------------------------------
    @property
    def position_ned_m(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def velocity_ned_mps(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def velocity_body_mps(self) -> np.ndarray:
        """Velocity in the body frame FRD."""
        raise NotImplementedError

    @property
    def euler_rad(self) -> np.ndarray:
        """roll, pitch, yaw (ZYX), yaw in [-pi, pi)."""
        raise NotImplementedError

    @property
    def rates_body_radps(self) -> np.ndarray:
        """p, q, r."""
        raise NotImplementedError

    @property
    def quaternion(self) -> np.ndarray:
        """w, x, y, z, body to NED."""
        raise NotImplementedError

    @property
    def accel_ned_mpss(self) -> np.ndarray:
        """Kinematic acceleration of the last step (for IMU-like telemetry)."""
        raise NotImplementedError

    @property
    def rotor_speed_radps(self) -> np.ndarray:
        """(n, 8)"""
        raise NotImplementedError

    @property
    def armed(self) -> np.ndarray:
        """(n,) bool"""
        raise NotImplementedError

    @property
    def landed(self) -> np.ndarray:
        """(n,) bool: on the ground (ArduPilot's land detector: on the ground, low throttle, no climb)."""
        raise NotImplementedError

    @property
    def target_position_ned_m(self) -> np.ndarray:
        """The position target the cascade is tracking now (NaN on velocity-controlled axes)."""
        raise NotImplementedError

    @property
    def target_velocity_ned_mps(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def wind_force_ned_n(self) -> np.ndarray:
        """The wind force applied in the last step (mean + gusts)."""
        raise NotImplementedError

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every piece of state (physics, controller, wind generators, time) as copies; restore() takes it."""
        raise NotImplementedError

    def restore(self, snap: Mapping[str, np.ndarray]) -> None:
        raise NotImplementedError
