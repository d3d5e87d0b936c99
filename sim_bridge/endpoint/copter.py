"""ArduCopter's numbers the vehicle layer shares: MAV_RESULT, severities, landed states and the mode sets.

One place for the constants every vehicle room (arming, modes, failsafe, telemetry) needs; no logic here.
"""

from __future__ import annotations

from enum import Enum

from mission.mavlink_vocab import CopterMode

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

TAKEOFF_DONE_TOLERANCE_M = 0.2

Mode = CopterMode  # the simulated ones are the keys of modes.MODE_TABLE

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
