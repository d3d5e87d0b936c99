"""The vehicle layer: ArduPilot Copter's flight modes, arming, GUIDED targets and failsafes over one BatchSim.

No MAVLink framing here: the protocol layer (``server.py``) decodes messages and calls these methods, which
answer with MAV_RESULT codes and report what ArduPilot would say through :class:`VehicleEvents`
(STATUSTEXT lines for the clients, log lines for the operator). Behaviour follows ArduCopter 4.6
(mode_guided.cpp, mode_land.cpp, mode_rtl.cpp, mode_loiter.cpp, AP_Arming_Copter.cpp, events.cpp) as far as a
simulator can; RC input is SITL's idle transmitter plus a GCS's RC_CHANNELS_OVERRIDE (``rc.py``). Where a detail
is simplified, the docstring says so.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from mission.mavlink_vocab import (
    MAV_FRAME_BODY_NED,
    MAV_FRAME_BODY_OFFSET_NED,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
    CopterMode,
    mode_name,
)
from sim_bridge.endpoint.geo import GeoOrigin, check_latlng
from sim_bridge.endpoint.params import ParamTable
from sim_bridge.endpoint.rc import (
    RC_OPTIONS_ARMING_CHECK_THROTTLE,
    THROTTLE_CHANNEL,
    RcInput,
    pilot_climb_rate_cms,
    throttle_control_in,
    throttle_mid,
)

log = logging.getLogger("sim_bridge.endpoint")

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0

# position_target type_mask bits (common.xml POSITION_TARGET_TYPEMASK)
MASK_POS = 0x007
MASK_VEL = 0x038
MASK_ACC = 0x1C0
MASK_FORCE = 0x200
MASK_YAW = 0x400
MASK_YAW_RATE = 0x800


ABSURD_LIMIT = 1000.0  # ArduPilot's sane_vel_or_acc_vector bound (m/s, m/s/s)
ABSURD_POSITION_M = 1.0e6  # a local target farther than this is garbage, not a destination

TAKEOFF_DONE_TOLERANCE_M = 0.2
RTL_CLIMB_TOLERANCE_M = 0.3
RTL_HOME_STOPPED_MPS = 0.3


Mode = CopterMode  # the simulated ones are listed in SIMULATED_MODES


SIMULATED_MODES = frozenset({Mode.STABILIZE, Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.LAND, Mode.BRAKE,
                             Mode.POSHOLD})
# modes that hold position with the sticks centred and take their climb rate from the throttle stick
# (get_pilot_desired_climb_rate): with the stick low they descend at PILOT_SPEED_DN and land
POSITION_HOLD_MODES = frozenset({Mode.LOITER, Mode.POSHOLD})
# Mode::has_manual_throttle (of the simulated modes): arming needs the throttle at zero
MANUAL_THROTTLE_MODES = frozenset({Mode.STABILIZE, Mode.ACRO})
# Mode::allows_GCS_or_SCR_arming_with_throttle_high: a GCS may arm these with the throttle above its deadband
GCS_ARM_THROTTLE_HIGH_MODES = frozenset({Mode.GUIDED, Mode.AUTO})
# modes that run the mission (Mode::requires_mission(), MISSION_CURRENT.mission_mode = 1)
MISSION_MODES = frozenset({Mode.AUTO})
# HEARTBEAT base_mode gets MAV_MODE_FLAG_GUIDED_ENABLED in these (ArduCopter GCS_Mavlink.cpp)
GUIDED_FLAG_MODES = frozenset({Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.AVOID_ADSB, Mode.GUIDED, Mode.CIRCLE,
                               Mode.POSHOLD, Mode.BRAKE, Mode.SMART_RTL, Mode.FOLLOW, Mode.ZIGZAG, Mode.AUTO_RTL})
REQUIRES_GPS = frozenset({Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.BRAKE, Mode.CIRCLE, Mode.POSHOLD,
                          Mode.DRIFT, Mode.SMART_RTL, Mode.FOLLOW, Mode.ZIGZAG, Mode.AUTO_RTL})
NOT_ARMABLE = frozenset({Mode.AUTO, Mode.RTL, Mode.LAND, Mode.BRAKE, Mode.SMART_RTL, Mode.AVOID_ADSB,
                         Mode.AUTO_RTL, Mode.CIRCLE})


class GuidedSubmode(Enum):
    """ModeGuided::SubMode, as POSITION_TARGET_LOCAL_NED reports it."""

    TAKEOFF = "takeoff"
    POS = "pos"
    POSVELACCEL = "posvelaccel"
    VELACCEL = "velaccel"
    ACCEL = "accel"


# the type_mask POSITION_TARGET_LOCAL_NED reports per submode (ArduCopter send_position_target_local_ned)
SUBMODE_REPORT_MASK = {
    GuidedSubmode.TAKEOFF: 0x0DF8,
    GuidedSubmode.POS: 0x0DF8,
    GuidedSubmode.POSVELACCEL: 0x0C00,
    GuidedSubmode.VELACCEL: 0x0C07,
    GuidedSubmode.ACCEL: 0x0C3F,
}


GUID_OPTION_WPNAV_FOR_POSITION = 1 << 6


@dataclass
class BootSchedule:
    """Simulated seconds after start at which SITL's start-up milestones happen (compressed, same order).

    :param gps_lock_s: GPS detected and 3D fix
    :param origin_s: EKF origin set (and home with it): LOCAL_POSITION_NED / HOME_POSITION start
    :param position_ok_s: EKF uses GPS: position estimate good, arming in GPS modes allowed
    """

    gps_lock_s: float = 0.5
    origin_s: float = 1.5
    position_ok_s: float = 2.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.gps_lock_s <= self.origin_s <= self.position_ok_s:
            raise ValueError(f"boot schedule must be ordered gps_lock <= origin <= position_ok, got {self}")


@dataclass
class GuidedTarget:
    """What GUIDED is tracking (NED about the EKF origin, SI)."""

    submode: GuidedSubmode = GuidedSubmode.VELACCEL
    position_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_ned_mpss: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None
    updated_s: float = 0.0
    timed_out: bool = False
    integrated_s: float = 0.0  # acceleration targets: the velocity target is integrated up to here
    applied: bool = False  # handed to the cascade (not while the vehicle was still on the ground)


class VehicleEvents:
    """Where the vehicle's words go: STATUSTEXT to every client, a log line for the operator.

    :param statustext: called with (severity, text) for each STATUSTEXT
    :param broadcast: called with a message name ("HOME_POSITION", "GPS_GLOBAL_ORIGIN", "MISSION_CURRENT",
        "MISSION_ITEM_REACHED:<seq>") that should go to every client now
    """

    def __init__(self, statustext: Callable[[int, str], None], broadcast: Callable[[str], None]) -> None:
        self.statustext = statustext
        self.broadcast = broadcast


class Vehicle:
    """ArduPilot Copter behaviour around ``sim`` (a ``BatchSim`` with n = 1).

    :param sim: the physics and cascade
    :param params: the parameter table (read live: GUID_TIMEOUT, DISARM_DELAY, FS_GCS_* ...)
    :param home: where the vehicle stands at start (becomes EKF origin and home once the EKF is ready)
    :param events: sink for STATUSTEXT and broadcasts
    :param boot: start-up milestone times
    """

    def __init__(self, sim: Any, params: ParamTable, home: GeoOrigin, events: VehicleEvents,
                 boot: BootSchedule | None = None) -> None:
        if sim.n != 1:
            raise ValueError(f"the MAVLink endpoint drives one vehicle, got a BatchSim with n={sim.n}")
        self.sim = sim
        self.params = params
        self.start_location = home
        self.events = events
        self.boot = boot or BootSchedule()
        self.boot_offset_s = 0.0  # simulated time of the last (re)boot: the autopilot's clock starts there
        self._start_yaw_rad = float(sim.euler_rad[0, 2])
        self._boot_state()

    def _boot_state(self) -> None:
        """The autopilot's state as it boots (at start and after a reboot: RAM only, nothing persists)."""
        self.mode: int = Mode.STABILIZE
        self.origin: GeoOrigin | None = None
        self.home: GeoOrigin | None = None
        self.home_ned_m = np.zeros(3)
        self.gps_fix = False
        self.position_ok = False
        self.guided = GuidedTarget()
        # ModeGuided's guided_pos_target_cm, what POSITION_TARGET_LOCAL_NED reports in the position submodes: set
        # by position (and pos-vel-accel) targets, kept across mode changes; not by those flown with WPNav
        # (GUID_OPTIONS bit 6), which leave it as it was (zeros since boot if never set)
        self.guided_pos_report_ned_m = np.zeros(3)
        self.takeoff_target_ned_m: np.ndarray | None = None
        self.wp_target_ned_m: np.ndarray | None = None  # for POSITION_TARGET_GLOBAL_INT
        self.landing_xy_ned_m: np.ndarray | None = None
        self.failsafe_gcs = False
        self.heartbeat_seen_s: dict[int, float] = {}  # last HEARTBEAT time per source sysid
        self._landed_since_s: float | None = None
        self._rtl: _RtlState | None = None
        self.mission = _MissionRunner(self)
        self.speed_overrides: dict[str, float] = {}  # DO_CHANGE_SPEED, cm/s, until the mode changes
        self.guided_paused = False  # ModeGuided::_paused (DO_PAUSE_CONTINUE)
        self.rc = RcInput()  # overrides are RAM: gone after a reboot
        self._pilot_climb_mps = 0.0  # the throttle stick's climb rate the throttle-following mode flies now
        self._kin_time_s = -1.0
        self._kin: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = (np.zeros(3),) * 4

    # -- state -------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """The autopilot's clock (time since boot, s): what time_boot_ms and every timeout run on."""
        return float(self.sim.time_s) - self.boot_offset_s

    @property
    def armed(self) -> bool:
        return bool(self.sim.armed[0])

    @property
    def landed(self) -> bool:
        return bool(self.sim.landed[0])

    def _kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, Euler angles, body rates of vehicle 0, read once per simulated instant."""
        t = self.sim.time_s
        if self._kin_time_s != t:
            self._kin = (np.asarray(self.sim.position_ned_m[0], dtype=float),
                         np.asarray(self.sim.velocity_ned_mps[0], dtype=float),
                         np.asarray(self.sim.euler_rad[0], dtype=float),
                         np.asarray(self.sim.rates_body_radps[0], dtype=float))
            self._kin_time_s = t
        return self._kin

    @property
    def position_ned_m(self) -> np.ndarray:
        return self._kinematics()[0].copy()

    @property
    def velocity_ned_mps(self) -> np.ndarray:
        return self._kinematics()[1].copy()

    @property
    def euler_rad(self) -> np.ndarray:
        """roll, pitch, yaw"""
        return self._kinematics()[2].copy()

    @property
    def rates_body_radps(self) -> np.ndarray:
        return self._kinematics()[3].copy()

    @property
    def yaw_rad(self) -> float:
        return float(self._kinematics()[2][2])

    def altitude_above_home_m(self) -> float:
        return float(self.home_ned_m[2] - self.position_ned_m[2])

    def base_mode(self) -> int:
        flags = 0x51  # CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED
        if self.mode in GUIDED_FLAG_MODES:
            flags |= 0x08
        if self.armed:
            flags |= 0x80
        return flags

    def system_status(self) -> int:
        if self.failsafe_gcs:
            return 5  # MAV_STATE_CRITICAL
        return 3 if self.landed else 4  # STANDBY / ACTIVE

    def landed_state(self) -> int:
        if self.landed and not self._taking_off():
            return LANDED_ON_GROUND
        if self._is_landing():
            return LANDED_LANDING
        if self._taking_off():
            return LANDED_TAKEOFF
        return LANDED_IN_AIR

    def _taking_off(self) -> bool:
        if not self.armed:
            return False
        if self.mode == Mode.GUIDED and self.guided.submode == GuidedSubmode.TAKEOFF:
            return self.takeoff_target_ned_m is not None
        return self.mode == Mode.AUTO and self.mission.is_taking_off()

    def _is_landing(self) -> bool:
        if self.mode == Mode.LAND:
            return True
        if self.mode == Mode.RTL and self._rtl is not None:
            return self._rtl.phase == "land"
        return self.mode == Mode.AUTO and self.mission.is_landing()

    def say(self, severity: int, text: str) -> None:
        self.events.statustext(severity, text)

    # -- RC input ---------------------------------------------------------------------------------------------
    def rc_override(self, values: list[int]) -> None:
        """RC_CHANNELS_OVERRIDE from SYSID_MYGCS (the server checks the sender)."""
        self.rc.override(values, self.time_s)

    def rc_channels(self) -> list[int]:
        """chan1..chan18 (µs) as the autopilot reads them now."""
        return self.rc.channels(self.time_s, self.params.get("RC_OVERRIDE_TIME"))

    def throttle_control_in(self) -> int:
        """The throttle channel's control_in, 0..1000."""
        pwm = self.rc.pwm(THROTTLE_CHANNEL, self.time_s, self.params.get("RC_OVERRIDE_TIME"))
        p = self.params
        return throttle_control_in(pwm, int(p.get("RC3_MIN")), int(p.get("RC3_MAX")), int(p.get("RC3_DZ")))

    def pilot_climb_rate_mps(self) -> float:
        """Copter::get_pilot_desired_climb_rate from the throttle stick, m/s, up positive."""
        p = self.params
        mid = throttle_mid(int(p.get("RC3_MIN")), int(p.get("RC3_MAX")), int(p.get("RC3_DZ")))
        return 0.01 * pilot_climb_rate_cms(self.throttle_control_in(), mid, int(p.get("THR_DZ")),
                                           p.get("PILOT_SPEED_UP"), p.get("PILOT_SPEED_DN"))

    def _pilot_speed_limits(self) -> dict[str, float]:
        """The vertical limits of the throttle-following modes (pos_control's max speed z), cm/s."""
        up = self.params.get("PILOT_SPEED_UP")
        return {"WPNAV_SPEED_UP": up, "WPNAV_SPEED_DN": self.params.get("PILOT_SPEED_DN") or up}

    # -- coordinates ---------------------------------------------------------------------------------------
    def ned_from_global(self, lat_e7: float, lon_e7: float, alt_m: float, frame: int) -> np.ndarray | None:
        """NED (about the EKF origin) of a global position; None when the frame is not a global frame.

        Terrain frames use the flat simulated ground at home altitude (SITL's terrain would differ).
        """
        if self.origin is None:
            return None
        north, east = self.origin.ne_from_latlon(lat_e7, lon_e7)
        if frame in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT):
            down = -(alt_m - self.origin.alt_amsl_m)
        elif frame in (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                       MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            down = self.home_ned_m[2] - alt_m
        else:
            return None
        return np.array([north, east, down])

    def global_from_ned(self, ned_m: np.ndarray) -> tuple[int, int, float]:
        """(lat_e7, lon_e7, alt_amsl_m) of a NED point; needs the origin."""
        assert self.origin is not None
        lat, lon = self.origin.latlon_from_ne(float(ned_m[0]), float(ned_m[1]))
        return lat, lon, self.origin.alt_amsl_m - float(ned_m[2])

    # -- start-up -----------------------------------------------------------------------------------------
    def reboot(self) -> None:
        """AP_Vehicle::reboot, as SITL does it (the process starts again): the clock restarts at 0, the physics
        starts again disarmed on the ground at the start location (motors stop first, as on a forced reboot in
        flight), and everything the autopilot kept in RAM is gone: mode STABILIZE, no EKF origin and no home
        until the boot milestones pass again, GUIDED targets, failsafe state and the GCS heartbeats seen.
        Parameters (the table) and the stored mission (the mission server's items) persist."""
        items = list(self.mission.items)
        if self.armed:
            self.sim.disarm(0)
        self._clear_speed_overrides()
        self.sim.reset(0, position_ned_m=np.zeros(3), yaw_rad=self._start_yaw_rad)
        self.boot_offset_s = float(self.sim.time_s)
        self._boot_state()
        self.mission.items = items
        log.info("rebooted: autopilot clock 0, vehicle on the ground at the start location, home cleared")

    def boot_messages(self) -> None:
        """STATUSTEXTs of t = 0."""
        self.say(SEV_INFO, "ArduPilot Ready")

    @staticmethod
    def banner() -> list[tuple[int, str]]:
        """GCS_MAVLINK::send_banner's (severity, text) lines, which ArduPilot sends when a GCS asks for the
        parameter list: on that GCS's link only (GCS_MAVLINK::send_text sends to ``1 << chan``)."""
        return [(SEV_INFO, "ArduCopter V4.6.0-dev (sim-bridge)"), (SEV_INFO, "Frame: OCTA/X (Tarot T-18, simulated)")]

    def _boot_update(self) -> None:
        t = self.time_s
        if not self.gps_fix and t >= self.boot.gps_lock_s:
            self.gps_fix = True
            self.say(SEV_INFO, "GPS 1: detected u-blox")
        if self.origin is None and t >= self.boot.origin_s:
            self.origin = self.start_location
            self.say(SEV_INFO, "EKF3 IMU0 origin set")
            self._set_home_here(announce=False)
            self.say(SEV_INFO, f"Field Elevation Set: {self.origin.alt_amsl_m:.0f}m")
            log.info("EKF origin set at %.7f, %.7f, %.1f m AMSL", self.origin.lat_e7 * 1e-7,
                     self.origin.lon_e7 * 1e-7, self.origin.alt_amsl_m)
            self.events.broadcast("GPS_GLOBAL_ORIGIN")
            self.events.broadcast("HOME_POSITION")
        if not self.position_ok and self.origin is not None and t >= self.boot.position_ok_s:
            self.position_ok = True
            self.say(SEV_INFO, "EKF3 IMU0 is using GPS")
            log.info("position estimate ready: arming allowed")

    def _set_home_here(self, announce: bool = True) -> None:
        pos = self.position_ned_m
        self.home_ned_m = pos
        lat, lon, alt = self.global_from_ned(pos)
        self.home = GeoOrigin(lat, lon, alt)
        if announce:
            self.events.broadcast("HOME_POSITION")

    def set_home(self, use_current: bool, lat_e7: float = 0, lon_e7: float = 0, alt_amsl_m: float = 0) -> int:
        """MAV_CMD_DO_SET_HOME."""
        if self.origin is None:
            return FAILED
        if use_current:
            self._set_home_here()
            return ACCEPTED
        if not check_latlng(lat_e7, lon_e7) or (lat_e7 == 0 and lon_e7 == 0):
            return FAILED
        ned = self.ned_from_global(lat_e7, lon_e7, alt_amsl_m, MAV_FRAME_GLOBAL)
        assert ned is not None
        self.home_ned_m = ned
        self.home = GeoOrigin(int(lat_e7), int(lon_e7), float(alt_amsl_m))
        self.events.broadcast("HOME_POSITION")
        log.info("home set by command to %.7f, %.7f, %.1f m AMSL", lat_e7 * 1e-7, lon_e7 * 1e-7, alt_amsl_m)
        return ACCEPTED

    # -- arming ---------------------------------------------------------------------------------------------
    def arm(self, force: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1 (AP_Arming_Copter::arm)."""
        if self.armed:
            return ACCEPTED
        mode = self.mode
        if not force and self.home is None:
            return self._arm_failed("AHRS: waiting for home")
        if not force and self.failsafe_gcs:  # AP_Arming_Copter::gcs_failsafe_check, a pre-arm check
            return self._arm_failed("GCS failsafe on")
        if mode in REQUIRES_GPS and not self.position_ok:
            # mandatory check: runs even when forced
            return self._arm_failed("Need Position Estimate")
        if not force and mode in NOT_ARMABLE:
            return self._arm_failed(f"{mode_name(mode)} mode not armable")
        if not force:
            why = self._throttle_arm_check(mode)
            if why is not None:
                return self._arm_failed(why)
        if not self.landed:
            return self._arm_failed("vehicle not landed")
        if self.origin is not None:
            self._set_home_here()
            self.events.broadcast("GPS_GLOBAL_ORIGIN")
        self.sim.arm(0)
        self._landed_since_s = self.time_s
        self.say(SEV_INFO, "Arming motors")
        log.info("armed in %s%s", mode_name(mode), " (forced)" if force else "")
        if mode == Mode.GUIDED:
            self.guided = GuidedTarget(updated_s=self.time_s, timed_out=True)
        return ACCEPTED

    def _throttle_arm_check(self, mode: int) -> str | None:
        """AP_Arming_Copter::arm_checks' throttle checks (not for a GCS arming GUIDED/AUTO: "Throttle too high"
        above the deadband, or above zero in manual-throttle modes), then AP_Arming::rc_arm_checks' (every mode,
        with RC_OPTIONS ARMING_CHECK_THROTTLE): the throttle's control_in must be 0."""
        control_in = self.throttle_control_in()
        if mode not in GCS_ARM_THROTTLE_HIGH_MODES:
            if self.pilot_climb_rate_mps() > 0 or (mode in MANUAL_THROTTLE_MODES and control_in > 0):
                return "Throttle too high"
        if int(self.params.get("RC_OPTIONS")) & RC_OPTIONS_ARMING_CHECK_THROTTLE and control_in != 0:
            return f"Throttle (RC{THROTTLE_CHANNEL}) is not neutral"
        return None

    def _arm_failed(self, reason: str) -> int:
        self.say(SEV_CRITICAL, f"Arm: {reason}")
        log.info("arming refused: %s", reason)
        return FAILED

    def disarm(self, force: bool, reason: str = "command") -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0: refused in flight unless forced (21196)."""
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            log.info("disarm refused: vehicle is flying (force with param2 = 21196)")
            return FAILED
        self._do_disarm(reason if not force else "forced by command")
        return ACCEPTED

    def terminate(self) -> None:
        """MAV_CMD_DO_FLIGHTTERMINATION with param1 > 0.5 (GCS_MAVLINK_Copter::handle_flight_termination,
        no advanced failsafe): the motors stop at once, in flight too (AP_Arming::Method::TERMINATION)."""
        if self.armed:
            self._do_disarm("flight termination")

    def _do_disarm(self, reason: str) -> None:
        self.sim.disarm(0)
        self.takeoff_target_ned_m = None
        self._rtl = None
        self.say(SEV_INFO, "Disarming motors")
        log.info("disarmed (%s)", reason)

    # -- modes ------------------------------------------------------------------------------------------------
    def set_mode(self, number: int, reason: str = "GCS command") -> bool:
        """Copter::set_mode: True when the vehicle is now in that mode."""
        if number == self.mode:
            return True
        try:
            mode = Mode(number)
        except ValueError:
            self.say(SEV_WARNING, f"No such mode {number}")
            log.info("mode change to %d refused: no such mode", number)
            return False
        if mode not in SIMULATED_MODES:
            self.say(SEV_WARNING, f"Mode change to {mode.name} failed: not simulated")
            log.info("mode change to %s refused: not simulated by sim-bridge", mode.name)
            return False
        if self.armed and mode in REQUIRES_GPS and not self.position_ok:
            self.say(SEV_WARNING, f"Mode change to {mode.name} failed: requires position")
            return False
        if mode == Mode.AUTO:
            why = self.mission.refusal()
            if why is not None:
                self.say(SEV_WARNING, f"Mode change to AUTO failed: {why}")
                log.info("mode change to AUTO refused: %s", why)
                return False
        previous = self.mode
        self.mode = mode
        self._enter_mode(mode)
        log.info("mode %s -> %s (%s)", mode_name(previous), mode.name, reason)
        self.events.broadcast("HEARTBEAT")  # ArduPilot announces a new mode at once
        return True

    def _flying(self) -> bool:
        return self.armed and not self.landed

    def _enter_mode(self, mode: Mode) -> None:
        self._clear_speed_overrides()
        self.guided_paused = False
        self.mission.paused = False
        self.takeoff_target_ned_m = None
        self.wp_target_ned_m = None
        self.landing_xy_ned_m = None
        self._rtl = None
        self.mission.active = False
        if mode == Mode.GUIDED:
            self.guided = GuidedTarget(updated_s=self.time_s, timed_out=True)  # a stop: nothing to expire
            if self._flying():
                self.sim.brake(0)
        elif mode in POSITION_HOLD_MODES:
            self._pilot_climb_mps = 0.0
            self.speed_overrides = self.sim.override_speeds(self._pilot_speed_limits())
            if self._flying():
                self.sim.brake(0)
        elif mode == Mode.BRAKE:
            if self._flying():
                self.sim.brake(0)
        elif mode == Mode.LAND:
            self._land_here()
        elif mode == Mode.RTL:
            self._rtl = _RtlState(self)
        elif mode == Mode.AUTO:
            self.mission.start()
        elif mode == Mode.STABILIZE:
            # no pilot sticks in the simulator: throttle at minimum with level attitude is approximated by a
            # steady descent at LAND_SPEED (real ArduPilot would sink faster)
            if self._flying():
                self._descend_here(self.params.get("LAND_SPEED") * 0.01)

    def _land_here(self, xy_ned_m: np.ndarray | None = None) -> None:
        if not self._flying():
            return
        xy = self.position_ned_m[:2].copy() if xy_ned_m is None else xy_ned_m
        self.landing_xy_ned_m = xy
        self.sim.set_target(0, position_ned_m=np.array([xy[0], xy[1], np.nan]),
                            velocity_ned_mps=np.array([0.0, 0.0, self._land_speed_mps()]), yaw_rad=self.yaw_rad)

    def _descend_here(self, speed_mps: float) -> None:
        pos = self.position_ned_m
        self.sim.set_target(0, position_ned_m=np.array([pos[0], pos[1], np.nan]),
                            velocity_ned_mps=np.array([0.0, 0.0, speed_mps]), yaw_rad=self.yaw_rad)

    def _land_speed_mps(self) -> float:
        if self.altitude_above_home_m() > self.params.get("LAND_ALT_LOW") * 0.01:
            return self.params.get("WPNAV_SPEED_DN") * 0.01
        return self.params.get("LAND_SPEED") * 0.01

    # -- take-off, land, reposition -------------------------------------------------------------------------------
    def takeoff(self, alt_above_home_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF in GUIDED (Mode::do_user_takeoff): FAILED unless armed, landed and climbing."""
        if self.mode not in (Mode.GUIDED, Mode.LOITER, Mode.POSHOLD):
            log.info("takeoff refused: mode %s has no user takeoff", mode_name(self.mode))
            return FAILED
        if not self.armed:
            log.info("takeoff refused: disarmed")
            return FAILED
        if not self.landed:
            log.info("takeoff refused: already flying")
            return FAILED
        if not math.isfinite(alt_above_home_m) or alt_above_home_m <= self.altitude_above_home_m():
            log.info("takeoff refused: target altitude %.2f m not above the vehicle", alt_above_home_m)
            return FAILED
        pos = self.position_ned_m
        target = np.array([pos[0], pos[1], self.home_ned_m[2] - alt_above_home_m])
        self.takeoff_target_ned_m = target
        if self.mode == Mode.GUIDED:
            self.guided = GuidedTarget(submode=GuidedSubmode.TAKEOFF, position_ned_m=target.copy(),
                                       updated_s=self.time_s)
        self.sim.set_target(0, position_ned_m=target, yaw_rad=self.yaw_rad)
        self.wp_target_ned_m = target.copy()
        log.info("takeoff to %.1f m above home", alt_above_home_m)
        return ACCEPTED

    def land_command(self) -> int:
        """MAV_CMD_NAV_LAND: switch to LAND."""
        return ACCEPTED if self.set_mode(Mode.LAND) else FAILED

    def reposition(self, lat_e7: float, lon_e7: float, alt_m: float, frame: int, change_mode: bool) -> int:
        """MAV_CMD_DO_REPOSITION as GCS_MAVLINK_Copter::handle_command_int_do_reposition: DENIED outside GUIDED
        without the CHANGE_MODE flag, for an invalid lat/lon or frame, and for a location Location::sanitize
        would change (lat = lon = 0, or altitude 0 in a relative/terrain frame: "here" is not a target);
        then ModeGuided::set_destination(..., use_yaw=false): param4 (yaw) is ignored, the heading is kept.
        Altitude NaN keeps the current altitude (a sim-bridge choice: ArduPilot's int cast is undefined)."""
        if self.mode != Mode.GUIDED and not change_mode:
            return DENIED
        if not check_latlng(lat_e7, lon_e7):
            return DENIED
        if frame not in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                         MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            return DENIED
        relative = frame not in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
        if (int(lat_e7) == 0 and int(lon_e7) == 0) or (relative and math.isfinite(alt_m) and int(alt_m * 100) == 0):
            log.info("DO_REPOSITION refused: location needs sanitizing (lat/lon 0 or relative altitude 0)")
            return DENIED
        target = self.ned_from_global(lat_e7, lon_e7, alt_m if math.isfinite(alt_m) else 0.0, frame)
        if target is None:
            return FAILED
        if not math.isfinite(alt_m):
            target[2] = self.position_ned_m[2]
        if self.mode != Mode.GUIDED and not self.set_mode(Mode.GUIDED):
            return FAILED
        self._guided_set(GuidedSubmode.POS, position=target)
        return ACCEPTED

    def condition_yaw(self, angle_deg: float, rate_dps: float, direction: float, relative: float) -> int:
        """MAV_CMD_CONDITION_YAW as GCS_MAVLINK_Copter::handle_MAV_CMD_CONDITION_YAW: only the parameters are
        checked (angle 0..360, param4 0 or 1, else FAILED) and it is ACCEPTED in any mode, as ArduPilot hands
        it to the mode's auto_yaw whatever the mode; the vehicle turns only where yaw is under auto control
        (GUIDED, AUTO, flying). The turn rate is the attitude controller's (param2 is not honoured)."""
        if not (math.isfinite(angle_deg) and 0.0 <= angle_deg <= 360.0 and relative in (0.0, 1.0)):
            return FAILED
        if self.mode not in (Mode.GUIDED, Mode.AUTO) or not self._flying():
            log.info("CONDITION_YAW accepted in %s (no auto yaw here: heading unchanged)", mode_name(self.mode))
            return ACCEPTED
        if relative == 1.0:
            yaw = self.yaw_rad + math.radians(angle_deg) * (-1.0 if direction < 0 else 1.0)
        else:
            yaw = math.radians(angle_deg)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        if self.mode == Mode.GUIDED:
            self.guided.yaw_rad, self.guided.yaw_rate_radps = yaw, None
        self.sim.set_target(0, yaw_rad=yaw)
        log.info("yaw to %.0f deg (CONDITION_YAW)", math.degrees(yaw) % 360.0)
        return ACCEPTED

    # -- speed changes and pause -----------------------------------------------------------------------------------
    def _clear_speed_overrides(self) -> None:
        if self.speed_overrides:
            self.speed_overrides = {}
            self.sim.override_speeds({})

    def speed_limit_mps(self, name: str) -> float:
        """The speed limit in force (a DO_CHANGE_SPEED override, else the parameter), m/s."""
        return self.speed_overrides.get(name, self.params.get(name)) * 0.01

    def change_speed(self, speed_type: int, speed_mps: float) -> int:
        """MAV_CMD_DO_CHANGE_SPEED after GCS_MAVLINK_Copter::handle_MAV_CMD_DO_CHANGE_SPEED's checks: the mode's
        set_speed_xy/up/down_cms. Only AUTO, GUIDED and RTL implement them (Mode's default returns false →
        FAILED). They change wp_nav's / pos_control's limits, not WPNAV_SPEED*: here a runtime override of the
        cascade's limit, kept until the mode changes (the mode's init loads the defaults again).

        :param speed_type: 0 airspeed (treated as ground speed) or 1 ground speed, 2 climb, 3 descent
        :param speed_mps: > 0
        """
        if self.mode not in (Mode.AUTO, Mode.GUIDED, Mode.RTL):
            log.info("DO_CHANGE_SPEED refused: %s has no speed change", mode_name(self.mode))
            return FAILED
        name = {0: "WPNAV_SPEED", 1: "WPNAV_SPEED", 2: "WPNAV_SPEED_UP", 3: "WPNAV_SPEED_DN"}[speed_type]
        overrides = dict(self.speed_overrides)
        overrides[name] = speed_mps * 100.0
        self.speed_overrides = self.sim.override_speeds(overrides)
        log.info("DO_CHANGE_SPEED: %s limit %.2f m/s in %s (parameter unchanged)", name, speed_mps,
                 mode_name(self.mode))
        return ACCEPTED

    def pause(self) -> bool:
        """Mode::pause: GUIDED always (ModeGuided::pause, then pause_control_run: stop and hold); AUTO only while
        flying to a waypoint that is not yet reached (ModeAuto::pause → wp_nav->set_pause: the vehicle stops);
        every other mode refuses."""
        if self.mode == Mode.GUIDED:
            self.guided_paused = True
            if self._flying():
                self.sim.brake(0)
            log.info("GUIDED paused")
            return True
        if self.mode == Mode.AUTO:
            return self.mission.pause()
        return False

    def resume(self) -> bool:
        """Mode::resume: GUIDED and AUTO go on with their target; other modes refuse."""
        if self.mode == Mode.GUIDED:
            if self.guided_paused:
                self.guided_paused = False
                g = self.guided
                if g.submode != GuidedSubmode.TAKEOFF and (not g.timed_out or g.submode == GuidedSubmode.POS):
                    self._apply_guided()
                log.info("GUIDED resumed")
            return True
        if self.mode == Mode.AUTO:
            self.mission.resume()
            return True
        return False

    def guided_request(self, item: Any) -> bool:
        """GCS_MAVLINK_Copter::handle_guided_request → ModeAuto::do_guided for a MISSION_ITEM_INT with current 2
        ("fly to here"): only in GUIDED; NAV_WAYPOINT → ModeGuided::set_destination (heading kept), CONDITION_YAW
        → do_yaw; any other command is refused (MISSION_ACK ERROR)."""
        if self.mode != Mode.GUIDED:
            log.info("guided request (mission item current=2) refused: not in GUIDED")
            return False
        if item.command == CMD_WAYPOINT:
            target = self.ned_from_global(item.x, item.y, item.z, item.frame)
            if target is None:
                return False
            self._guided_set(GuidedSubmode.POS, position=target)
            log.info("guided request: fly to %.7f, %.7f, %.1f m (frame %d)", item.x * 1e-7, item.y * 1e-7, item.z,
                     item.frame)
            return True
        if item.command == CMD_CONDITION_YAW:
            self.condition_yaw(item.param1, item.param2, item.param3, item.param4)
            return True
        return False

    # -- GUIDED targets ------------------------------------------------------------------------------------------
    def guided_stop(self, why: str) -> None:
        """ModeGuided::init(true): zero velocity target, i.e. stop and hold (logged)."""
        log.warning("GUIDED target refused (%s): stopping", why)
        self.guided = GuidedTarget(submode=GuidedSubmode.VELACCEL, updated_s=self.time_s, timed_out=True)
        self.takeoff_target_ned_m = None
        self.wp_target_ned_m = None
        if self._flying():
            self.sim.brake(0)

    def set_position_target_local(self, frame: int, type_mask: int, pos: tuple[float, float, float],
                                  vel: tuple[float, float, float], acc: tuple[float, float, float],
                                  yaw: float, yaw_rate: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, decoded as ArduCopter's handler decodes it."""
        if self.mode != Mode.GUIDED:
            return
        if frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED, MAV_FRAME_BODY_NED,
                         MAV_FRAME_BODY_OFFSET_NED):
            self.guided_stop(f"unsupported frame {frame}")
            return
        pos_ignore = bool(type_mask & MASK_POS)
        vel_ignore = bool(type_mask & MASK_VEL)
        acc_ignore = bool(type_mask & MASK_ACC)
        if type_mask & MASK_FORCE and not acc_ignore:
            self.guided_stop(f"force targets unsupported (type_mask 0x{type_mask:04X})")
            return
        body = frame in (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED)
        yaw_now = self.yaw_rad
        c, s = math.cos(yaw_now), math.sin(yaw_now)

        def rotate(v: np.ndarray) -> np.ndarray:
            return np.array([v[0] * c - v[1] * s, v[0] * s + v[1] * c, v[2]]) if body else v

        position = velocity = accel = None
        if not pos_ignore:
            p = np.array(pos, dtype=float)
            if not np.all(np.isfinite(p)) or np.any(np.abs(p) > ABSURD_POSITION_M):
                self.guided_stop(f"position {pos} not usable")
                return
            p = rotate(p)
            if frame != MAV_FRAME_LOCAL_NED:
                p = p + self.position_ned_m
            position = p
        if not vel_ignore:
            v = np.array(vel, dtype=float)
            if not np.all(np.isfinite(v)) or np.any(np.abs(v) > ABSURD_LIMIT):
                self.guided_stop(f"velocity {vel} not usable")
                return
            velocity = rotate(v)
        if not acc_ignore:
            a = np.array(acc, dtype=float)
            if not np.all(np.isfinite(a)) or np.any(np.abs(a) > ABSURD_LIMIT):
                self.guided_stop(f"acceleration {acc} not usable")
                return
            accel = rotate(a)
        yaw_target = self._yaw_target(type_mask, yaw, yaw_rate, relative=body)
        if yaw_target is None:
            return
        self._guided_dispatch(type_mask, position, velocity, accel, *yaw_target)

    def set_position_target_global(self, frame: int, type_mask: int, lat_e7: int, lon_e7: int, alt_m: float,
                                   vel: tuple[float, float, float], acc: tuple[float, float, float],
                                   yaw: float, yaw_rate: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT, decoded as ArduCopter's handler decodes it."""
        if self.mode != Mode.GUIDED:
            return
        pos_ignore = bool(type_mask & MASK_POS)
        vel_ignore = bool(type_mask & MASK_VEL)
        acc_ignore = bool(type_mask & MASK_ACC)
        if type_mask & MASK_FORCE and not acc_ignore:
            self.guided_stop(f"force targets unsupported (type_mask 0x{type_mask:04X})")
            return
        position = velocity = accel = None
        if not pos_ignore:
            if not check_latlng(lat_e7, lon_e7):
                self.guided_stop(f"latitude/longitude {lat_e7}, {lon_e7} invalid")
                return
            if not math.isfinite(alt_m):
                self.guided_stop(f"altitude {alt_m} not usable")
                return
            position = self.ned_from_global(lat_e7, lon_e7, alt_m, frame)
            if position is None:
                self.guided_stop(f"unsupported frame {frame}")
                return
            if not vel_ignore and frame in (MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
                self.guided_stop("position+velocity above terrain unsupported")
                return
        if not vel_ignore:
            v = np.array(vel, dtype=float)
            if not np.all(np.isfinite(v)) or np.any(np.abs(v) > ABSURD_LIMIT):
                self.guided_stop(f"velocity {vel} not usable")
                return
            velocity = v
        if not acc_ignore:
            a = np.array(acc, dtype=float)
            if not np.all(np.isfinite(a)) or np.any(np.abs(a) > ABSURD_LIMIT):
                self.guided_stop(f"acceleration {acc} not usable")
                return
            accel = a
        yaw_target = self._yaw_target(type_mask, yaw, yaw_rate, relative=False)
        if yaw_target is None:
            return
        self._guided_dispatch(type_mask, position, velocity, accel, *yaw_target)

    def _yaw_target(self, type_mask: int, yaw: float, yaw_rate: float,
                    relative: bool) -> tuple[float | None, float | None] | None:
        yaw_rad = yaw_rate_radps = None
        if not type_mask & MASK_YAW:
            if not math.isfinite(yaw):
                self.guided_stop(f"yaw {yaw} not usable")
                return None
            yaw_rad = yaw + (self.yaw_rad if relative else 0.0)
        if not type_mask & MASK_YAW_RATE:
            if not math.isfinite(yaw_rate) or abs(yaw_rate) > ABSURD_LIMIT:
                self.guided_stop(f"yaw rate {yaw_rate} not usable")
                return None
            yaw_rate_radps = yaw_rate
        return yaw_rad, yaw_rate_radps

    def _guided_dispatch(self, type_mask: int, position: np.ndarray | None, velocity: np.ndarray | None,
                         accel: np.ndarray | None, yaw_rad: float | None, yaw_rate_radps: float | None) -> None:
        if position is not None and velocity is not None:
            self._guided_set(GuidedSubmode.POSVELACCEL, position, velocity, accel, yaw_rad, yaw_rate_radps)
        elif position is None and velocity is not None:
            self._guided_set(GuidedSubmode.VELACCEL, None, velocity, accel, yaw_rad, yaw_rate_radps)
        elif position is None and velocity is None and accel is not None:
            self._guided_set(GuidedSubmode.ACCEL, None, None, accel, yaw_rad, yaw_rate_radps)
        elif position is not None and velocity is None and accel is None:
            self._guided_set(GuidedSubmode.POS, position, None, None, yaw_rad, yaw_rate_radps)
        else:
            self.guided_stop(f"unsupported type_mask 0x{type_mask:04X}")

    def _guided_set(self, submode: GuidedSubmode, position: np.ndarray | None = None,
                    velocity: np.ndarray | None = None, accel: np.ndarray | None = None,
                    yaw_rad: float | None = None, yaw_rate_radps: float | None = None) -> None:
        zero = np.zeros(3)
        if submode != self.guided.submode:
            self._clear_speed_overrides()  # ModeGuided::*_control_start load the default speeds again
        self.guided = GuidedTarget(
            submode=submode,
            position_ned_m=zero.copy() if position is None else position,
            velocity_ned_mps=zero.copy() if velocity is None else velocity,
            accel_ned_mpss=zero.copy() if accel is None else accel,
            yaw_rad=yaw_rad, yaw_rate_radps=yaw_rate_radps, updated_s=self.time_s, integrated_s=self.time_s)
        self.takeoff_target_ned_m = None
        self.wp_target_ned_m = position.copy() if submode == GuidedSubmode.POS and position is not None else None
        if submode == GuidedSubmode.POSVELACCEL or (submode == GuidedSubmode.POS and not self.guided_uses_wpnav):
            self.guided_pos_report_ned_m = self.guided.position_ned_m.copy()
        self._apply_guided()

    @property
    def guided_uses_wpnav(self) -> bool:
        """GUID_OPTIONS bit 6 (WPNavUsedForPosControl): ModeGuided::set_destination hands position targets to
        WPNav (submode WP) and returns before it stores guided_pos_target_cm. Flown here with the position
        controller as always (DISCREPANCIES.md); only the report differs."""
        return bool(int(self.params.get("GUID_OPTIONS")) & GUID_OPTION_WPNAV_FOR_POSITION)

    def _apply_guided(self) -> None:
        """Hand the GUIDED target to the cascade, unless on the ground (ArduPilot ignores targets there)."""
        if not self._flying() or self.guided_paused:
            return
        g = self.guided
        g.applied = True
        yaw_kw: dict[str, float] = {}
        if g.yaw_rate_radps is not None:
            yaw_kw["yaw_rate_radps"] = g.yaw_rate_radps
        elif g.yaw_rad is not None:
            yaw_kw["yaw_rad"] = g.yaw_rad
        if g.submode == GuidedSubmode.POS:
            self.sim.set_target(0, position_ned_m=g.position_ned_m, **yaw_kw)
        elif g.submode == GuidedSubmode.POSVELACCEL:
            self.sim.set_target(0, position_ned_m=g.position_ned_m, velocity_ned_mps=g.velocity_ned_mps,
                                accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)
        elif g.submode == GuidedSubmode.VELACCEL:
            self.sim.set_target(0, velocity_ned_mps=g.velocity_ned_mps, accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)
        elif g.submode == GuidedSubmode.ACCEL:
            self.sim.set_target(0, velocity_ned_mps=g.velocity_ned_mps, accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)

    def _guided_update(self) -> None:
        if self.guided_paused:
            return  # ModeGuided::run → pause_control_run: hold where it stopped
        g = self.guided
        if not g.applied and not g.timed_out and g.submode != GuidedSubmode.TAKEOFF and self._flying():
            self._apply_guided()  # a target that arrived during the take-off's first instants on the ground
        if g.submode == GuidedSubmode.TAKEOFF:
            target = self.takeoff_target_ned_m
            if target is not None and abs(self.position_ned_m[2] - target[2]) < TAKEOFF_DONE_TOLERANCE_M:
                log.info("takeoff complete at %.1f m above home", self.altitude_above_home_m())
                self.takeoff_target_ned_m = None
            return
        if g.timed_out or g.submode == GuidedSubmode.POS:
            if g.submode == GuidedSubmode.POS and g.yaw_rate_radps is not None and not g.timed_out \
                    and self.time_s - g.updated_s > self.params.get("GUID_TIMEOUT"):
                g.timed_out = True
                g.yaw_rate_radps = None
                g.yaw_rad = self.yaw_rad
                self._apply_guided()
            return
        if self.time_s - g.updated_s <= self.params.get("GUID_TIMEOUT"):
            self._integrate_accel(g)
            return
        if not g.timed_out:
            g.timed_out = True
            log.info("GUIDED %s target not refreshed for GUID_TIMEOUT %.1f s: braking", g.submode.value,
                     self.params.get("GUID_TIMEOUT"))
            g.velocity_ned_mps = np.zeros(3)
            g.accel_ned_mpss = np.zeros(3)
            if g.yaw_rate_radps is not None:
                g.yaw_rate_radps = None
            if not self._flying():
                return
            if g.submode == GuidedSubmode.POSVELACCEL:
                self.sim.set_target(0, position_ned_m=g.position_ned_m, yaw_rad=self.yaw_rad)
            else:
                self.sim.brake(0)

    def _integrate_accel(self, g: GuidedTarget) -> None:
        """ArduPilot's input_accel / input_vel_accel move the velocity target along the acceleration;
        the cascade here takes the velocity target, so the integration happens at each vehicle tick."""
        dt = self.time_s - g.integrated_s
        g.integrated_s = self.time_s
        if g.submode not in (GuidedSubmode.ACCEL, GuidedSubmode.VELACCEL) or not np.any(g.accel_ned_mpss) \
                or dt <= 0 or not self._flying():
            return
        v = g.velocity_ned_mps + g.accel_ned_mpss * dt
        speed_xy = float(np.hypot(v[0], v[1]))
        limit_xy = self.speed_limit_mps("WPNAV_SPEED")
        if speed_xy > limit_xy:
            v[:2] *= limit_xy / speed_xy
        v[2] = min(max(v[2], -self.speed_limit_mps("WPNAV_SPEED_UP")), self.speed_limit_mps("WPNAV_SPEED_DN"))
        g.velocity_ned_mps = v
        self._apply_guided()

    # -- GCS failsafe -------------------------------------------------------------------------------------------
    def heartbeat_from(self, sysid: int) -> None:
        """A HEARTBEAT arrived from ``sysid`` (any component, any link).

        Kept per sysid, so the failsafe watches whichever SYSID_MYGCS names now and stays quiet for a
        SYSID_MYGCS never heard (ArduPilot keeps one time stamp; it differs only if SYSID_MYGCS changes)."""
        self.heartbeat_seen_s[sysid] = self.time_s

    def _failsafe_update(self) -> None:
        enable = int(self.params.get("FS_GCS_ENABLE"))
        last_seen_s = self.heartbeat_seen_s.get(int(self.params.get("SYSID_MYGCS")))
        if enable == 0 or last_seen_s is None:
            if self.failsafe_gcs:
                self.failsafe_gcs = False
                log.info("GCS failsafe off (FS_GCS_ENABLE 0 or SYSID_MYGCS changed)")
            return
        silent_s = self.time_s - last_seen_s
        timeout_s = self.params.get("FS_GCS_TIMEOUT")
        if silent_s < timeout_s and self.failsafe_gcs:
            self.failsafe_gcs = False
            self.say(SEV_WARNING, "GCS Failsafe Cleared")
            log.info("GCS failsafe cleared")
        elif silent_s > timeout_s and not self.failsafe_gcs:
            self.failsafe_gcs = True
            self._failsafe_gcs_on(enable, silent_s)

    def _failsafe_gcs_on(self, enable: int, silent_s: float) -> None:
        log.warning("GCS failsafe: no HEARTBEAT from sysid %d for %.1f s (FS_GCS_ENABLE=%d)",
                    int(self.params.get("SYSID_MYGCS")), silent_s, enable)
        if not self.armed:
            self.say(SEV_WARNING, "GCS Failsafe")
            return
        if self.landed:
            self.say(SEV_WARNING, "GCS Failsafe - Disarming")
            self._do_disarm("GCS failsafe on the ground")
            return
        self.say(SEV_WARNING, "GCS Failsafe")
        if enable in (1, 2, 3, 6):
            if enable == 3:
                self.say(SEV_WARNING, "SmartRTL Unavailable, Trying RTL Mode")
            if enable == 6:
                self.say(SEV_WARNING, "Trying RTL Mode")
            if not self.set_mode(Mode.RTL, "GCS failsafe"):
                self.set_mode(Mode.LAND, "GCS failsafe")
        elif enable == 4:
            self.say(SEV_WARNING, "SmartRTL Unavailable, Using Land Mode")
            self.set_mode(Mode.LAND, "GCS failsafe")
        elif enable == 5:
            self.set_mode(Mode.LAND, "GCS failsafe")
        elif enable == 7:
            if not self.set_mode(Mode.BRAKE, "GCS failsafe"):
                self.set_mode(Mode.LAND, "GCS failsafe")

    # -- the periodic update ---------------------------------------------------------------------------------
    def update(self) -> None:
        """Run the mode logic once; called by the server every few physics steps."""
        self._boot_update()
        self._failsafe_update()
        if self.armed:
            if self.mode == Mode.GUIDED:
                self._guided_update()
            elif self.mode == Mode.LAND:
                self._land_update()
            elif self.mode == Mode.RTL and self._rtl is not None:
                self._rtl.update()
            elif self.mode == Mode.AUTO:
                self.mission.update()
            elif self.mode in POSITION_HOLD_MODES:
                self._pilot_climb_update()
        self._auto_disarm_update()

    def _pilot_climb_update(self) -> None:
        """LOITER/POSHOLD: hold the horizontal position, climb or descend at the throttle stick's rate (zero in
        the deadband), within PILOT_SPEED_UP/DN. With the stick low the vehicle descends to the ground, where the
        land detector sees it landed and auto-disarm follows (mode_loiter.cpp; no slow-down near the ground)."""
        if self.takeoff_target_ned_m is not None:  # a user take-off (NAV_TAKEOFF) runs first, then the stick
            if not self._target_is_reached_z(self.takeoff_target_ned_m):
                return
            self.takeoff_target_ned_m = None
            self._pilot_climb_mps = math.nan  # whatever the stick says now takes over
        limits = self._pilot_speed_limits()
        if self.speed_overrides != limits:
            self.speed_overrides = self.sim.override_speeds(limits)
        rate = self.pilot_climb_rate_mps()
        if self.landed and rate <= 0.0:
            self._pilot_climb_mps = 0.0
            return
        if rate == self._pilot_climb_mps:
            return
        if rate == 0.0:
            self.sim.brake(0)  # the altitude reached is held from here
            log.info("%s: throttle in the deadband, holding altitude", mode_name(self.mode))
        else:
            self.sim.set_target(0, velocity_ned_mps=np.array([0.0, 0.0, -rate]))
            log.info("%s: throttle stick %s at %.2f m/s", mode_name(self.mode), "climbs" if rate > 0 else "descends",
                     abs(rate))
        self._pilot_climb_mps = rate

    def _land_update(self) -> None:
        if self.landed:
            log.info("landed")
            self._do_disarm("landed in LAND")
            return
        xy = self.landing_xy_ned_m if self.landing_xy_ned_m is not None else self.position_ned_m[:2]
        self.sim.set_target(0, position_ned_m=np.array([xy[0], xy[1], np.nan]),
                            velocity_ned_mps=np.array([0.0, 0.0, self._land_speed_mps()]))

    def _target_is_reached_z(self, target: np.ndarray | None) -> bool:
        return target is not None and abs(self.position_ned_m[2] - target[2]) < TAKEOFF_DONE_TOLERANCE_M

    def _auto_disarm_update(self) -> None:
        """Copter::auto_disarm_check: armed, landed, throttle at zero and not taking off for DISARM_DELAY s ->
        disarm."""
        if not self.armed or not self.landed or self._taking_off() or self.throttle_control_in() > 0:
            self._landed_since_s = None
            return
        delay = self.params.get("DISARM_DELAY")
        if delay <= 0:
            return
        if self._landed_since_s is None:
            self._landed_since_s = self.time_s
        elif self.time_s - self._landed_since_s >= delay:
            self._do_disarm(f"landed for DISARM_DELAY {delay:.0f} s")


class _RtlState:
    """ModeRTL's phases: climb to RTL_ALT, return, loiter RTL_LOIT_TIME above home, land."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.phase = "climb"
        self.phase_started_s = v.time_s
        self.return_down_m = 0.0
        if not v._flying():
            self.phase = "land"
            return
        rtl_alt_m = v.params.get("RTL_ALT") * 0.01
        return_alt_m = max(rtl_alt_m, v.altitude_above_home_m())
        self.return_down_m = float(v.home_ned_m[2] - return_alt_m)
        pos = v.position_ned_m
        self._target(np.array([pos[0], pos[1], self.return_down_m]))

    def _target(self, ned: np.ndarray) -> None:
        self.v.wp_target_ned_m = ned.copy()
        self.v.sim.set_target(0, position_ned_m=ned)

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self.phase_started_s = self.v.time_s
        log.info("RTL: %s", phase)

    def update(self) -> None:
        v = self.v
        pos = v.position_ned_m
        if self.phase == "climb":
            if abs(pos[2] - self.return_down_m) < RTL_CLIMB_TOLERANCE_M:
                self._enter("return")
                self._target(np.array([v.home_ned_m[0], v.home_ned_m[1], self.return_down_m]))
        elif self.phase == "return":
            dist = float(np.hypot(*(pos[:2] - v.home_ned_m[:2])))
            speed = float(np.hypot(*v.velocity_ned_mps[:2]))
            if dist < v.params.get("WPNAV_RADIUS") * 0.01 and speed < RTL_HOME_STOPPED_MPS:
                self._enter("loiter")
        elif self.phase == "loiter":
            if v.time_s - self.phase_started_s >= v.params.get("RTL_LOIT_TIME") * 0.001:
                self._enter("land")
                v.wp_target_ned_m = None
        elif self.phase == "land":
            if v.landed:
                log.info("landed")
                v._do_disarm("landed in RTL")
                return
            v.sim.set_target(0, position_ned_m=np.array([v.home_ned_m[0], v.home_ned_m[1], np.nan]),
                             velocity_ned_mps=np.array([0.0, 0.0, v._land_speed_mps()]))


# mission commands the runner flies
CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME = 16, 17, 18, 19
CMD_RTL, CMD_LAND, CMD_TAKEOFF = 20, 21, 22
CMD_CONDITION_YAW = 115
NAV_LAST, CMD_NAV_SET_YAW_SPEED = 95, 213  # AP_Mission::is_nav_cmd
NAV_COMMANDS = frozenset({CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME, CMD_RTL, CMD_LAND,
                          CMD_TAKEOFF})


class _MissionRunner:
    """AUTO: flies the stored mission items (seq 0 = home) one navigation command at a time.

    Simplified: DO_* commands are skipped with a log line (DO_CHANGE_SPEED included: the speed stays
    WPNAV_SPEED); LOITER_TURNS holds position for as many seconds as turns instead of circling.
    """

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.items: list[Any] = []
        self.current_seq = 0
        self.active = False
        self.complete = False  # AP_Mission MISSION_COMPLETE: the last item was done (until restarted)
        # AP_Mission::get_current_nav_cmd().index: seq of the navigation command last started, None (ArduPilot's
        # AP_MISSION_CMD_INDEX_NONE) until a mission runs or after it is cleared
        self.nav_index: int | None = None
        self._nav_item: Any | None = None  # AP_Mission::_nav_cmd: the command being flown, as read at its start
        self._target_ned: np.ndarray | None = None
        self._reached_s: float | None = None
        self._phase = ""
        self._rtl: _RtlState | None = None
        self.paused = False  # wp_nav->paused(): DO_PAUSE_CONTINUE in the WP submode

    def pause(self) -> bool:
        """ModeAuto::pause: refused when already paused, outside the WP submode, or once the waypoint is
        reached; else the vehicle stops where it can (wp_nav->set_pause)."""
        if not self.active or self.paused or not self._in_wp_submode() or self._reached_s is not None:
            return False
        self.paused = True
        if self.v._flying():
            self.v.sim.brake(0)
        log.info("AUTO paused at mission item %d", self.current_seq)
        return True

    def resume(self) -> None:
        """ModeAuto::resume (wp_nav->set_resume): fly on to the current target."""
        if not self.paused:
            return
        self.paused = False
        if self._target_ned is not None and self.active:
            self.v.sim.set_target(0, position_ned_m=self._target_ned)
        log.info("AUTO resumed")

    def items_written(self, items: list[Any]) -> None:
        """The stored mission changed under the runner: an upload writes each item as it arrives and
        MISSION_COUNT truncates (MissionItemProtocol_Waypoints::replace_item / append_item / truncate).

        AP_Mission keeps its place (``_nav_cmd``): a stopped mission resumes at the same index of the new
        list, and a running one goes on with the command it cached. In AUTO, ModeAuto::run's
        AP_Mission_ChangeDetector::check_for_mission_change compares the current and next two navigation
        commands; if they changed in the WP submode, AP_Mission::restart_current_nav_cmd re-reads the current
        index from storage ("Auto mission changed, restarted command"), or fails when that index is no
        longer stored ("... but failed to restart command") and the cached command is flown to its end.
        """
        before = self._upcoming_nav()
        self.items = list(items)
        if not self.active or self._upcoming_nav() == before:
            return
        if not self._in_wp_submode():
            return
        if 1 <= self.current_seq < len(self.items):
            self.v.say(SEV_CRITICAL, "Auto mission changed, restarted command")
            self._begin(self.current_seq)
        else:
            self.v.say(SEV_CRITICAL, "Auto mission changed but failed to restart command")

    def cleared(self) -> None:
        """AP_Mission::clear (MISSION_CLEAR_ALL; refused while the mission runs): no items, no nav command."""
        self.items = []
        self.current_seq = 0
        self.active = False
        self.complete = False
        self.nav_index = None
        self._nav_item = None

    def _upcoming_nav(self) -> list[tuple[Any, ...]]:
        """The current and next two navigation commands as stored (AP_Mission::is_nav_cmd: id <= 95)."""
        out: list[tuple[Any, ...]] = []
        for item in self.items[max(self.current_seq, 1):]:
            if item.command <= NAV_LAST or item.command == CMD_NAV_SET_YAW_SPEED:
                out.append((item.command, item.frame, item.param1, item.param2, item.param3, item.param4,
                            item.x, item.y, item.z))
                if len(out) == 3:
                    break
        return out

    def _in_wp_submode(self) -> bool:
        """ModeAuto's SubMode::WP: waypoints, LOITER_UNLIM / LOITER_TIME (wp_start) and LAND flying to its
        location; LOITER_TURNS circles, TAKEOFF, LAND's descent and RTL have submodes of their own."""
        item = self._nav_item
        if item is None:
            return False
        if self._phase == "fly":
            return item.command in (CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TIME)
        return self._phase == "land_approach" and not (item.x == 0 and item.y == 0)

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(len(self.items), 1):
            return False
        self.current_seq = seq
        self.complete = False  # AP_Mission::set_current_cmd: a finished mission resumes at the requested seq
        if self.v.mode == Mode.AUTO:
            self.start()
        self.v.events.broadcast("MISSION_CURRENT")
        return True

    def first_nav(self) -> Any | None:
        for item in self.items[1:]:
            if item.command in NAV_COMMANDS:
                return item
        return None

    def refusal(self) -> str | None:
        """ModeAuto::init's checks (they apply only when armed, as Copter::set_mode skips them disarmed)."""
        if not self.v.armed:
            return None
        if len(self.items) <= 1:
            return "init failed"
        if self.v.landed:
            first = self.first_nav()
            if first is None or first.command != CMD_TAKEOFF:
                self.v.say(SEV_CRITICAL, "Auto: Missing Takeoff Cmd")
                return "init failed"
        return None

    def is_taking_off(self) -> bool:
        return self.active and self._phase == "takeoff"

    def is_landing(self) -> bool:
        return self.active and (self._phase == "land" or (self._rtl is not None and self._rtl.phase == "land"))

    def start(self) -> None:
        """AP_Mission::resume (MIS_RESTART 0): from the start after MISSION_COMPLETE, without a nav command, or
        when the nav command's index is no longer stored (read_cmd_from_storage fails); else at that index."""
        if self.complete or self.current_seq < 1 or self.current_seq >= len(self.items):
            self.current_seq = 1
        self.active = True
        self.complete = False
        self._begin(self.current_seq)

    def _item_target(self, item: Any, keep_alt: bool = False) -> np.ndarray | None:
        v = self.v
        pos = v.position_ned_m
        if item.x == 0 and item.y == 0:
            north, east = pos[0], pos[1]
        else:
            ned = v.ned_from_global(item.x, item.y, item.z, item.frame)
            if ned is None:
                return None
            north, east = ned[0], ned[1]
        if keep_alt:
            down = pos[2]
        else:
            ned_z = v.ned_from_global(v.origin.lat_e7, v.origin.lon_e7, item.z, item.frame) \
                if v.origin is not None else None
            if ned_z is None:
                return None
            down = ned_z[2]
            if item.z == 0 and item.frame != MAV_FRAME_GLOBAL and item.frame != MAV_FRAME_GLOBAL_INT \
                    and item.command != CMD_TAKEOFF:
                down = pos[2]  # ArduPilot: altitude 0 means "keep the current altitude"
        return np.array([north, east, down])

    def _begin(self, seq: int) -> None:
        v = self.v
        while seq < len(self.items) and self.items[seq].command not in NAV_COMMANDS:
            log.info("AUTO: mission item %d (command %d) not simulated, skipped", seq, self.items[seq].command)
            seq += 1
        if seq >= len(self.items):
            self._complete()
            return
        self.current_seq = seq
        self.nav_index = seq
        v.events.broadcast("MISSION_CURRENT")
        item = self.items[seq]
        self._nav_item = item
        self._reached_s = None
        self.paused = False
        self._rtl = None
        cmd = item.command
        if cmd == CMD_TAKEOFF:
            target = self._item_target(item)
            if target is None:
                return self._skip_bad(item)
            if not v._flying() and not v.armed:
                return
            target[0], target[1] = v.position_ned_m[0], v.position_ned_m[1]
            if target[2] >= v.position_ned_m[2]:  # already above: done
                self._phase = "takeoff"
                self._target_ned = v.position_ned_m.copy()
            else:
                self._phase = "takeoff"
                self._target_ned = target
            v.wp_target_ned_m = self._target_ned.copy()
            v.sim.set_target(0, position_ned_m=self._target_ned, yaw_rad=v.yaw_rad)
        elif cmd in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_LOITER_UNLIM, CMD_LOITER_TURNS):
            target = self._item_target(item)
            if target is None:
                return self._skip_bad(item)
            self._phase = "fly"
            self._target_ned = target
            v.wp_target_ned_m = target.copy()
            v.sim.set_target(0, position_ned_m=target)
        elif cmd == CMD_LAND:
            self._phase = "land_approach"
            target = self._item_target(item, keep_alt=True)
            if target is None:
                return self._skip_bad(item)
            self._target_ned = target
            v.wp_target_ned_m = target.copy()
            v.sim.set_target(0, position_ned_m=target)
        elif cmd == CMD_RTL:
            self._phase = "rtl"
            self._rtl = _RtlState(v)

    def _skip_bad(self, item: Any) -> None:
        self.v.say(SEV_WARNING, f"Mission item {item.seq} has an unusable position, skipped")
        self._advance()

    def _reached(self) -> None:
        seq = self.current_seq
        self.v.events.broadcast(f"MISSION_ITEM_REACHED:{seq}")
        self.v.say(SEV_INFO, f"Reached command #{seq}")
        self._advance()

    def _advance(self) -> None:
        if self.current_seq + 1 >= len(self.items):
            self._complete()
        else:
            self._begin(self.current_seq + 1)

    def _complete(self) -> None:
        v = self.v
        self.active = False
        self.complete = True
        self._phase = ""
        v.wp_target_ned_m = None
        v.say(SEV_INFO, "Mission complete")
        log.info("AUTO: mission complete")
        if v._flying():
            v.sim.brake(0)

    def update(self) -> None:
        v = self.v
        if not self.active or self.paused:
            return
        item = self._nav_item
        if item is None or not self.items:
            return  # AP_Mission::update does nothing while no command is stored (MISSION_COUNT 0 in flight)
        pos = v.position_ned_m
        if self._phase == "takeoff":
            if v._target_is_reached_z(self._target_ned):
                self._reached()
        elif self._phase == "fly":
            radius_m = item.param2 if item.command == CMD_WAYPOINT and item.param2 > 0 \
                else v.params.get("WPNAV_RADIUS") * 0.01
            if self._reached_s is None:
                if float(np.linalg.norm(pos - self._target_ned)) <= radius_m:
                    self._reached_s = v.time_s
            if self._reached_s is not None:
                if item.command == CMD_LOITER_UNLIM:
                    return
                hold_s = item.param1 if item.command in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_LOITER_TURNS) else 0.0
                if v.time_s - self._reached_s >= max(hold_s, 0.0):
                    self._reached()
        elif self._phase == "land_approach":
            if float(np.hypot(*(pos[:2] - self._target_ned[:2]))) < 0.5:
                self._phase = "land"
                v.wp_target_ned_m = None
        elif self._phase == "land":
            if v.landed:
                log.info("landed")
                v._do_disarm("landed by mission")
                self.v.events.broadcast(f"MISSION_ITEM_REACHED:{self.current_seq}")
                self.active = False
                self.complete = self.current_seq + 1 >= len(self.items)
                return
            v.sim.set_target(0, position_ned_m=np.array([self._target_ned[0], self._target_ned[1], np.nan]),
                             velocity_ned_mps=np.array([0.0, 0.0, v._land_speed_mps()]))
        elif self._phase == "rtl" and self._rtl is not None:
            self._rtl.update()

