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

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim_bridge import airframe as _airframe
from sim_bridge import params as _params
from sim_bridge.autopilot import (
    C_ATT_T,
    C_POS_T,
    C_THR,
    NC,
    NT,
    P_MOT_SPIN_ARM,
    P_MOT_THST_HOVER,
    T_ACC,
    T_POS,
    T_VEL,
    T_YAW,
    T_YAW_RATE,
    attitude_update,
    controller_reset,
    derived_constants,
    position_update,
)
from sim_bridge.physics import (
    AF_KT,
    AF_WMAX,
    N_ROTORS,
    NX,
    RK4_WORK,
    X_POS,
    X_QUAT,
    X_RATE,
    X_ROTOR,
    X_VEL,
    ground_contact,
    mixer_matrix,
    quat_to_euler,
    rk4_step,
)
from sim_bridge.wind import NW, W_AIR_VEL, W_FORCE, W_TURB, W_TURB_SPEED, heading_vectors, vehicle_key, wind_sample

IndexLike = None | int | slice | np.ndarray


@dataclass(frozen=True)
class SimOptions:
    """Switchable parts of the physics (all on by default except drag's quadratic term, see airframe)."""

    motor_lag: bool = True  # first-order rotor-speed lag (time constant in the airframe table)
    body_drag: bool = True  # linear + quadratic drag on the body against the air (wind-relative)
    ground_contact: bool = True  # the vehicle rests on z = 0 instead of falling through
    dt_s: float = 0.01  # physics step (RK4, float64, no state rounding)


# numba keys the on-disk cache of a compiled function on its own source file only, but the kernel below also
# carries the compiled code of these files; their digest is written here so that editing any of them changes
# this file and so invalidates the cached kernel (tests/unit/test_sim_core.py checks the digest is current).
KERNEL_SOURCE_FILES = ("physics.py", "autopilot.py", "wind.py", "params.py")
KERNEL_SOURCES_SHA256 = "6c61a8744f0ee5021828521f387a42bea97d10e22433aa42190022bcbbfa2c00"


