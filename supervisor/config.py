"""The daemon's configuration: a YAML file, validated on load with errors naming file, field and expectation.

Every key has a default (see ``SCHEMA``, and docs/configuration.md generated from it), so an empty
file is valid. Angles and the like are given in the units their names carry; nothing here is in degrees.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mission.suggest import did_you_mean

if TYPE_CHECKING:
    from supervisor.policy import Contract

DEFAULT_CONFIG_PATH = Path("/etc/rl-supervisor/config.yaml")


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names the file, the field and what was expected."""


@dataclass(frozen=True)
class Key:
    """One configuration key: default, a check, and the words used when the check fails."""

    default: Any
    check: Callable[[Any], bool]
    expected: str
    doc: str


def _positive(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _nonneg(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0


def _int_range(lo: int, hi: int) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _one_of(*choices: str) -> Callable[[Any], bool]:
    return lambda v: v in choices


def _opt_str(v: Any) -> bool:
    return v is None or (isinstance(v, str) and v != "")


def _str(v: Any) -> bool:
    return isinstance(v, str) and v != ""


def _bool(v: Any) -> bool:
    return isinstance(v, bool)


def _opt_positive(v: Any) -> bool:
    return v is None or _positive(v)


# flight.end_action choices; "hold" and "brake" need no pilot at the sticks, "loiter" does
END_ACTIONS = ("hold", "brake", "loiter", "land", "rtl")

SCHEMA: dict[str, dict[str, Key]] = {
    "link": {
        "url": Key("udpout:127.0.0.1:14550", _str, "a MAVLink URL (udpin:HOST:PORT, udpout:HOST:PORT, "
                   "tcp:HOST:PORT or a serial DEVICE:BAUD)", "how to reach the autopilot"),
        "sysid": Key(1, _int_range(1, 255), "an integer 1..255",
                     "our MAVLink system id (a companion normally shares the autopilot's)"),
        "target_system": Key(1, _int_range(1, 255), "an integer 1..255", "the autopilot's system id"),
        "target_component": Key(1, _int_range(0, 255), "an integer 0..255", "the autopilot's component id"),
        "heartbeat_timeout_s": Key(3.0, _positive, "a number > 0",
                                   "no autopilot HEARTBEAT for this long (wall clock) = link lost"),
        "reconnect_after_s": Key(5.0, _positive, "a number > 0",
                                 "silence after which the transport is closed and reopened"),
        "reconnect_max_backoff_s": Key(5.0, _positive, "a number > 0", "longest pause between reconnect tries"),
        "signing_key_file": Key(None, _opt_str, "null or a path",
                                "MAVLink 2 signing key (32 raw bytes or 64 hex digits, file mode 0600); "
                                "when set, unsigned packets are refused"),
        "telemetry_rate_hz": Key(20.0, _positive, "a number > 0",
                                 "rate asked for LOCAL_POSITION_NED, ATTITUDE and POSITION_TARGET_LOCAL_NED "
                                 "(MAV_CMD_SET_MESSAGE_INTERVAL)"),
    },
    "policy": {
        "path": Key(None, _opt_str, "null or a path to an exported .npz policy", "null flies the plain legs"),
        "bounding_box_m": Key(20.0, _positive, "a number > 0",
                              "the contract's bounding box; set, it pins the policy file's (unset: the file's wins)"),
        "scaling_factor": Key(0.015, _positive, "a number in (0, 1]",
                              "the contract's scaling factor; set, it pins the policy file's (unset: the file's "
                              "wins; the shipped PPO policies' 0.015, evolved, td3 and the paper's 0.12)"),
        "steps_u": Key(31, _int_range(1, 100000), "an integer >= 1 (at most 100000)",
                       "physics steps (0.01 s) per action, setpoint period steps_u * 0.01 s; set, it pins the "
                       "policy file's (unset: the file's wins)"),
        "gain_mismatch": Key("warn", _one_of("warn", "refuse"), "'warn' or 'refuse'",
                             "what preflight does when the autopilot's gains differ from the trained ones"),
        "gain_tolerance": Key(0.01, _nonneg, "a number >= 0", "relative difference counted as a gain mismatch"),
    },
    "flight": {
        "takeoff": Key(False, _bool, "true or false", "arm and take off in GUIDED when the vehicle is landed"),
        "takeoff_alt_m": Key(10.0, _positive, "a number > 0", "take-off altitude above home"),
        "end_action": Key("hold", _one_of(*END_ACTIONS), "'hold', 'brake', 'loiter', 'land' or 'rtl'",
                          "what the vehicle does after the last leg: hold (stay in GUIDED at the last waypoint) "
                          "and brake hold without sticks; ArduPilot's LOITER follows the throttle stick and, with "
                          "it low or no pilot, descends and lands (DESIGN.md section 5)"),
        "on_link_return": Key("brake", _one_of("brake", "loiter"), "'brake' or 'loiter'",
                              "mode asked for when a lost link comes back (commanding never resumes by itself)"),
        "abort_mode": Key("brake", _one_of("brake", "loiter"), "'brake' or 'loiter'", "mode asked for on abort"),
        "on_corridor_breach": Key("brake", _one_of("brake", "loiter"), "'brake' or 'loiter'",
                                  "mode asked for when the vehicle leaves the corridor around its leg"),
        # LAND by default: past ANGLE_MAX every mode that holds a horizontal position (BRAKE, LOITER, GUIDED's hold)
        # leans at the limit and drifts downwind until the battery fails it safe, further away; RTL climbs to
        # RTL_ALT and flies home, which is upwind of a vehicle the wind has pushed away, so it cannot get there
        # either. LAND descends where the vehicle is: the drift goes on, but for the descent only, and it ends
        # on the ground (ArduPilot's LAND holds no altitude and needs no pilot; DESIGN.md section 5)
        "on_authority_lost": Key("land", _one_of("land", "brake", "rtl", "hold"), "'land', 'brake', 'rtl' or 'hold'",
                                 "what the vehicle does when the wind needs more lean than ANGLE_MAX leaves (see "
                                 "authority_*): land (descend where it is: the drift lasts the descent only), brake "
                                 "or hold (GUIDED at the current position; both lean at the limit and drift "
                                 "downwind), rtl (flies home, usually upwind: may not get there)"),
        "authority_lean_fraction": Key(0.9, lambda v: _positive(v) and v <= 1.0, "a number in (0, 1]",
                                       "the share of the autopilot's ANGLE_MAX (read at preflight) at which the lean "
                                       "counts as at the limit"),
        "authority_window_s": Key(3.0, _positive, "a number > 0",
                                  "autopilot seconds the lean must stay at the limit with no progress and no "
                                  "recovery before the flight stops as beyond authority"),
        "authority_min_progress_mps": Key(0.1, _finite, "a number (m/s)",
                                          "mean speed toward the leg's target (m/s) at or below which the vehicle "
                                          "makes no progress"),
        "authority_recover_s": Key(5.0, _positive, "a number > 0",
                                   "a vehicle at the lean limit whose acceleration toward the target (the "
                                   "velocity's trend over the window) would take longer than this to bring it back "
                                   "to authority_min_progress_mps is not recovering (an overshoot with authority "
                                   "left brakes and comes back sooner)"),
        "corridor_half_width_m": Key(None, _opt_positive, "null or a number > 0",
                                     "override of the legs' corridor half width"),
        "acceptance_radius_m": Key(None, _opt_positive, "null or a number > 0",
                                   "override of the legs' acceptance radius"),
        "max_offset_rate_mps": Key(30.0, _positive, "a number > 0",
                                   "fastest change of the policy's setpoint offset (the guard's rate limit); the "
                                   "default lets a trained policy jump corner to corner of its reach in one "
                                   "action, as in training; lower it to smooth a policy"),
        "telemetry_timeout_s": Key(0.5, _positive, "a number > 0",
                                   "LOCAL_POSITION_NED or ATTITUDE older than this (wall clock) = link lost"),
        "command_timeout_s": Key(0.5, _positive, "a number > 0", "deadline for each COMMAND_ACK"),
        "command_retries": Key(3, _int_range(0, 10), "an integer 0..10", "resends of a safe command without ACK"),
        "preflight_timeout_s": Key(15.0, _positive, "a number > 0",
                                   "how long preflight waits for telemetry, the mission and the parameters"),
        "takeoff_timeout_s": Key(60.0, _positive, "a number > 0", "autopilot seconds to reach take-off altitude"),
        "hold_yaw": Key(True, _bool, "true or false",
                        "send the yaw at flight start with every setpoint (type_mask 0x09F8) instead of "
                        "leaving yaw to the autopilot (0x0DF8)"),
        "leg_timeout_s": Key(120.0, _positive, "a number > 0",
                             "autopilot seconds one leg may take before the flight is aborted"),
    },
    "control": {
        "socket": Key("/run/rl-supervisor/control.sock", _str, "a path", "the local control socket (mode 0660)"),
    },
    "log": {
        "flight_dir": Key("/var/lib/rl-supervisor/flights", _str, "a path", "one JSON-lines flight log per flight"),
        "level": Key("info", _one_of("debug", "info", "warning", "error"), "debug, info, warning or error",
                     "log level of the daemon's stdout log (journald)"),
        "telemetry_every": Key(1, _int_range(1, 1000), "an integer >= 1 (at most 1000)",
                               "write every n-th LOCAL_POSITION_NED to the flight log"),
        "keep_flights": Key(100, _int_range(0, 1_000_000), "an integer >= 0 (at most 1000000)",
                            "flight logs kept in flight_dir (the oldest removed as a flight starts); 0 keeps all"),
    },
}


@dataclass(frozen=True)
class LinkSettings:
    """``link:``, typed (the keys, units and defaults are ``SCHEMA["link"]``'s)."""

    url: str
    sysid: int
    target_system: int
    target_component: int
    heartbeat_timeout_s: float
    reconnect_after_s: float
    reconnect_max_backoff_s: float
    signing_key_file: str | None
    telemetry_rate_hz: float


@dataclass(frozen=True)
class PolicySettings:
    """``policy:``, typed."""

    path: str | None
    bounding_box_m: float
    scaling_factor: float
    steps_u: int
    gain_mismatch: str
    gain_tolerance: float


@dataclass(frozen=True)
class FlightSettings:
    """``flight:``, typed."""

    takeoff: bool
    takeoff_alt_m: float
    end_action: str
    on_link_return: str
    abort_mode: str
    on_corridor_breach: str
    on_authority_lost: str
    authority_lean_fraction: float
    authority_window_s: float
    authority_min_progress_mps: float
    authority_recover_s: float
    corridor_half_width_m: float | None
    acceptance_radius_m: float | None
    max_offset_rate_mps: float
    telemetry_timeout_s: float
    command_timeout_s: float
    command_retries: int
    preflight_timeout_s: float
    takeoff_timeout_s: float
    hold_yaw: bool
    leg_timeout_s: float


@dataclass(frozen=True)
class ControlSettings:
    """``control:``, typed."""

    socket: str


@dataclass(frozen=True)
class LogSettings:
    """``log:``, typed."""

    flight_dir: str
    level: str
    telemetry_every: int
    keep_flights: int


@dataclass(frozen=True)
class Settings:
    """The whole configuration, typed: ``settings.flight.leg_timeout_s``."""

    link: LinkSettings
    policy: PolicySettings
    flight: FlightSettings
    control: ControlSettings
    log: LogSettings


#: the typed class of each section; its fields are the section's keys in ``SCHEMA``'s order (checked below)
SECTION_TYPES: dict[str, type] = {"link": LinkSettings, "policy": PolicySettings, "flight": FlightSettings,
                                  "control": ControlSettings, "log": LogSettings}


def _check_section_types() -> None:
    """``SCHEMA`` is the one source of the keys: a typed section that names other keys is a bug, found at import."""
    from dataclasses import fields

    for name, keys in SCHEMA.items():
        names = [f.name for f in fields(SECTION_TYPES[name])]
        if names != list(keys):
            raise RuntimeError(f"supervisor.config: {SECTION_TYPES[name].__name__} fields {names} "
                               f"differ from SCHEMA[{name!r}] keys {list(keys)}")


_check_section_types()


@dataclass
class Config:
    """The validated configuration: ``cfg.section[key]`` with every default filled in; ``cfg.settings`` typed."""

    source: str = "<defaults>"
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the keys of each section that the source set (the rest are defaults): a policy file's contract wins over
    #: a default, while a key set here pins it (DESIGN.md section 2). Computed from ``sections`` when not given.
    explicit: dict[str, frozenset[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.explicit:
            self.explicit = {name: frozenset(self.sections.get(name, {})) for name in SCHEMA}
        for name, keys in SCHEMA.items():
            merged = {k: spec.default for k, spec in keys.items()}
            merged.update(self.sections.get(name, {}))
            self.sections[name] = merged

    @property
    def link(self) -> dict[str, Any]:
        return self.sections["link"]

    @property
    def policy(self) -> dict[str, Any]:
        return self.sections["policy"]

    @property
    def flight(self) -> dict[str, Any]:
        return self.sections["flight"]

    @property
    def control(self) -> dict[str, Any]:
        return self.sections["control"]

    @property
    def log(self) -> dict[str, Any]:
        return self.sections["log"]

    @property
    def settings(self) -> Settings:
        """The sections as frozen dataclasses, made from the dicts as they are now (the CLI edits them after
        loading: take this once the configuration is final)."""
        return Settings(**{name: SECTION_TYPES[name](**self.sections[name]) for name in SCHEMA})

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {k: dict(v) for k, v in self.sections.items()}

    def contract(self) -> Contract:
        """The policy contract this configuration expects (a loaded policy must carry the same)."""
        from supervisor.policy import Contract

        p = self.settings.policy
        return Contract.with_box(p.bounding_box_m, scaling_factor=p.scaling_factor, steps_u=p.steps_u)


MIN_SAMPLES_PER_DEADLINE = 3


def validate(data: Any, source: str = "<config>") -> Config:
    """Check a parsed YAML document against ``SCHEMA``.

    :param data: the document (a mapping of sections, or None for an empty file).
    :param source: the file name used in error messages.
    :raises ConfigError: for the first problem found, naming ``source``, the field and what was expected.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: top level: expected a mapping of sections ({', '.join(sorted(SCHEMA))}), "
                          f"got {type(data).__name__}")
    sections: dict[str, dict[str, Any]] = {}
    for name, body in data.items():
        if name not in SCHEMA:
            raise ConfigError(f"{source}: {name}: unknown section{did_you_mean(name, SCHEMA)} "
                              f"(expected one of {', '.join(sorted(SCHEMA))})")
        if body is None:
            body = {}
        if not isinstance(body, Mapping):
            raise ConfigError(f"{source}: {name}: expected a mapping of keys, got {type(body).__name__}")
        out: dict[str, Any] = {}
        for key, value in body.items():
            spec = SCHEMA[name].get(key)
            if spec is None:
                raise ConfigError(f"{source}: {name}.{key}: unknown key{did_you_mean(key, SCHEMA[name])} "
                                  f"(expected one of {', '.join(sorted(SCHEMA[name]))})")
            if isinstance(value, int) and not isinstance(value, bool) and isinstance(spec.default, float):
                value = float(value)
            if not spec.check(value):
                choices = re.findall(r"'([^']+)'", spec.expected)  # the words of "'warn' or 'refuse'"
                raise ConfigError(f"{source}: {name}.{key}: expected {spec.expected}, got {value!r}"
                                  f"{did_you_mean(value, choices)}")
            out[key] = value
        sections[name] = out
    scaling = sections.get("policy", {}).get("scaling_factor", SCHEMA["policy"]["scaling_factor"].default)
    if scaling > 1:
        raise ConfigError(f"{source}: policy.scaling_factor: expected a number in (0, 1], got {scaling!r}")
    def value(section: str, key: str) -> Any:
        return sections.get(section, {}).get(key, SCHEMA[section][key].default)

    # at the requested rate, the telemetry deadline must span a few samples, or every gap is a "lost link"
    rate_hz, timeout_s = value("link", "telemetry_rate_hz"), value("flight", "telemetry_timeout_s")
    if rate_hz * timeout_s < MIN_SAMPLES_PER_DEADLINE:
        raise ConfigError(f"{source}: flight.telemetry_timeout_s {timeout_s:g} s spans only {rate_hz * timeout_s:g} "
                          f"samples at link.telemetry_rate_hz {rate_hz:g}: expected at least "
                          f"{MIN_SAMPLES_PER_DEADLINE} (a higher rate or a longer timeout)")
    return Config(source=source, sections=sections)


def load(path: str | Path = DEFAULT_CONFIG_PATH) -> Config:
    """Read and validate a YAML configuration file.

    :param path: the file; a missing default file is an error too (the message says so).
    :raises ConfigError: unreadable file, YAML syntax error or invalid content.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    return validate(data, str(path))


REFERENCE_BEGIN = "<!-- configuration reference: generated from supervisor/config.py SCHEMA -->"
REFERENCE_END = "<!-- end of the generated configuration reference -->"


def _yaml_value(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def reference_markdown() -> str:
    """The configuration reference: one table row per key of ``SCHEMA`` (docs/configuration.md holds it between
    ``REFERENCE_BEGIN`` and ``REFERENCE_END``; `python -m supervisor.config --write FILE` refreshes it)."""
    rows = [REFERENCE_BEGIN, "", "| key | default | allowed | meaning |", "|---|---|---|---|"]
    for section, keys in SCHEMA.items():
        for name, spec in keys.items():
            cells = (f"`{section}.{name}`", f"`{_yaml_value(spec.default)}`", spec.expected, spec.doc)
            rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join([*rows, "", REFERENCE_END]) + "\n"


def write_reference(path: str | Path) -> bool:
    """Replace the generated block of ``path`` with :func:`reference_markdown`; True if the file changed."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        start, end = text.index(REFERENCE_BEGIN), text.index(REFERENCE_END) + len(REFERENCE_END) + 1
    except ValueError:
        raise ConfigError(f"{path}: no generated configuration reference block to replace") from None
    new = text[:start] + reference_markdown() + text[end:]
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


if __name__ == "__main__":  # python -m supervisor.config [--write docs/configuration.md]
    import sys

    if sys.argv[1:2] == ["--write"] and len(sys.argv) == 3:
        print(f"{sys.argv[2]}: {'updated' if write_reference(sys.argv[2]) else 'already up to date'}")
    elif len(sys.argv) == 1:
        sys.stdout.write(reference_markdown())
    else:
        sys.exit("usage: python -m supervisor.config [--write docs/configuration.md]")
