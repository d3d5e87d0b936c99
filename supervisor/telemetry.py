"""The latest vehicle state, each part stamped with when it arrived (wall clock) and the autopilot's clock.

Only messages from the autopilot (target system and component) update it: a GCS's or another companion's
HEARTBEAT must never be mistaken for the vehicle's mode. Anything older than its deadline is stale, and
stale telemetry means a lost link (the executor stops commanding). A LOCAL_POSITION_NED whose position is
not finite is no position at all: it is counted, not used, so it ages the last usable one.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission.mavlink_vocab import CopterMode, mode_name

#: Copter mode numbers by name, for the mode names of the configuration (the enum is mission.mavlink_vocab's)
COPTER_MODES = {mode.name: int(mode) for mode in CopterMode}
MAV_MODE_FLAG_SAFETY_ARMED = 0x80
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MISSION_STATE_UNKNOWN, MISSION_STATE_NO_MISSION = 0, 1
_NON_VEHICLE_TYPES = {6, 18, 26, 27}  # GCS, ONBOARD_CONTROLLER, GIMBAL, ADSB: never the autopilot


def is_vehicle_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from a vehicle (not a GCS, companion, gimbal or ADS-B receiver sharing its ids)."""
    return msg.get_type() == "HEARTBEAT" and msg.type not in _NON_VEHICLE_TYPES


# an autopilot clock this far behind the latest one seen is a reboot, not a late sample from a second route
REBOOT_CLOCK_BACK_MS = 3000


@dataclass
class StatusText:
    rx_wall: float
    severity: int
    text: str