def sources_digest(files: tuple[str, ...]) -> str:
    """sha256 over the bytes of the named files of this package, in order."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for name in files:
        h.update((Path(__file__).with_name(name)).read_bytes())
    return h.hexdigest()


# per-vehicle integer flags
F_ARMED = 0
F_LANDED = 1
F_CONTACT = 2
F_LAND_COUNT = 3  # physics steps the land detector's condition has held
F_TICK = 4  # physics steps since the controller was (re)started: phases the loop rates
F_OPEN_LOOP = 5  # 1: rotors follow rotor_override (a motor test / cross-check), the cascade is bypassed
NF = 6

LAND_DETECTOR_TRIGGER_S = 1.0  # ArduPilot LAND_DETECTOR_TRIGGER_SEC
TAKEOFF_MIN_CLIMB_M = 0.05  # a landed vehicle lifts off once its target is this far above it


@njit(cache=True, error_model="numpy")
def _wants_takeoff(t: np.ndarray, z: float) -> bool:
    if not math.isnan(t[T_POS + 2]):
        return t[T_POS + 2] < z - TAKEOFF_MIN_CLIMB_M
    return t[T_VEL + 2] < -TAKEOFF_MIN_CLIMB_M


@njit(cache=True, error_model="numpy")
def _step_kernel(n_steps: int, x: np.ndarray, ctrl: np.ndarray, tgt: np.ndarray, flags: np.ndarray,
                 wind: np.ndarray, keys: np.ndarray, counters: np.ndarray, rotor_cmd: np.ndarray,
                 rotor_override: np.ndarray, accel: np.ndarray, wind_force: np.ndarray, p: np.ndarray,
                 af: np.ndarray, geom: np.ndarray,
                 mix: np.ndarray, tau_scale: np.ndarray, thrust_max_n: float, f_min: float, f_max: float,
                 att_div: int, pos_div: int, motor_lag: bool, body_drag: bool, ground: bool, dt: float) -> None:
    """Advance every vehicle by n_steps: wind, cascade at its rates, RK4 physics, ground contact, land detector.
    Vehicles are independent (outer loop), so a batch computes exactly what single runs compute."""
    work = np.empty(RK4_WORK)
    f_ext = np.empty(3)
    air = np.empty(3)
    g = af[4]
    kt = af[AF_KT]
    w_idle_frac = p[P_MOT_SPIN_ARM]
    hover = p[P_MOT_THST_HOVER]
    land_steps = int(round(LAND_DETECTOR_TRIGGER_S / dt))
    for i in range(x.shape[0]):
        s = x[i]
        c = ctrl[i]
        t = tgt[i]
        cmd = rotor_cmd[i]
        w = wind[i]
        key = keys[i]
        counter = counters[i]
        for _ in range(n_steps):
            counter = wind_sample(w, key, counter, dt, f_ext, air)
            if flags[i, F_OPEN_LOOP] != 0:
                for j in range(N_ROTORS):
                    cmd[j] = rotor_override[i, j]
            elif flags[i, F_ARMED] != 0:
                if flags[i, F_LANDED] != 0 and _wants_takeoff(t, s[X_POS + 2]):
                    flags[i, F_LANDED] = 0
                    flags[i, F_LAND_COUNT] = 0
                    flags[i, F_TICK] = 0
                    _, _, yaw = quat_to_euler(s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3])
                    controller_reset(c, s, 0.0, 0.0, yaw, hover)
                if flags[i, F_LANDED] != 0:
                    # spun up at idle on the ground; the controller rests at the vehicle's state
                    w_idle = w_idle_frac * af[AF_WMAX]
                    for j in range(N_ROTORS):
                        cmd[j] = w_idle
                    _, _, yaw = quat_to_euler(s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3])
                    controller_reset(c, s, 0.0, 0.0, yaw, 0.0)
                else:
                    tick = flags[i, F_TICK]
                    if tick % att_div == 0:
                        pos_tick = (tick // att_div) % pos_div == 0
                        if pos_tick:
                            _, _, yaw = quat_to_euler(s[X_QUAT], s[X_QUAT + 1], s[X_QUAT + 2], s[X_QUAT + 3])
                            position_update(c, t, s, yaw, p, g, dt * att_div * pos_div)
                        attitude_update(c, t, s, accel[i, 2], p, dt * att_div, pos_tick, thrust_max_n, tau_scale,
                                        mix, f_min, f_max, kt, cmd)
                    flags[i, F_TICK] = tick + 1
            else:
                for j in range(N_ROTORS):
                    cmd[j] = 0.0
            v0 = s[X_VEL]
            v1 = s[X_VEL + 1]
            v2 = s[X_VEL + 2]
            px = s[X_POS]
            py = s[X_POS + 1]
            rk4_step(s, cmd, f_ext, air, af, geom, motor_lag, body_drag, dt, work)
            contact = False
            if ground:
                contact = ground_contact(s)
                if contact and flags[i, F_CONTACT] != 0:  # resting: static friction holds it where it was
                    s[X_POS] = px
                    s[X_POS + 1] = py
            flags[i, F_CONTACT] = 1 if contact else 0
            accel[i, 0] = (s[X_VEL] - v0) / dt
            accel[i, 1] = (s[X_VEL + 1] - v1) / dt
            accel[i, 2] = (s[X_VEL + 2] - v2) / dt
            for k in range(3):
                wind_force[i, k] = f_ext[k]
            # land detector: resting on the ground with throttle below hover for LAND_DETECTOR_TRIGGER_S
            if flags[i, F_OPEN_LOOP] != 0:
                flags[i, F_LANDED] = 1 if contact else 0
            elif flags[i, F_ARMED] != 0 and flags[i, F_LANDED] == 0:
                if contact and c[C_THR] < hover:
                    flags[i, F_LAND_COUNT] += 1
                    if flags[i, F_LAND_COUNT] >= land_steps:
                        flags[i, F_LANDED] = 1
                        flags[i, F_LAND_COUNT] = 0
                else:
                    flags[i, F_LAND_COUNT] = 0
            elif flags[i, F_ARMED] == 0:
                flags[i, F_LANDED] = 1 if (contact or s[X_POS + 2] >= 0.0) else 0
        counters[i] = counter


@njit(cache=True, error_model="numpy")
def _reset_controllers(ctrl: np.ndarray, x: np.ndarray, sel: np.ndarray, yaw: np.ndarray, throttle: float) -> None:
    for row in range(sel.size):
        i = sel[row]
        controller_reset(ctrl[i], x[i], 0.0, 0.0, yaw[row], throttle)


def _as_rows(value: np.ndarray | float, k: int, width: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    try:
        return np.broadcast_to(arr, (k, width)) if width > 1 else np.broadcast_to(arr, (k,))
    except ValueError:
        raise ValueError(f"{what}: shape {arr.shape} does not broadcast to {(k, width) if width > 1 else (k,)}"
                         ) from None


class BatchSim:
    """N vehicles, their autopilots and their winds. Deterministic: same seed -> same trajectories, bit for bit.

    :param n: number of vehicles (>= 1)
    :param params: ArduPilot-named parameters in ArduPilot units (PSC_POSXY_P, ATC_RAT_RLL_P, ANGLE_MAX in
        centidegrees, WPNAV_SPEED in cm/s, ...), overriding the shipped defaults (sim_bridge.params).
        The same set applies to all vehicles (set_params changes it for all).
    :param seed: seeds the turbulence generators (vehicle i uses a stream derived from (seed, i)).
    :param options: physics switches.
    :param stream_offset: vehicle i's turbulence stream is derived from (seed, stream_offset + i), so a batch
        can be split into smaller batches (or single runs) that reproduce it bit for bit.
    :param airframe: an airframe file (sim_bridge/airframes/*.yaml) or a mapping of its fields; None: the
        Tarot T-18. Checked on load (sim_bridge.airframe.load_airframe).

    Every vehicle starts disarmed, landed at the origin, yaw 0, controller state zero.
    """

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

    # -- state control ----------------------------------------------------------------------------------
    def reset(self, idx: IndexLike = None, *, position_ned_m: np.ndarray | None = None,
              velocity_ned_mps: np.ndarray | None = None, yaw_rad: np.ndarray | float | None = None,
              airborne: bool = False, reset_controller: bool = True) -> None:
        """Teleport selected vehicles. ``airborne=True`` puts them armed, in flight, rotors at the speed that
        balances gravity at the given attitude (level), holding their current position as target (a training
        episode's start); otherwise disarmed and landed. ``reset_controller`` zeroes integrators/filters.

        Omitted arguments: position keeps where the vehicle is, velocity becomes zero, yaw keeps the current
        heading. A landed reset puts the vehicle on the ground (z = 0) below the given position. With
        ``reset_controller=False`` the shaped target moves with the vehicle and integrators are kept."""
        sel = self._select(idx)
        k = sel.size
        if k == 0:
            return
        pos = self._x[sel, X_POS:X_POS + 3].copy() if position_ned_m is None else \
            _as_rows(position_ned_m, k, 3, "position_ned_m").copy()
        vel = np.zeros((k, 3)) if velocity_ned_mps is None else _as_rows(velocity_ned_mps, k, 3, "velocity_ned_mps")
        yaw = self.euler_rad[sel, 2] if yaw_rad is None else _as_rows(yaw_rad, k, 1, "yaw_rad")
        for name, arr in (("position_ned_m", pos), ("velocity_ned_mps", vel), ("yaw_rad", yaw)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"reset: {name} must be finite, got {arr!r}")
        if not airborne:
            pos[:, 2] = 0.0
            vel = np.zeros((k, 3))
        w_hover = _airframe.hover_rotor_speed_radps(self.airframe)
        hover = float(self._p[P_MOT_THST_HOVER])
        shift = pos - self._x[sel, X_POS:X_POS + 3]
        self._x[sel] = 0.0
        self._x[sel, X_POS:X_POS + 3] = pos
        self._x[sel, X_VEL:X_VEL + 3] = vel
        self._x[sel, X_QUAT] = np.cos(0.5 * yaw)
        self._x[sel, X_QUAT + 3] = np.sin(0.5 * yaw)
        self._accel[sel] = 0.0
        self._tgt[sel, T_POS:T_POS + 3] = pos
        self._tgt[sel, T_VEL:T_ACC + 3] = 0.0
        self._tgt[sel, T_YAW] = np.nan
        self._tgt[sel, T_YAW_RATE] = np.nan
        self._flags[sel, F_LAND_COUNT] = 0
        self._flags[sel, F_TICK] = 0
        self._flags[sel, F_OPEN_LOOP] = 0
        self._flags[sel, F_ARMED] = 1 if airborne else 0
        self._flags[sel, F_LANDED] = 0 if airborne else 1
        self._flags[sel, F_CONTACT] = 0 if airborne else 1
        w = w_hover if airborne else 0.0
        self._x[sel, X_ROTOR:X_ROTOR + N_ROTORS] = w
        self._rotor_cmd[sel] = w
        if reset_controller or not airborne:
            _reset_controllers(self._ctrl, self._x, sel.astype(np.int64), np.ascontiguousarray(yaw, dtype=np.float64),
                               hover if airborne else 0.0)
        else:
            self._ctrl[sel, C_POS_T:C_POS_T + 3] += shift

    def arm(self, idx: IndexLike = None) -> None:
        """Spin up motors (idle) for selected vehicles; they stay landed until a target lifts them."""
        for i in self._select(idx):
            if self._flags[i, F_ARMED]:
                continue
            self._flags[i, F_ARMED] = 1
            self._flags[i, F_TICK] = 0
            self._flags[i, F_LAND_COUNT] = 0
            pos = self._x[i, X_POS:X_POS + 3]
            self._tgt[i, T_POS:T_POS + 3] = pos
            self._tgt[i, T_VEL:T_ACC + 3] = 0.0
            self._tgt[i, T_YAW] = np.nan
            self._tgt[i, T_YAW_RATE] = np.nan
            controller_reset(self._ctrl[i], self._x[i], 0.0, 0.0, self._yaw_of(i),
                             0.0 if self._flags[i, F_LANDED] else self._p[P_MOT_THST_HOVER])

    def disarm(self, idx: IndexLike = None) -> None:
        """Stop motors at once (rotor speed command 0); controller state is reset."""
        for i in self._select(idx):
            self._flags[i, F_ARMED] = 0
            self._flags[i, F_OPEN_LOOP] = 0
            self._rotor_cmd[i] = 0.0
            controller_reset(self._ctrl[i], self._x[i], 0.0, 0.0, self._yaw_of(i), 0.0)

    def command_rotors(self, idx: IndexLike = None, rotor_speed_radps: np.ndarray | None = None) -> None:
        """Open loop (a motor test): selected vehicles' rotors are commanded these speeds (rad/s, shape (8,) or
        (k, 8), clipped to 0..max) instead of the cascade's, until called again with None, which hands them
        back to the autopilot with its controller reset at the current state."""
        sel = self._select(idx)
        if rotor_speed_radps is None:
            for i in sel:
                self._flags[i, F_OPEN_LOOP] = 0
                self._flags[i, F_TICK] = 0
                controller_reset(self._ctrl[i], self._x[i], 0.0, 0.0, self._yaw_of(i),
                                 self._p[P_MOT_THST_HOVER] if self._flags[i, F_ARMED] else 0.0)
            return
        w = _as_rows(rotor_speed_radps, sel.size, N_ROTORS, "rotor_speed_radps")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"command_rotors: rotor speeds must be finite, got {w!r}")
        self._rotor_override[sel] = np.clip(w, 0.0, self._af[AF_WMAX])
        self._flags[sel, F_OPEN_LOOP] = 1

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
        tilt by ANGLE_MAX, whatever the target asks.

        Here the limits are WPNAV_SPEED (horizontal), WPNAV_SPEED_UP / WPNAV_SPEED_DN (vertical). Only
        yaw arguments given -> the translational target is kept. Velocity and acceleration must be finite;
        ValueError otherwise (nothing is changed)."""
        sel = self._select(idx)
        k = sel.size
        if k == 0:
            return
        translational = position_ned_m is not None or velocity_ned_mps is not None or accel_ned_mpss is not None
        if translational:
            pos = np.full((k, 3), np.nan) if position_ned_m is None else \
                _as_rows(position_ned_m, k, 3, "position_ned_m")
            vel = np.zeros((k, 3)) if velocity_ned_mps is None else _as_rows(velocity_ned_mps, k, 3,
                                                                             "velocity_ned_mps")
            acc = np.zeros((k, 3)) if accel_ned_mpss is None else _as_rows(accel_ned_mpss, k, 3, "accel_ned_mpss")
            if np.any(np.isinf(pos)):
                raise ValueError(f"set_target: position_ned_m must be finite or NaN, got {pos!r}")
            if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
                raise ValueError(f"set_target: velocity/acceleration must be finite, got {vel!r}, {acc!r}")
        if yaw_rad is not None and yaw_rate_radps is not None:
            raise ValueError("set_target: give yaw_rad or yaw_rate_radps, not both")
        yaw = None if yaw_rad is None else _as_rows(yaw_rad, k, 1, "yaw_rad")
        yaw_rate = None if yaw_rate_radps is None else _as_rows(yaw_rate_radps, k, 1, "yaw_rate_radps")
        for name, arr in (("yaw_rad", yaw), ("yaw_rate_radps", yaw_rate)):
            if arr is not None and not np.all(np.isfinite(arr)):
                raise ValueError(f"set_target: {name} must be finite, got {arr!r}")
        if translational:
            self._tgt[sel, T_POS:T_POS + 3] = pos
            self._tgt[sel, T_VEL:T_VEL + 3] = vel
            self._tgt[sel, T_ACC:T_ACC + 3] = acc
        if yaw is not None:
            self._tgt[sel, T_YAW] = (yaw + np.pi) % (2 * np.pi) - np.pi
            self._tgt[sel, T_YAW_RATE] = np.nan
        elif yaw_rate is not None:
            self._tgt[sel, T_YAW] = np.nan
            self._tgt[sel, T_YAW_RATE] = yaw_rate
        elif translational:
            self._tgt[sel, T_YAW] = np.nan
            self._tgt[sel, T_YAW_RATE] = np.nan

    def brake(self, idx: IndexLike = None) -> None:
        """Stop as quickly as the acceleration limit allows and hold the stopping point (BRAKE/LOITER).

        Implemented as a zero-velocity target on all axes: the shaped trajectory decelerates at WPNAV_ACCEL
        (jerk-limited) and its integrated position is held, as ArduPilot's velocity controller does."""
        sel = self._select(idx)
        self._tgt[sel, T_POS:T_POS + 3] = np.nan
        self._tgt[sel, T_VEL:T_ACC + 3] = 0.0
        self._tgt[sel, T_YAW] = np.nan
        self._tgt[sel, T_YAW_RATE] = np.nan

    def set_wind(self, idx: IndexLike = None, *, force_n: np.ndarray | float = 0.0,
                 from_heading_rad: np.ndarray | float = 0.0) -> None:
        """Constant horizontal force of ``force_n`` newtons coming FROM ``from_heading_rad`` (clockwise from
        north, like SIM_WIND_DIR), applied in the earth frame: F_ned = -force * (cos h, sin h, 0)."""
        sel = self._select(idx)
        f = _as_rows(force_n, sel.size, 1, "force_n")
        h = _as_rows(from_heading_rad, sel.size, 1, "from_heading_rad")
        if not (np.all(np.isfinite(f)) and np.all(f >= 0.0) and np.all(np.isfinite(h))):
            raise ValueError(f"set_wind: force_n must be finite and >= 0 and the heading finite, got {f!r}, {h!r}")
        self._wind[sel, W_FORCE:W_FORCE + 3] = f[:, None] * heading_vectors(h)

    def set_wind_speed(self, idx: IndexLike = None, *, speed_mps: np.ndarray | float = 0.0,
                       from_heading_rad: np.ndarray | float = 0.0) -> None:
        """Wind given as air speed: the body-drag model turns the relative air velocity into force.
        Turbulence set afterwards (set_turbulence) is then an rms air speed."""
        sel = self._select(idx)
        v = _as_rows(speed_mps, sel.size, 1, "speed_mps")
        h = _as_rows(from_heading_rad, sel.size, 1, "from_heading_rad")
        if not (np.all(np.isfinite(v)) and np.all(v >= 0.0) and np.all(np.isfinite(h))):
            raise ValueError(f"set_wind_speed: speed_mps must be finite and >= 0, heading finite, got {v!r}, {h!r}")
        if not self.options.body_drag and np.any(v > 0.0):
            raise ValueError("set_wind_speed needs SimOptions(body_drag=True): without drag air speed makes no "
                             "force")
        self._wind[sel, W_AIR_VEL:W_AIR_VEL + 3] = v[:, None] * heading_vectors(h)
        self._wind[sel, W_TURB_SPEED] = np.where(v > 0.0, 1.0, 0.0)

    def set_turbulence(self, idx: IndexLike = None, *, intensity: np.ndarray | float = 0.0) -> None:
        """Seeded Dryden-type gusts on top of the mean wind (intensity: rms force in N, or rms speed in m/s
        when the wind is given as speed). 0 turns them off."""
        sel = self._select(idx)
        s = _as_rows(intensity, sel.size, 1, "intensity")
        if not (np.all(np.isfinite(s)) and np.all(s >= 0.0)):
            raise ValueError(f"set_turbulence: intensity must be finite and >= 0, got {s!r}")
        self._wind[sel, W_TURB] = s

    # -- time -----------------------------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> None:
        """Advance every vehicle by n_steps physics steps of dt_s (the cascade runs at its configured rates
        inside: position/velocity every 1/(rate) s, attitude/rate every step at 100 Hz)."""
        if not isinstance(n_steps, int | np.integer) or n_steps < 0:
            raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
        if n_steps == 0:
            return
        att_div = self._att_div
        pos_div = self._pos_div
        f_min = float(self._af[AF_KT] * (self._p[_params.PARAM_INDEX["MOT_SPIN_MIN"]] * self._af[AF_WMAX]) ** 2)
        o = self.options
        _step_kernel(int(n_steps), self._x, self._ctrl, self._tgt, self._flags, self._wind, self._keys,
                     self._counters, self._rotor_cmd, self._rotor_override, self._accel, self._wind_force, self._p,
                     self._af, self._geom,
                     self._mix, self._tau_scale, self._thrust_max, f_min, self._f_max, att_div, pos_div,
                     bool(o.motor_lag), bool(o.body_drag), bool(o.ground_contact), self.dt_s)
        self._steps += int(n_steps)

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
