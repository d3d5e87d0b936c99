"""The vehicle layer: ArduCopter's state over one BatchSim (mode, home, targets), the mode table's dispatch.

No MAVLink framing here: the protocol layer (``server.py``, ``commands.py``) decodes messages and calls these
methods, which answer with MAV_RESULT codes and report what ArduPilot would say through :class:`VehicleEvents`
(STATUSTEXT lines for the clients, log lines for the operator). Behaviour follows ArduCopter 4.6 as far as a
simulator can; each mode is a unit in ``modes/`` (``MODE_TABLE``), arming in ``arming.py``, the start-up in
``boot.py``, the GCS failsafe in ``failsafe.py``, the command verbs in ``navigation.py``. RC input is SITL's idle
transmitter plus a GCS's RC_CHANNELS_OVERRIDE (``rc.py``). Where a detail is simplified, the docstring says so.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from mission.mavlink_vocab import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    mode_name,
)
from sim_bridge.endpoint import arming, boot, failsafe, navigation, speeds
from sim_bridge.endpoint.boot import BootSchedule
from sim_bridge.endpoint.copter import (  # noqa: F401 - ACCEPTED, FAILED: the vehicle's answers, imported from here
    ACCEPTED,
    FAILED,
    GUIDED_FLAG_MODES,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    REQUIRES_GPS,
    SEV_WARNING,
    TAKEOFF_DONE_TOLERANCE_M,
    GuidedSubmode,
    Mode,
)
from sim_bridge.endpoint.geo import GeoOrigin
from sim_bridge.endpoint.modes import MODE_TABLE, SIMULATED_MODES, guided
from sim_bridge.endpoint.modes.auto import MissionRunner
from sim_bridge.endpoint.modes.guided import GuidedTarget
from sim_bridge.endpoint.modes.rtl import RtlState
from sim_bridge.endpoint.params import ParamTable
from sim_bridge.endpoint.rc import THROTTLE_CHANNEL, RcInput, pilot_climb_rate_cms, throttle_control_in, throttle_mid

log = logging.getLogger("sim_bridge.endpoint")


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
        self.start_yaw_rad = float(sim.euler_rad[0, 2])
        self.boot_state()

    def boot_state(self) -> None:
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
        self.landed_since_s: float | None = None
        self.rtl: RtlState | None = None
        self.mission = MissionRunner(self)
        self.speed_overrides_mps: dict[str, float] = {}  # DO_CHANGE_SPEED etc., m/s, until the mode changes
        self.guided_paused = False  # ModeGuided::_paused (DO_PAUSE_CONTINUE)
        self.rc = RcInput()  # overrides are RAM: gone after a reboot
        self.pilot_climb_mps = 0.0  # the throttle stick's climb rate the throttle-following mode flies now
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
        if self.landed and not self.taking_off():
            return LANDED_ON_GROUND
        if self._is_landing():
            return LANDED_LANDING
        if self.taking_off():
            return LANDED_TAKEOFF
        return LANDED_IN_AIR

    def taking_off(self) -> bool:
        if not self.armed:
            return False
        if self.mode == Mode.GUIDED and self.guided.submode == GuidedSubmode.TAKEOFF:
            return self.takeoff_target_ned_m is not None
        return self.mode == Mode.AUTO and self.mission.is_taking_off()

    def _is_landing(self) -> bool:
        if self.mode == Mode.LAND:
            return True
        if self.mode == Mode.RTL and self.rtl is not None:
            return self.rtl.phase == "land"
        return self.mode == Mode.AUTO and self.mission.is_landing()

    def target_is_reached_z(self, target: np.ndarray | None) -> bool:
        return target is not None and abs(self.position_ned_m[2] - target[2]) < TAKEOFF_DONE_TOLERANCE_M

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

    # -- modes: the table's dispatch ------------------------------------------------------------------------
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

    def flying(self) -> bool:
        return self.armed and not self.landed

    def _enter_mode(self, mode: Mode) -> None:
        """What every mode change resets, then the new mode's entry (``MODE_TABLE``)."""
        speeds.clear(self)
        self.guided_paused = False
        self.mission.paused = False
        self.takeoff_target_ned_m = None
        self.wp_target_ned_m = None
        self.landing_xy_ned_m = None
        self.rtl = None
        self.mission.active = False
        MODE_TABLE[mode].enter(self)

    def update(self) -> None:
        """Run the mode logic once; called by the server every few physics steps."""
        boot.update(self)
        failsafe.update(self)
        if self.armed:
            MODE_TABLE[Mode(self.mode)].update(self)
        arming.auto_disarm_update(self)

    def heartbeat_from(self, sysid: int) -> None:
        """A HEARTBEAT arrived from ``sysid`` (any component, any link).

        Kept per sysid, so the failsafe watches whichever SYSID_MYGCS names now and stays quiet for a
        SYSID_MYGCS never heard (ArduPilot keeps one time stamp; it differs only if SYSID_MYGCS changes)."""
        self.heartbeat_seen_s[sysid] = self.time_s

    # -- the verbs tests and clients call most (the others are called in their rooms) ---------------------------
    def arm(self, force: bool) -> int:
        return arming.arm(self, force)

    def disarm(self, force: bool, reason: str = "command") -> int:
        return arming.disarm(self, force, reason)

    def takeoff(self, alt_above_home_m: float) -> int:
        return navigation.takeoff(self, alt_above_home_m)

    def land_command(self) -> int:
        return navigation.land_command(self)

    def condition_yaw(self, angle_deg: float, rate_dps: float, direction: float, relative: float) -> int:
        return navigation.condition_yaw(self, angle_deg, rate_dps, direction, relative)

    def set_position_target_local(self, frame: int, type_mask: int, position_ned_m: tuple[float, float, float],
                                  velocity_ned_mps: tuple[float, float, float],
                                  accel_ned_mpss: tuple[float, float, float], yaw_rad: float,
                                  yaw_rate_radps: float) -> None:
        guided.set_position_target_local(self, frame, type_mask, position_ned_m, velocity_ned_mps, accel_ned_mpss,
                                         yaw_rad, yaw_rate_radps)
