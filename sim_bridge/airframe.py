"""Airframes: every physical constant the simulator uses, read from an airframe file.

An airframe file (``sim_bridge/airframes/*.yaml``) is one flat YAML mapping, the unit in every field's name and
the source on every line (RotorPy's params habit): mass, inertia, rotor geometry, thrust/torque coefficients,
rotor speed limit, motor lag, drag. ``load_airframe`` checks every field on load; a bad file is refused with one
line naming the file and the field. Shipped: the paper's Tarot T-18 (the default) and a generic 3 kg octocopter
matching ArduPilot SITL's ``octa`` model (with Copter's default gains in ``octa_3kg.parm`` beside it).

Frames: body FRD (x forward, y right, z down); arm angles from body x towards body y (right), ArduPilot's
convention; yaw_torque_sign is the sign of a rotor's reaction torque about body +z (ArduPilot's yaw factor:
clockwise -1, counter-clockwise +1).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

AIRFRAMES_DIR = Path(__file__).with_name("airframes")
TAROT_T18_PATH = AIRFRAMES_DIR / "tarot_t18.yaml"
OCTA_3KG_PATH = AIRFRAMES_DIR / "octa_3kg.yaml"

N_ROTORS = 8  # the compiled kernels' rotor count (physics.N_ROTORS)
# the hover throttle must lie in MOT_THST_HOVER's accepted range (sim_bridge.params)
HOVER_THROTTLE_RANGE = (0.125, 0.6875)

# field -> (kind, length or 0 for a scalar, smallest accepted value, the smallest is allowed)
_FIELDS: dict[str, tuple[str, int, float, bool]] = {
    "name": ("str", 0, 0.0, True),
    "mass_kg": ("float", 0, 0.0, False),
    "inertia_diag_kgm2": ("float", 3, 0.0, False),
    "gravity_mpss": ("float", 0, 0.0, False),
    "n_rotors": ("int", 0, 1, True),
    "arm_length_m": ("float", 0, 0.0, False),
    "arm_angle_frd_rad": ("float", N_ROTORS, -math.inf, False),
    "yaw_torque_sign": ("float", N_ROTORS, -1.0, True),
    "k_thrust_ns2": ("float", 0, 0.0, False),
    "k_drag_nms2": ("float", 0, 0.0, False),
    "rotor_speed_max_radps": ("float", 0, 0.0, False),
    "motor_time_constant_s": ("float", 0, 0.0, False),
    "drag_linear_ns_per_m": ("float", 3, 0.0, True),
    "drag_quadratic_ns2_per_m2": ("float", 3, 0.0, True),
    "angular_drag_nms_per_rad": ("float", 0, 0.0, True),
    "ground_friction_speed_mps": ("float", 0, 0.0, True),
}
AIRFRAME_FIELDS: tuple[str, ...] = tuple(_FIELDS)


def _number(value: object, kind: str) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if kind == "int" and float(value) != int(value):
        return None
    return float(value) if kind == "float" else int(value)


def _check_field(name: str, value: object) -> object:
    """One field's value, typed (floats, tuples of floats); :raises ValueError: the problem, naming the field."""
    kind, length, low, low_ok = _FIELDS[name]
    if kind == "str":
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"field {name!r}: expected a non-empty text, got {value!r}")
        return value
    items = value if length else [value]
    if length and (not isinstance(value, list | tuple) or len(value) != length):
        raise ValueError(f"field {name!r}: expected a list of {length} numbers, got {value!r}")
    out = []
    for item in items:
        v = _number(item, kind)
        if v is None or not math.isfinite(v):
            raise ValueError(f"field {name!r}: {item!r} is not a finite {'integer' if kind == 'int' else 'number'}")
        if v < low or (v == low and not low_ok):
            raise ValueError(f"field {name!r}: {v:g} must be {'>=' if low_ok else '>'} {low:g}")
        out.append(v)
    if name == "n_rotors" and out[0] != N_ROTORS:
        raise ValueError(f"field 'n_rotors': {out[0]} rotors; the simulator's kernels fly exactly {N_ROTORS}")
    if name == "yaw_torque_sign":
        if any(abs(v) != 1.0 for v in out):
            raise ValueError(f"field 'yaw_torque_sign': each sign must be +1 or -1, got {value!r}")
        if sum(out) != 0.0:
            raise ValueError(f"field 'yaw_torque_sign': {out.count(1.0)} rotors turn one way and "
                             f"{out.count(-1.0)} the other; yaw needs as many of each")
    return tuple(out) if length else out[0]