@dataclass
class Telemetry:
    """Latest state. ``*_rx`` are time.monotonic() of arrival (0 = never); ``*_boot_ms`` autopilot time.

    :param target_system: the autopilot's system id.
    :param target_component: the autopilot's component id.
    """

    target_system: int = 1
    target_component: int = 1
    position_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity_ned_mps: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    position_boot_ms: int = 0
    position_rx: float = 0.0
    euler_rad: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    rates_body_radps: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    attitude_boot_ms: int = 0
    attitude_rx: float = 0.0
    # the latest finite ATTITUDE yaw and when it came (0 = never): what a yaw hold falls back on
    last_finite_yaw_rad: float = math.nan
    last_finite_yaw_rx: float = 0.0
    # the latest LOCAL_POSITION_NED with a non-finite x, y or z (not used as a position), and which fields
    position_unusable_rx: float = 0.0
    position_unusable_fields: tuple[str, ...] = ()
    mode: int | None = None
    armed: bool = False
    system_status: int = 0
    heartbeat_rx: float = 0.0
    landed_state: int = 0
    landed_rx: float = 0.0
    home_lat_lon_alt: tuple[float, float, float] | None = None  # degrees, degrees, m AMSL
    home_ned_m: np.ndarray | None = None  # home in the local frame (HOME_POSITION x, y, z)
    home_rx: float = 0.0
    # MISSION_CURRENT: how many items the autopilot holds now (home excluded; None until heard, or when the
    # autopilot does not report it: total 0 with mission_state UNKNOWN); MISSION_COUNT: the last one it sent us
    mission_total: int | None = None
    mission_current_rx: float = 0.0
    mission_count: int | None = None
    mission_count_rx: float = 0.0
    # POSITION_TARGET_LOCAL_NED: the GUIDED target the autopilot flies to (only sent in GUIDED), NED m
    target_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    target_type_mask: int = 0
    target_rx: float = 0.0
    target_boot_ms: int = 0  # the report's autopilot time: what the target was then
    # RC_CHANNELS: the RC input the autopilot sees (receiver or RC_CHANNELS_OVERRIDE); chancount 0 = no receiver
    rc_chancount: int = 0
    rc_throttle_pwm: int = 0  # chan3_raw (RCMAP_THROTTLE's default channel), µs
    rc_rx: float = 0.0
    boot_ms: int = 0  # the latest autopilot time seen in any message (since the last reboot)
    reboots: int = 0  # autopilot reboots seen (its clock went back by REBOOT_CLOCK_BACK_MS or more)
    statustexts: collections.deque[StatusText] = field(default_factory=lambda: collections.deque(maxlen=50))
    counts: collections.Counter[str] = field(default_factory=collections.Counter)

    def is_from_autopilot(self, msg: Any) -> bool:
        return msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component

    def update(self, msg: Any, t_rx: float) -> bool:
        """Fold one message in. Returns True when it came from the autopilot and was used."""
        if not self.is_from_autopilot(msg):
            return False
        kind = msg.get_type()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and boot_ms < self.boot_ms - REBOOT_CLOCK_BACK_MS:
            self._rebooted()
        if boot_ms is not None and boot_ms > self.boot_ms:
            self.boot_ms = int(boot_ms)
        if kind == "LOCAL_POSITION_NED":
            bad = tuple(name for name in ("x", "y", "z") if not math.isfinite(getattr(msg, name)))
            if bad:  # a failed estimate, not a position: the last usable one goes stale as if none came
                self.position_unusable_rx, self.position_unusable_fields = t_rx, bad
                self.counts["LOCAL_POSITION_NED unusable"] += 1
                return False
            self.position_ned_m = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
            self.velocity_ned_mps = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
            self.position_boot_ms = int(msg.time_boot_ms)
            self.position_rx = t_rx
        elif kind == "ATTITUDE":
            self.euler_rad = np.array([msg.roll, msg.pitch, msg.yaw], dtype=np.float64)
            self.rates_body_radps = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=np.float64)
            self.attitude_boot_ms = int(msg.time_boot_ms)
            self.attitude_rx = t_rx
            if math.isfinite(msg.yaw):
                self.last_finite_yaw_rad, self.last_finite_yaw_rx = float(msg.yaw), t_rx
        elif kind == "HEARTBEAT":
            if not is_vehicle_heartbeat(msg):
                return False
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.system_status = int(msg.system_status)
            self.heartbeat_rx = t_rx
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
            self.landed_rx = t_rx
        elif kind == "HOME_POSITION":
            self.home_lat_lon_alt = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self.home_ned_m = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
            self.home_rx = t_rx
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.target_ned_m = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
            self.target_type_mask = int(msg.type_mask)
            self.target_rx = t_rx
            self.target_boot_ms = int(msg.time_boot_ms)
        elif kind == "MISSION_CURRENT":
            total, state = int(getattr(msg, "total", 0) or 0), int(getattr(msg, "mission_state", 0) or 0)
            self.mission_total = None if (total == 0 and state == MISSION_STATE_UNKNOWN) else total
            self.mission_current_rx = t_rx
        elif kind == "MISSION_COUNT":
            if int(getattr(msg, "mission_type", 0) or 0) != 0:  # a fence or rally list, not the mission
                return False
            self.mission_count = int(msg.count)
            self.mission_count_rx = t_rx
        elif kind == "RC_CHANNELS":
            self.rc_chancount = int(msg.chancount)
            self.rc_throttle_pwm = int(msg.chan3_raw)
            self.rc_rx = t_rx
        elif kind == "STATUSTEXT":
            self.statustexts.append(StatusText(t_rx, int(msg.severity), str(msg.text)))
        else:
            return False
        self.counts[kind] += 1
        return True

    def _rebooted(self) -> None:
        """A rebooted autopilot has a new EKF origin and sets home anew: what the old boot said is void."""
        self.reboots += 1
        self.boot_ms = 0
        self.home_lat_lon_alt = None
        self.home_ned_m = None
        self.home_rx = 0.0
        self.landed_rx = 0.0

    # freshness (wall clock) ----------------------------------------------------------------------------
    @staticmethod
    def age_s(rx: float, now: float | None = None) -> float:
        if rx == 0.0:
            return math.inf
        return (time.monotonic() if now is None else now) - rx

    def heartbeat_fresh(self, timeout_s: float, now: float | None = None) -> bool:
        return self.age_s(self.heartbeat_rx, now) <= timeout_s

    def state_fresh(self, timeout_s: float, now: float | None = None) -> bool:
        """Position and attitude both younger than ``timeout_s``: enough to build an observation."""
        return self.age_s(self.position_rx, now) <= timeout_s and self.age_s(self.attitude_rx, now) <= timeout_s

    @property
    def landed(self) -> bool:
        """On the ground per EXTENDED_SYS_STATE, or (without it) disarmed."""
        if self.landed_rx:
            return self.landed_state == MAV_LANDED_STATE_ON_GROUND or not self.armed
        return not self.armed

    def snapshot(self) -> dict[str, Any]:
        """A JSON-friendly view for the status command and the flight log."""
        def arr(a: np.ndarray | None) -> list[float] | None:
            return None if a is None else [round(float(v), 4) for v in a]

        return {
            "boot_s": self.boot_ms / 1000.0,
            "position_ned_m": arr(self.position_ned_m),
            "velocity_ned_mps": arr(self.velocity_ned_mps),
            "euler_rad": arr(self.euler_rad),
            "rates_body_radps": arr(self.rates_body_radps),
            "mode": mode_name(self.mode),
            "armed": self.armed,
            "landed_state": self.landed_state,
        }
