"""The state of a BatchSim and how it reads: the per-vehicle arrays (physics, controller, target, flags, wind),
the parameter set with its speed overrides, read-only views in SI/NED, and snapshot/restore.

Commands that change the state (arm, targets, wind, step) are ``sim_bridge.core.BatchSim``, built on this class.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim_bridge import airframe as _airframe
from sim_bridge import params as _params
from sim_bridge.autopilot import C_ATT_T, NC, NT, T_POS, T_VEL, T_YAW, T_YAW_RATE, controller_reset, derived_constants
from sim_bridge.kernel import F_ARMED, F_CONTACT, F_LANDED, NF
from sim_bridge.physics import (
    AF_KT,
    AF_WMAX,
    N_ROTORS,
    NX,
    X_POS,
    X_QUAT,
    X_RATE,
    X_ROTOR,
    X_VEL,
    mixer_matrix,
    quat_to_euler,
)
from sim_bridge.wind import NW, vehicle_key

IndexLike = None | int | slice | np.ndarray


@dataclass(frozen=True)
class SimOptions:
    """Switchable parts of the physics (all on by default except drag's quadratic term, see airframe)."""

    motor_lag: bool = True  # first-order rotor-speed lag (time constant in the airframe table)
    body_drag: bool = True  # linear + quadratic drag on the body against the air (wind-relative)
    ground_contact: bool = True  # the vehicle rests on z = 0 instead of falling through
    dt_s: float = 0.01  # physics step (RK4, float64, no state rounding)


def as_rows(value: np.ndarray | float, k: int, width: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    try:
        return np.broadcast_to(arr, (k, width)) if width > 1 else np.broadcast_to(arr, (k,))
    except ValueError:
        raise ValueError(f"{what}: shape {arr.shape} does not broadcast to {(k, width) if width > 1 else (k,)}"
                         ) from None


class BatchState:
    """The arrays of n vehicles and their views; see :class:`sim_bridge.core.BatchSim` for the parameters."""

    n: int
    dt_s: float

    def __init__(self, n: int = 1, params: Mapping[str, float] | None = None, *, seed: int = 0,
                 options: SimOptions | None = None, stream_offset: int = 0,
                 airframe: Mapping[str, object] | str | os.PathLike[str] | None = None) -> None:
        if not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        self.options = options if options is not None else SimOptions()
        if not (math.isfinite(self.options.dt_s) and self.options.dt_s > 0.0):
            raise ValueError(f"SimOptions.dt_s must be > 0, got {self.options.dt_s!r}")
        self.n = int(n)
        self.dt_s = float(self.options.dt_s)
        self.seed = int(seed)
        self._values = _params.default_params()
        if params:
            self._values.update(_params.validate(params))
        _params.check_consistency(self._values, self.dt_s)
        self._speed_overrides: dict[str, float] = {}
        self._update_p()
        af = self.airframe = _airframe.resolve_airframe(airframe)
        self._af = _airframe.airframe_vector(af)
        self._geom = np.ascontiguousarray(_airframe.rotor_geometry(af))
        self._mix = mixer_matrix(self._geom, self._af[AF_KT], self._af[6])
        self._f_max = float(self._af[AF_KT] * self._af[AF_WMAX] ** 2)
        self._thrust_max = N_ROTORS * self._f_max
        # a full (1.0) roll/pitch/yaw output moves the most-affected rotor by half its thrust range,
        # as ArduPilot's matrix mixer normalises its factors to +-0.5
        self._tau_scale = np.array([0.5 * self._f_max / np.abs(self._mix[:, k]).max() for k in (1, 2, 3)])
        self._steps = 0
        self._x = np.zeros((self.n, NX))
        self._x[:, X_QUAT] = 1.0
        self._ctrl = np.zeros((self.n, NC))
        self._tgt = np.zeros((self.n, NT))
        self._tgt[:, T_YAW] = np.nan
        self._tgt[:, T_YAW_RATE] = np.nan
        self._flags = np.zeros((self.n, NF), dtype=np.int64)
        self._flags[:, F_LANDED] = 1
        self._flags[:, F_CONTACT] = 1
        self._wind = np.zeros((self.n, NW))
        if not isinstance(stream_offset, int | np.integer) or stream_offset < 0:
            raise ValueError(f"stream_offset must be an integer >= 0, got {stream_offset!r}")
        self._keys = np.array([vehicle_key(self.seed, int(stream_offset) + i) for i in range(self.n)],
                              dtype=np.uint64)
        self._rotor_override = np.zeros((self.n, N_ROTORS))
        self._counters = np.zeros(self.n, dtype=np.uint64)
        self._rotor_cmd = np.zeros((self.n, N_ROTORS))
        self._accel = np.zeros((self.n, 3))
        self._wind_force = np.zeros((self.n, 3))
        for i in range(self.n):
            controller_reset(self._ctrl[i], self._x[i], 0.0, 0.0, 0.0, 0.0)

    # -- configuration --------------------------------------------------------------------------------
    @property
    def params(self) -> dict[str, float]:
        """A copy of the current parameter set (ArduPilot names and units)."""
        return dict(self._values)

    def set_params(self, updates: Mapping[str, float]) -> None:
        """Change parameters at any instant (unknown names or out-of-range values raise ValueError naming
        them). Controller state is kept."""
        checked = _params.validate(updates)
        merged = dict(self._values)
        merged.update(checked)
        _params.check_consistency(merged, self.dt_s)
        self._values = merged
        self._update_p()

    # limits a running mode may change without changing the parameter (ArduPilot's wp_nav / pos_control
    # set_speed_* behind MAV_CMD_DO_CHANGE_SPEED)
    SPEED_OVERRIDABLE = frozenset({"WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN"})

    def override_speeds(self, overrides: Mapping[str, float]) -> dict[str, float]:
        """Run the cascade with these speed limits (ArduPilot names and units, cm/s) instead of the parameters,
        which keep their values (``params`` is unchanged); an empty mapping returns to the parameters.
        Values are clamped into the parameter's accepted range. Returns the overrides now in force.

        :raises ValueError: a name outside SPEED_OVERRIDABLE or a non-finite value
        """
        clean: dict[str, float] = {}
        for name, value in overrides.items():
            if name not in self.SPEED_OVERRIDABLE or not math.isfinite(float(value)):
                raise ValueError(f"override_speeds: {name}={value!r} not allowed")
            spec = _params.SPECS[name]
            clean[name] = min(max(float(value), spec.low), spec.high)
        self._speed_overrides = clean
        self._update_p()
        return dict(clean)

    def _update_p(self) -> None:
        self._att_div = int(round(1.0 / (self.dt_s * self._values["SIM_ATT_RATE_HZ"])))
        self._pos_div = int(round(self._values["SIM_ATT_RATE_HZ"] / self._values["SIM_POS_RATE_HZ"]))
        dt_att = self.dt_s * self._att_div
        values = {**self._values, **self._speed_overrides}
        self._p = derived_constants(np.array(_params.to_si(values)), dt_att * self._pos_div, dt_att)

    @property
    def time_s(self) -> float:
        """Simulated seconds since construction (common to the batch)."""
        return self._steps * self.dt_s

    @property
    def thrust_max_n(self) -> float:
        """Total thrust with every rotor at full speed."""
        return self._thrust_max

    # -- helpers ----------------------------------------------------------------------------------------
    def _select(self, idx: IndexLike) -> np.ndarray:
        if idx is None:
            return np.arange(self.n)
        if isinstance(idx, slice):
            return np.arange(self.n)[idx]
        arr = np.asarray(idx)
        if arr.dtype == np.bool_:
            if arr.shape != (self.n,):
                raise ValueError(f"boolean index must have shape ({self.n},), got {arr.shape}")
            return np.flatnonzero(arr)
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"vehicle index must be None, int, slice, int array or bool mask, got {idx!r}")
        sel = np.atleast_1d(arr).astype(np.int64)
        if sel.size and (sel.min() < -self.n or sel.max() >= self.n):
            raise IndexError(f"vehicle index {idx!r} out of range for n={self.n}")
        return sel % self.n

    def _yaw_of(self, i: int) -> float:
        q = self._x[i, X_QUAT:X_QUAT + 4]
        return quat_to_euler(q[0], q[1], q[2], q[3])[2]

    # -- state (read-only arrays of shape (n, ...), float64) -------------------------------------------------
    @property
    def position_ned_m(self) -> np.ndarray:
        return self._x[:, X_POS:X_POS + 3].copy()

    @property
    def velocity_ned_mps(self) -> np.ndarray:
        return self._x[:, X_VEL:X_VEL + 3].copy()

    @property
    def velocity_body_mps(self) -> np.ndarray:
        """Velocity in the body frame FRD."""
        return np.einsum("nji,nj->ni", self._dcm(), self._x[:, X_VEL:X_VEL + 3])

    @property
    def euler_rad(self) -> np.ndarray:
        """roll, pitch, yaw (ZYX), yaw in [-pi, pi)."""
        q = self._x[:, X_QUAT:X_QUAT + 4]
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        yaw = np.where(yaw >= np.pi, yaw - 2.0 * np.pi, yaw)
        return np.stack([roll, pitch, yaw], axis=1)

    @property
    def rates_body_radps(self) -> np.ndarray:
        """p, q, r."""
        return self._x[:, X_RATE:X_RATE + 3].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """w, x, y, z, body to NED."""
        return self._x[:, X_QUAT:X_QUAT + 4].copy()

    @property
    def accel_ned_mpss(self) -> np.ndarray:
        """Kinematic acceleration of the last step (for IMU-like telemetry)."""
        return self._accel.copy()

    @property
    def rotor_speed_radps(self) -> np.ndarray:
        """(n, 8)"""
        return self._x[:, X_ROTOR:X_ROTOR + N_ROTORS].copy()

    @property
    def rotor_command_radps(self) -> np.ndarray:
        """(n, 8) rotor speeds the mixer commands (the actual speeds lag them)."""
        return self._rotor_cmd.copy()

    @property
    def armed(self) -> np.ndarray:
        """(n,) bool"""
        return self._flags[:, F_ARMED] != 0

    @property
    def landed(self) -> np.ndarray:
        """(n,) bool: on the ground (ArduPilot's land detector: on the ground, low throttle, no climb)."""
        return self._flags[:, F_LANDED] != 0

    @property
    def target_position_ned_m(self) -> np.ndarray:
        """The position target the cascade is tracking now (NaN on velocity-controlled axes)."""
        return self._tgt[:, T_POS:T_POS + 3].copy()

    @property
    def target_velocity_ned_mps(self) -> np.ndarray:
        return self._tgt[:, T_VEL:T_VEL + 3].copy()

    @property
    def wind_force_ned_n(self) -> np.ndarray:
        """The wind force applied in the last step (mean + gusts)."""
        return self._wind_force.copy()

    @property
    def target_attitude_rad(self) -> np.ndarray:
        """(n, 3) the attitude controller's (shaped) target roll, pitch, yaw."""
        return self._ctrl[:, C_ATT_T:C_ATT_T + 3].copy()

    @property
    def position_controller_state(self) -> np.ndarray:
        """(n, 17) the position controller's internal state, in sim_bridge.autopilot's C_* layout from C_POS_T:
        shaped position target (3), desired velocity (3) and acceleration (3), velocity target (3), acceleration
        target (3), velocity-xy integrator (2). What a real autopilot keeps to itself: training may give it to
        a critic, never to a policy."""
        from sim_bridge.autopilot import C_POS_T, C_VXY_I
        return self._ctrl[:, C_POS_T:C_VXY_I + 2].copy()

    @property
    def throttle(self) -> np.ndarray:
        """(n,) collective thrust command as a fraction of the maximum (after tilt boost)."""
        from sim_bridge.autopilot import C_OUT
        return self._ctrl[:, C_OUT + 3].copy()

    def _dcm(self) -> np.ndarray:
        q = self._x[:, X_QUAT:X_QUAT + 4]
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        r = np.empty((self.n, 3, 3))
        r[:, 0, 0] = 1 - 2 * (y * y + z * z)
        r[:, 0, 1] = 2 * (x * y - w * z)
        r[:, 0, 2] = 2 * (x * z + w * y)
        r[:, 1, 0] = 2 * (x * y + w * z)
        r[:, 1, 1] = 1 - 2 * (x * x + z * z)
        r[:, 1, 2] = 2 * (y * z - w * x)
        r[:, 2, 0] = 2 * (x * z - w * y)
        r[:, 2, 1] = 2 * (y * z + w * x)
        r[:, 2, 2] = 1 - 2 * (x * x + y * y)
        return r

    _STATE_FIELDS = ("_x", "_ctrl", "_tgt", "_flags", "_wind", "_keys", "_counters", "_rotor_cmd",
                     "_rotor_override", "_accel", "_wind_force")

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every piece of state (physics, controller, wind generators, time) as copies; restore() takes it."""
        snap = {name.lstrip("_"): getattr(self, name).copy() for name in self._STATE_FIELDS}
        snap["steps"] = np.array(self._steps, dtype=np.int64)
        return snap

    def restore(self, snap: Mapping[str, np.ndarray]) -> None:
        """Put back a snapshot() of a simulator with the same n (parameters are not part of it)."""
        missing = [name.lstrip("_") for name in self._STATE_FIELDS if name.lstrip("_") not in snap]
        if missing or "steps" not in snap:
            raise ValueError(f"restore: snapshot lacks {missing + ([] if 'steps' in snap else ['steps'])}")
        for name in self._STATE_FIELDS:
            cur = getattr(self, name)
            new = np.asarray(snap[name.lstrip("_")])
            if new.shape != cur.shape:
                raise ValueError(f"restore: {name.lstrip('_')} has shape {new.shape}, this simulator needs "
                                 f"{cur.shape}")
            cur[...] = new
        self._steps = int(snap["steps"])
