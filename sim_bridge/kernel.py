"""The compiled step of a batch: per vehicle, wind, the cascade at its loop rates, RK4 physics, ground contact and
the land detector, over n steps in one call (``step_kernel``), plus the per-vehicle flag layout (``F_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bridge.attitude import attitude_update
from sim_bridge.autopilot import (
    C_THR,
    P_MOT_SPIN_ARM,
    P_MOT_THST_HOVER,
    T_POS,
    T_VEL,
    controller_reset,
    position_update,
)
from sim_bridge.physics import (
    AF_KT,
    AF_WMAX,
    N_ROTORS,
    RK4_WORK,
    X_POS,
    X_QUAT,
    X_VEL,
    ground_contact,
    quat_to_euler,
    rk4_step,
)
from sim_bridge.wind import wind_sample

# per-vehicle integer flags
F_ARMED = 0
F_LANDED = 1
F_CONTACT = 2
F_LAND_COUNT = 3  # physics steps the land detector's condition has held
F_TICK = 4  # physics steps since the controller was (re)started: phases the loop rates
F_OPEN_LOOP = 5  # 1: rotors follow rotor_override (a motor test / cross-check), the cascade is bypassed
NF = 6

# numba keys the on-disk cache of a compiled function on its own source file only, but the kernel below also
# carries the compiled code of these files; their digest is written here so that editing any of them changes
# this file and so invalidates the cached kernel (tests/unit/test_sim_core.py checks every digest is current).
KERNEL_SOURCE_FILES = ("physics.py", "autopilot.py", "attitude.py", "shaping.py", "wind.py", "params.py")
KERNEL_SOURCES_SHA256 = "67afb2286dd8302c69d3f74cd6b0dd8543d36912b4e0b80cce31c73abfe07d8d"


def sources_digest(files: tuple[str, ...]) -> str:
    """sha256 over the bytes of the named files of this package, in order."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for name in files:
        h.update((Path(__file__).with_name(name)).read_bytes())
    return h.hexdigest()


LAND_DETECTOR_TRIGGER_S = 1.0  # ArduPilot LAND_DETECTOR_TRIGGER_SEC
TAKEOFF_MIN_CLIMB_M = 0.05  # a landed vehicle lifts off once its target is this far above it


@njit(cache=True, error_model="numpy")
def _wants_takeoff(t: np.ndarray, z: float) -> bool:
    if not math.isnan(t[T_POS + 2]):
        return t[T_POS + 2] < z - TAKEOFF_MIN_CLIMB_M
    return t[T_VEL + 2] < -TAKEOFF_MIN_CLIMB_M


@njit(cache=True, error_model="numpy")
def step_kernel(n_steps: int, x: np.ndarray, ctrl: np.ndarray, tgt: np.ndarray, flags: np.ndarray,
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
def reset_controllers(ctrl: np.ndarray, x: np.ndarray, sel: np.ndarray, yaw: np.ndarray, throttle: float) -> None:
    for row in range(sel.size):
        i = sel[row]
        controller_reset(ctrl[i], x[i], 0.0, 0.0, yaw[row], throttle)
