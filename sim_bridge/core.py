"""BatchSim: N Tarot T-18 octorotors, each under its own ArduPilot-style cascade and wind, stepped as one.

THIS FILE (with sim_bridge/batch_state.py, whose state and views BatchSim inherits) FIXES THE PUBLIC API that the
MAVLink endpoint (sim_bridge/endpoint), the training environment (supervisor/learning) and the tests code against;
signatures and semantics below do not change without updating every caller. The compiled step is
sim_bridge/kernel.py.

Conventions: SI units, NED earth frame (x north, y east, z down; z = 0 is the ground, so altitude is -z),
FRD body frame, radians. A single vehicle is a batch of one. ``idx`` arguments select vehicles: None = all,
an int, a slice, an index array or a boolean mask of length n. Array arguments broadcast against the
selected vehicles (shape (3,) applies to all of them, (k, 3) one row each).
"""

from __future__ import annotations

import numpy as np

from sim_bridge import airframe as _airframe
from sim_bridge import params as _params
from sim_bridge.autopilot import (
    C_POS_T,
    P_MOT_THST_HOVER,
    T_ACC,
    T_POS,
    T_VEL,
    T_YAW,
    T_YAW_RATE,
    controller_reset,
)
from sim_bridge.batch_state import (
    BatchState,
    IndexLike,
    SimOptions,
    as_rows,
)
from sim_bridge.kernel import (
    F_ARMED,
    F_CONTACT,
    F_LAND_COUNT,
    F_LANDED,
    F_OPEN_LOOP,
    F_TICK,
    NF,
    reset_controllers,
    sources_digest,
    step_kernel,
)
from sim_bridge.physics import (
    AF_KT,
    AF_WMAX,
    N_ROTORS,
    X_POS,
    X_QUAT,
    X_ROTOR,
    X_VEL,
)
from sim_bridge.wind import W_AIR_VEL, W_FORCE, W_TURB, W_TURB_SPEED, heading_vectors

__all__ = ["NF", "BatchSim", "IndexLike", "SimOptions", "sources_digest"]


class BatchSim(BatchState):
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
            as_rows(position_ned_m, k, 3, "position_ned_m").copy()
        vel = np.zeros((k, 3)) if velocity_ned_mps is None else as_rows(velocity_ned_mps, k, 3, "velocity_ned_mps")
        yaw = self.euler_rad[sel, 2] if yaw_rad is None else as_rows(yaw_rad, k, 1, "yaw_rad")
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
            reset_controllers(self._ctrl, self._x, sel.astype(np.int64), np.ascontiguousarray(yaw, dtype=np.float64),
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
        w = as_rows(rotor_speed_radps, sel.size, N_ROTORS, "rotor_speed_radps")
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
                as_rows(position_ned_m, k, 3, "position_ned_m")
            vel = np.zeros((k, 3)) if velocity_ned_mps is None else as_rows(velocity_ned_mps, k, 3,
                                                                             "velocity_ned_mps")
            acc = np.zeros((k, 3)) if accel_ned_mpss is None else as_rows(accel_ned_mpss, k, 3, "accel_ned_mpss")
            if np.any(np.isinf(pos)):
                raise ValueError(f"set_target: position_ned_m must be finite or NaN, got {pos!r}")
            if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
                raise ValueError(f"set_target: velocity/acceleration must be finite, got {vel!r}, {acc!r}")
        if yaw_rad is not None and yaw_rate_radps is not None:
            raise ValueError("set_target: give yaw_rad or yaw_rate_radps, not both")
        yaw = None if yaw_rad is None else as_rows(yaw_rad, k, 1, "yaw_rad")
        yaw_rate = None if yaw_rate_radps is None else as_rows(yaw_rate_radps, k, 1, "yaw_rate_radps")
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
        f = as_rows(force_n, sel.size, 1, "force_n")
        h = as_rows(from_heading_rad, sel.size, 1, "from_heading_rad")
        if not (np.all(np.isfinite(f)) and np.all(f >= 0.0) and np.all(np.isfinite(h))):
            raise ValueError(f"set_wind: force_n must be finite and >= 0 and the heading finite, got {f!r}, {h!r}")
        self._wind[sel, W_FORCE:W_FORCE + 3] = f[:, None] * heading_vectors(h)

    def set_wind_speed(self, idx: IndexLike = None, *, speed_mps: np.ndarray | float = 0.0,
                       from_heading_rad: np.ndarray | float = 0.0) -> None:
        """Wind given as air speed: the body-drag model turns the relative air velocity into force.
        Turbulence set afterwards (set_turbulence) is then an rms air speed."""
        sel = self._select(idx)
        v = as_rows(speed_mps, sel.size, 1, "speed_mps")
        h = as_rows(from_heading_rad, sel.size, 1, "from_heading_rad")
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
        s = as_rows(intensity, sel.size, 1, "intensity")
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
        step_kernel(int(n_steps), self._x, self._ctrl, self._tgt, self._flags, self._wind, self._keys,
                     self._counters, self._rotor_cmd, self._rotor_override, self._accel, self._wind_force, self._p,
                     self._af, self._geom,
                     self._mix, self._tau_scale, self._thrust_max, f_min, self._f_max, att_div, pos_div,
                     bool(o.motor_lag), bool(o.body_drag), bool(o.ground_contact), self.dt_s)
        self._steps += int(n_steps)