def validate_airframe(airframe: Mapping[str, object], source: str = "<airframe>") -> dict[str, object]:
    """Every field present, known, typed and in range; the airframe can hover within ArduPilot's range.

    :returns: the airframe with lists as tuples of floats
    :raises ValueError: one line naming ``source`` and the first bad field
    """
    if not isinstance(airframe, Mapping):
        raise ValueError(f"{source}: expected a mapping of airframe fields, got {type(airframe).__name__}")
    unknown = [k for k in airframe if k not in _FIELDS]
    if unknown:
        raise ValueError(f"{source}: unknown airframe field {unknown[0]!r} (known: {', '.join(AIRFRAME_FIELDS)})")
    missing = [k for k in _FIELDS if k not in airframe]
    if missing:
        raise ValueError(f"{source}: missing airframe field {missing[0]!r}")
    out: dict[str, object] = {}
    for name in AIRFRAME_FIELDS:
        try:
            out[name] = _check_field(name, airframe[name])
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
    hover = (out["mass_kg"] * out["gravity_mpss"]  # type: ignore[operator]
             / (out["n_rotors"] * out["k_thrust_ns2"] * out["rotor_speed_max_radps"] ** 2))  # type: ignore[operator]
    lo, hi = HOVER_THROTTLE_RANGE
    if not lo <= hover <= hi:
        raise ValueError(f"{source}: fields 'mass_kg', 'k_thrust_ns2', 'rotor_speed_max_radps' give a hover "
                         f"throttle of {hover:.3f}, outside ArduPilot's MOT_THST_HOVER range [{lo}, {hi}]")
    return out


def load_airframe(path: str | os.PathLike[str]) -> dict[str, object]:
    """Read and check an airframe file. :raises ValueError: naming the file (and the field) on any problem"""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"airframe file {p}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ValueError(f"{p}{where}: not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    return validate_airframe(data, str(p))


def resolve_airframe(airframe: Mapping[str, object] | str | os.PathLike[str] | None) -> dict[str, object]:
    """An airframe given as None (the T-18), a file path or a mapping of fields, checked."""
    if airframe is None:
        return dict(TAROT_T18)
    if isinstance(airframe, Mapping):
        return validate_airframe(airframe)
    return load_airframe(airframe)


TAROT_T18: dict[str, object] = load_airframe(TAROT_T18_PATH)


def scaled_airframe(airframe: Mapping[str, object] | str | os.PathLike[str] | None, *, mass_scale: float = 1.0,
                    motor_lag_scale: float = 1.0) -> dict[str, object]:
    """An airframe (as resolve_airframe takes it) heavier or lighter by ``mass_scale`` and with motors slower or
    faster by ``motor_lag_scale`` (its motor time constant times it), everything else (inertia, thrust) kept: a
    payload, or a motor, unlike the airframe's file; what BatchSim(airframe=...) takes. Checked as a file is."""
    fields = resolve_airframe(airframe)
    for name, scale in (("mass_scale", mass_scale), ("motor_lag_scale", motor_lag_scale)):
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scaled_airframe: {name}={scale!r} (expected a finite number > 0)")
    fields["mass_kg"] = float(fields["mass_kg"]) * mass_scale
    fields["motor_time_constant_s"] = float(fields["motor_time_constant_s"]) * motor_lag_scale
    return validate_airframe(fields, f"{fields.get('name', 'airframe')} (mass x{mass_scale:g}, motor lag "
                                     f"x{motor_lag_scale:g})")


def hover_rotor_speed_radps(airframe: Mapping[str, object] = TAROT_T18) -> float:
    """Rotor speed at which all rotors together carry the weight: sqrt(m*g / (n*k_T))."""
    weight_n = float(airframe["mass_kg"]) * float(airframe["gravity_mpss"])
    return float(np.sqrt(weight_n / (int(airframe["n_rotors"]) * float(airframe["k_thrust_ns2"]))))


def max_thrust_n(airframe: Mapping[str, object] = TAROT_T18) -> float:
    """Total thrust with every rotor at its maximum speed."""
    w = float(airframe["rotor_speed_max_radps"])
    return int(airframe["n_rotors"]) * float(airframe["k_thrust_ns2"]) * w * w


def hover_throttle(airframe: Mapping[str, object] = TAROT_T18) -> float:
    """Hover thrust as a fraction of the maximum thrust (ArduPilot's MOT_THST_HOVER for this airframe)."""
    return float(airframe["mass_kg"]) * float(airframe["gravity_mpss"]) / max_thrust_n(airframe)


def airframe_vector(airframe: Mapping[str, object] = TAROT_T18) -> np.ndarray:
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


def rotor_geometry(airframe: Mapping[str, object] = TAROT_T18) -> np.ndarray:
    """(8, 3): rotor x, y (m, FRD) and yaw-torque sign, in the rotor order of the kernels."""
    ang = np.asarray(airframe["arm_angle_frd_rad"], dtype=np.float64)
    arm = float(airframe["arm_length_m"])
    return np.stack([arm * np.cos(ang), arm * np.sin(ang), np.asarray(airframe["yaw_torque_sign"])], axis=1)
