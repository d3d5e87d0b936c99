"""Every parameter of the simulated autopilot, named and scaled as ArduPilot Copter names and scales it.

Each entry: ArduPilot name, ArduPilot's default (Copter 4.6, checked against the parameter table of the
recorded SITL session in ../shared/reference), ArduPilot's units, the factor that turns the ArduPilot value
into SI (the compiled cascade only ever sees SI: radians, m, m/s, throttle fractions), a description and the
accepted range. Where the paper's limits differ from Copter's defaults (ANGLE_MAX 15 deg, WPNAV_SPEED 3 m/s,
position/velocity loops at 10 Hz) the paper wins, noted on the line. Names that ArduPilot does not have carry
the ``SIM_`` prefix. ``default.parm`` (next to this file) is the shipped tuned gain set applied on top.

``.parm`` files are ArduPilot's plain text format: one ``NAME,VALUE`` or ``NAME VALUE`` (or tab) per line,
``#`` starts a comment, blank lines ignored.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from mission.atomicfile import write_text_atomic

_CD = math.pi / 18000.0  # centidegrees -> rad
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class ParamSpec:
    """One ArduPilot-named parameter.

    :param name: ArduPilot's name (<= 16 characters, the MAVLink param_id limit)
    :param default: ArduPilot's default (or the paper's, noted in the description), ArduPilot units
    :param units: ArduPilot's units string
    :param si_factor: SI value = ArduPilot value * si_factor
    :param description: what it does here
    :param low: smallest accepted value (ArduPilot units)
    :param high: largest accepted value (ArduPilot units)
    """

    name: str
    default: float
    units: str
    si_factor: float
    description: str
    low: float
    high: float


_SPECS: tuple[ParamSpec, ...] = (
    # --- horizontal position controller (AC_PosControl) ---
    ParamSpec("PSC_POSXY_P", 1.0, "1/s", 1.0, "horizontal position error -> velocity gain (sqrt controller)",
              0.0, 10.0),
    ParamSpec("PSC_VELXY_P", 2.0, "1/s", 1.0, "horizontal velocity error -> acceleration", 0.0, 20.0),
    ParamSpec("PSC_VELXY_I", 1.0, "1/s^2", 1.0, "horizontal velocity integrator gain", 0.0, 20.0),
    ParamSpec("PSC_VELXY_D", 0.5, "", 1.0, "horizontal velocity derivative gain", 0.0, 5.0),
    ParamSpec("PSC_VELXY_IMAX", 1000.0, "cm/s/s", 0.01, "horizontal velocity integrator limit", 0.0, 4500.0),
    ParamSpec("PSC_VELXY_FF", 0.0, "", 1.0, "horizontal velocity target feed-forward into acceleration", 0.0, 6.0),
    ParamSpec("PSC_VELXY_FLTE", 5.0, "Hz", 1.0, "horizontal velocity error filter (0 = off)", 0.0, 100.0),
    ParamSpec("PSC_VELXY_FLTD", 5.0, "Hz", 1.0, "horizontal velocity derivative filter (0 = off)", 0.0, 100.0),
    ParamSpec("PSC_JERK_XY", 5.0, "m/s/s/s", 1.0, "horizontal jerk limit of the kinematic shaping", 1.0, 20.0),
    # --- vertical position controller ---
    ParamSpec("PSC_POSZ_P", 1.0, "1/s", 1.0, "altitude error -> climb rate gain (sqrt controller)", 0.0, 10.0),
    ParamSpec("PSC_VELZ_P", 5.0, "1/s", 1.0, "climb rate error -> vertical acceleration", 0.0, 20.0),
    ParamSpec("PSC_VELZ_I", 0.0, "1/s^2", 1.0, "climb rate integrator gain", 0.0, 20.0),
    ParamSpec("PSC_VELZ_IMAX", 1000.0, "cm/s/s", 0.01, "climb rate integrator limit", 0.0, 10000.0),
    ParamSpec("PSC_ACCZ_P", 0.5, "d%/(cm/s/s)", 0.1, "vertical acceleration error -> throttle", 0.0, 3.0),
    ParamSpec("PSC_ACCZ_I", 1.0, "d%/(cm/s)", 0.1, "vertical acceleration integrator gain", 0.0, 6.0),
    ParamSpec("PSC_ACCZ_D", 0.0, "d%/(cm/s/s/s)", 0.1, "vertical acceleration derivative gain", 0.0, 1.0),
    ParamSpec("PSC_ACCZ_IMAX", 800.0, "d%", 0.001, "vertical acceleration integrator limit (throttle)", 0.0, 1000.0),
    ParamSpec("PSC_ACCZ_FLTE", 20.0, "Hz", 1.0, "vertical acceleration error filter (0 = off)", 0.0, 100.0),
    ParamSpec("PSC_JERK_Z", 5.0, "m/s/s/s", 1.0, "vertical jerk limit of the kinematic shaping", 5.0, 50.0),
    # --- attitude controller (AC_AttitudeControl) ---
    ParamSpec("ATC_ANG_RLL_P", 4.5, "1/s", 1.0, "roll angle error -> roll rate (sqrt controller)", 0.0, 12.0),
    ParamSpec("ATC_ANG_PIT_P", 4.5, "1/s", 1.0, "pitch angle error -> pitch rate (sqrt controller)", 0.0, 12.0),
    ParamSpec("ATC_ANG_YAW_P", 4.5, "1/s", 1.0, "yaw angle error -> yaw rate (sqrt controller)", 0.0, 12.0),
    ParamSpec("ATC_ACCEL_R_MAX", 110000.0, "cdeg/s/s", _CD, "roll acceleration limit of the input shaping",
              0.0, 180000.0),
    ParamSpec("ATC_ACCEL_P_MAX", 110000.0, "cdeg/s/s", _CD, "pitch acceleration limit of the input shaping",
              0.0, 180000.0),
    ParamSpec("ATC_ACCEL_Y_MAX", 27000.0, "cdeg/s/s", _CD, "yaw acceleration limit of the input shaping",
              0.0, 72000.0),
    ParamSpec("ATC_INPUT_TC", 0.15, "s", 1.0, "attitude input time constant (0 = no input shaping)", 0.0, 1.0),
    ParamSpec("ATC_RATE_FF_ENAB", 1.0, "", 1.0, "1: feed the shaped target rates forward into the rate loop",
              0.0, 1.0),
    ParamSpec("ATC_RATE_R_MAX", 0.0, "deg/s", _DEG, "roll rate limit (0 = none)", 0.0, 1080.0),
    ParamSpec("ATC_RATE_P_MAX", 0.0, "deg/s", _DEG, "pitch rate limit (0 = none)", 0.0, 1080.0),
    ParamSpec("ATC_RATE_Y_MAX", 0.0, "deg/s", _DEG, "yaw rate limit (0 = none)", 0.0, 1080.0),
    ParamSpec("ATC_SLEW_YAW", 6000.0, "cdeg/s", _CD, "yaw target slew rate limit", 500.0, 18000.0),
    ParamSpec("ATC_RAT_RLL_P", 0.135, "", 1.0, "roll rate error -> roll output", 0.0, 2.0),
    ParamSpec("ATC_RAT_RLL_I", 0.135, "", 1.0, "roll rate integrator gain", 0.0, 2.0),
    ParamSpec("ATC_RAT_RLL_D", 0.0036, "", 1.0, "roll rate derivative gain", 0.0, 0.1),
    ParamSpec("ATC_RAT_RLL_IMAX", 0.5, "", 1.0, "roll rate integrator limit (output fraction)", 0.0, 1.0),
    ParamSpec("ATC_RAT_RLL_FLTD", 20.0, "Hz", 1.0, "roll rate derivative filter (0 = off)", 0.0, 100.0),
    ParamSpec("ATC_RAT_PIT_P", 0.135, "", 1.0, "pitch rate error -> pitch output", 0.0, 2.0),
    ParamSpec("ATC_RAT_PIT_I", 0.135, "", 1.0, "pitch rate integrator gain", 0.0, 2.0),
    ParamSpec("ATC_RAT_PIT_D", 0.0036, "", 1.0, "pitch rate derivative gain", 0.0, 0.1),
    ParamSpec("ATC_RAT_PIT_IMAX", 0.5, "", 1.0, "pitch rate integrator limit (output fraction)", 0.0, 1.0),
    ParamSpec("ATC_RAT_PIT_FLTD", 20.0, "Hz", 1.0, "pitch rate derivative filter (0 = off)", 0.0, 100.0),
    ParamSpec("ATC_RAT_YAW_P", 0.3, "", 1.0, "yaw rate error -> yaw output", 0.0, 2.5),
    ParamSpec("ATC_RAT_YAW_I", 0.02, "", 1.0, "yaw rate integrator gain", 0.0, 1.0),
    ParamSpec("ATC_RAT_YAW_IMAX", 0.5, "", 1.0, "yaw rate integrator limit (output fraction)", 0.0, 1.0),
    ParamSpec("ATC_RAT_YAW_FLTE", 2.5, "Hz", 1.0, "yaw rate error filter (0 = off)", 0.0, 100.0),
    # --- limits ---
    ParamSpec("ANGLE_MAX", 1500.0, "cdeg", _CD, "maximum lean angle (paper: pi/12; Copter default 3000)",
              1000.0, 8000.0),
    ParamSpec("WPNAV_SPEED", 300.0, "cm/s", 0.01, "horizontal speed limit in GUIDED/AUTO (paper: 3 m/s)",
              20.0, 2000.0),
    ParamSpec("WPNAV_ACCEL", 250.0, "cm/s/s", 0.01, "horizontal acceleration limit of the shaping", 50.0, 500.0),
    ParamSpec("WPNAV_SPEED_UP", 250.0, "cm/s", 0.01, "climb speed limit", 10.0, 1000.0),
    ParamSpec("WPNAV_SPEED_DN", 150.0, "cm/s", 0.01, "descent speed limit", 10.0, 500.0),
    ParamSpec("WPNAV_ACCEL_Z", 100.0, "cm/s/s", 0.01, "vertical acceleration limit of the shaping", 50.0, 500.0),
    ParamSpec("LAND_SPEED", 50.0, "cm/s", 0.01, "final descent speed of LAND (used by the MAVLink endpoint)",
              30.0, 200.0),
    # --- motors (AP_Motors) ---
    ParamSpec("MOT_THST_HOVER", 0.2711, "", 1.0, "hover throttle (thrust fraction); this airframe: m*g/T_max",
              0.125, 0.6875),
    ParamSpec("MOT_SPIN_ARM", 0.10, "", 1.0, "rotor speed fraction when armed and idle on the ground", 0.0, 0.2),
    ParamSpec("MOT_SPIN_MIN", 0.15, "", 1.0, "lowest rotor speed fraction in flight", 0.0, 0.3),
    ParamSpec("DISARM_DELAY", 10.0, "s", 1.0, "auto-disarm delay after landing (used by the MAVLink endpoint)",
              0.0, 127.0),
    # --- simulator-only (no ArduPilot equivalent) ---
    ParamSpec("SIM_POS_RATE_HZ", 10.0, "Hz", 1.0, "position and velocity loop rate (paper: 10 Hz); must "
              "divide the attitude rate", 1.0, 100.0),
    ParamSpec("SIM_ATT_RATE_HZ", 100.0, "Hz", 1.0, "attitude and rate loop rate (paper: 100 Hz); must divide "
              "1/dt", 1.0, 100.0),
)

SPECS: dict[str, ParamSpec] = {s.name: s for s in _SPECS}
PARAM_NAMES: tuple[str, ...] = tuple(s.name for s in _SPECS)
PARAM_INDEX: dict[str, int] = {s.name: i for i, s in enumerate(_SPECS)}
DEFAULT_PARM_PATH = Path(__file__).with_name("default.parm")


def ardupilot_defaults() -> dict[str, float]:
    """ArduPilot's own defaults (with the paper's limits), before the shipped tuned set."""
    return {s.name: float(s.default) for s in _SPECS}


def default_params() -> dict[str, float]:
    """The shipped parameter set: ArduPilot defaults overridden by ``default.parm`` (tuned for this airframe)."""
    values = ardupilot_defaults()
    if DEFAULT_PARM_PATH.exists():
        values.update(read_parm(DEFAULT_PARM_PATH))
    return values


def check_value(name: str, value: object, low: float, high: float, units: str = "") -> tuple[float | None, str]:
    """One parameter value against its range: the one range check of every parameter the simulator holds.

    :returns: (the value as a float, "") when acceptable, else (None, the problem in words)
    """
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None, f"{name}={value!r} is not a number"
    if not math.isfinite(v):
        return None, f"{name}={v} is not finite"
    if not low <= v <= high:
        return None, f"{name}={v:g} outside [{low:g}, {high:g}] {units}".rstrip()
    return v, ""


def validate(updates: Mapping[str, float]) -> dict[str, float]:
    """Check names and values; return them as floats.

    :param updates: ArduPilot names -> values in ArduPilot units
    :raises ValueError: naming every unknown name and every non-finite or out-of-range value
    """
    problems: list[str] = []
    out: dict[str, float] = {}
    for name, value in updates.items():
        spec = SPECS.get(name)
        if spec is None:
            problems.append(f"unknown parameter {name!r}")
            continue
        v, problem = check_value(name, value, spec.low, spec.high, spec.units)
        if v is None:
            problems.append(problem)
        else:
            out[name] = v
    if problems:
        raise ValueError("bad parameters: " + "; ".join(problems))
    return out


def check_consistency(values: Mapping[str, float], dt_s: float) -> None:
    """Cross-parameter checks (loop rates must divide each other and the physics rate).

    :raises ValueError: naming the parameters that disagree
    """
    phys_hz = 1.0 / dt_s
    att_hz = values["SIM_ATT_RATE_HZ"]
    pos_hz = values["SIM_POS_RATE_HZ"]
    att_div = phys_hz / att_hz
    pos_div = att_hz / pos_hz
    if abs(att_div - round(att_div)) > 1e-9:
        raise ValueError(f"SIM_ATT_RATE_HZ={att_hz:g} must divide the physics rate {phys_hz:g} Hz")
    if abs(pos_div - round(pos_div)) > 1e-9 or pos_hz > att_hz:
        raise ValueError(f"SIM_POS_RATE_HZ={pos_hz:g} must divide SIM_ATT_RATE_HZ={att_hz:g}")


def to_si(values: Mapping[str, float]) -> list[float]:
    """All parameters in SI, in PARAM_NAMES order (the vector the compiled cascade reads)."""
    return [float(values[s.name]) * s.si_factor for s in _SPECS]


def parse_parm(text: str, source: str = "<string>") -> dict[str, float]:
    """Parse ArduPilot ``.parm`` text.

    :param text: file contents
    :param source: file name for error messages
    :raises ValueError: naming the file and line of a malformed line
    """
    out: dict[str, float] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        if len(parts) != 2:
            raise ValueError(f"{source}:{lineno}: expected 'NAME,VALUE' or 'NAME VALUE', got {raw.strip()!r}")
        name, value = parts
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"{source}:{lineno}: value of {name} is not a number: {value!r}") from None
    return out


def read_parm(path: str | os.PathLike[str], *, check: bool = True) -> dict[str, float]:
    """Read an ArduPilot ``.parm`` file.

    :param path: the file
    :param check: validate names and ranges (unknown names raise); False returns every line as read
    :raises ValueError: malformed line, unknown name or bad value, naming the file
    """
    p = Path(path)
    values = parse_parm(p.read_text(), str(p))
    if check:
        try:
            values = validate(values)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
    return values


def format_parm(values: Mapping[str, float], header: Iterable[str] = ()) -> str:
    """ArduPilot ``.parm`` text (``NAME,VALUE`` lines, sorted by name), round-trippable exactly."""
    lines = [f"# {h}" for h in header]
    lines += [f"{name},{float(values[name])!r}" for name in sorted(values)]
    return "\n".join(lines) + "\n"


def write_parm(path: str | os.PathLike[str], values: Mapping[str, float], header: Iterable[str] = ()) -> None:
    """Write an ArduPilot ``.parm`` file (see format_parm), whole or not at all."""
    write_text_atomic(path, format_parm(values, header))
