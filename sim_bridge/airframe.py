"""Tarot T-18 octorotor: every physical constant the simulator uses, one plain dict, unit and source on every line.

Sources:
  [mr]  multirotor 0.5.0 (PyPI, hazrmard/multirotor) ``multirotor/models/tarott18.py`` — the paper's simulator.
  [g]   a guess, stated as such, for what that model lacks (motor lag, body drag, ground contact); each of these
        is switchable through ``sim_bridge.core.SimOptions``.

Frames: body FRD (x forward, y right, z down). [mr] uses a z-up body and world; its arm angles are measured
from x towards its +y (= our -y), so an arm at [mr] angle a sits at our FRD angle -a, and its yaw-torque sign
flips with the z axis. The rotors below are [mr]'s rotors, in [mr]'s order, expressed in FRD.
"""

from __future__ import annotations

import numpy as np

_MR_ARM_ANGLES_RAD = np.linspace(0.0, -2.0 * np.pi, num=8, endpoint=False) + 0.375 * np.pi  # [mr], z-up frame
_MR_CLOCKWISE = np.array([-1, 1, -1, 1, -1, 1, -1, 1], dtype=np.float64)  # [mr] "clockwise" flags

TAROT_T18: dict[str, object] = {
    "name": "Tarot T-18 octorotor (flat X8)",
    "mass_kg": 10.66,  # [mr] VehicleParams.mass
    "inertia_diag_kgm2": (0.2206, 0.2206, 0.4238),  # [mr] inertia_matrix (diagonal; products of inertia 0)
    "gravity_mpss": 9.81,  # [mr] SimulationParams.g
    "n_rotors": 8,  # [mr] eight 18-inch propellers
    "arm_length_m": 0.635,  # [mr] distances
    # FRD arm angles from body x towards body y (right): 67.5, 22.5, -22.5, ... deg in [mr]'s z-up frame, mirrored.
    "arm_angle_frd_rad": tuple(float(a) for a in -_MR_ARM_ANGLES_RAD),  # [mr] angles, mirrored into FRD
    # yaw reaction torque about body +z (down) per rotor = yaw_sign * k_drag * omega^2; [mr] applies
    # +clockwise * k_drag * omega^2 about its +z (up), i.e. the opposite sign about our +z.
    "yaw_torque_sign": tuple(float(-c) for c in _MR_CLOCKWISE),  # [mr] clockwise flags, sign flipped for FRD
    "k_thrust_ns2": 9.8419e-5,  # [mr] PropellerParams.k_thrust, N/(rad/s)^2: thrust = k * omega^2 (18-inch prop)
    "k_drag_nms2": 1.8503e-6,  # [mr] PropellerParams.k_drag, N*m/(rad/s)^2: reaction torque = k * omega^2
    "rotor_speed_max_radps": 700.0,  # issue 2 / [mr] get_vehicle_ability range 0..700 rad/s
    "motor_time_constant_s": 0.05,  # [g] first-order rotor-speed lag of an 18-inch prop on a ~100 kV motor
    # Body drag against the air, in body axes: F = -(lin * v_rel + quad * |v_rel| * v_rel) per axis.
    "drag_linear_ns_per_m": (0.5, 0.5, 1.0),  # [g] N/(m/s): induced/rotor drag, roughly 0.05 * m per axis
    "drag_quadratic_ns2_per_m2": (0.0, 0.0, 0.0),  # [g] off by default; ~0.18 (½·1.225·C_d 1.0·A 0.3 m²) to enable
    "angular_drag_nms_per_rad": 0.0,  # [g] rotational damping, off (the paper's model has none)
    "ground_friction_speed_mps": 0.0,  # [g] on the ground horizontal speed is zeroed (static friction)
}


def hover_rotor_speed_radps(airframe: dict[str, object] = TAROT_T18) -> float:
    """Rotor speed at which eight rotors carry the weight: sqrt(m*g / (n*k_T))."""
    weight_n = float(airframe["mass_kg"]) * float(airframe["gravity_mpss"])
    return float(np.sqrt(weight_n / (int(airframe["n_rotors"]) * float(airframe["k_thrust_ns2"]))))


def max_thrust_n(airframe: dict[str, object] = TAROT_T18) -> float:
    """Total thrust with every rotor at its maximum speed."""
    w = float(airframe["rotor_speed_max_radps"])
    return int(airframe["n_rotors"]) * float(airframe["k_thrust_ns2"]) * w * w


def hover_throttle(airframe: dict[str, object] = TAROT_T18) -> float:
    """Hover thrust as a fraction of the maximum thrust (ArduPilot's MOT_THST_HOVER for this airframe)."""
    return float(airframe["mass_kg"]) * float(airframe["gravity_mpss"]) / max_thrust_n(airframe)


def airframe_vector(airframe: dict[str, object] = TAROT_T18) -> np.ndarray:
    """The scalar constants packed in the order the compiled kernels read them (see physics.AF_*)."""
    ixx, iyy, izz = airframe["inertia_diag_kgm2"]
    dl = airframe["drag_linear_ns_per_m"]
    dq = airframe["drag_quadratic_ns2_per_m2"]
    return np.array([
        airframe["mass_kg"], ixx, iyy, izz, airframe["gravity_mpss"], airframe["k_thrust_ns2"],
        airframe["k_drag_nms2"], airframe["rotor_speed_max_radps"], airframe["motor_time_constant_s"],
        dl[0], dl[1], dl[2], dq[0], dq[1], dq[2], airframe["angular_drag_nms_per_rad"],
        1.0 / airframe["mass_kg"], 1.0 / ixx, 1.0 / iyy, 1.0 / izz,
    ], dtype=np.float64)


def rotor_geometry(airframe: dict[str, object] = TAROT_T18) -> np.ndarray:
    """(8, 3): rotor x, y (m, FRD) and yaw-torque sign, in the rotor order of the kernels."""
    ang = np.asarray(airframe["arm_angle_frd_rad"], dtype=np.float64)
    arm = float(airframe["arm_length_m"])
    return np.stack([arm * np.cos(ang), arm * np.sin(ang), np.asarray(airframe["yaw_torque_sign"])], axis=1)
