"""MAVLink and ArduCopter vocabulary: the numbers every package speaks (MAV_CMD, MAV_FRAME, MAV_RESULT, Copter's
flight modes) and the mission's command tables (carried, refused). One place; everyone else imports it.
"""

from __future__ import annotations

from enum import IntEnum

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_DELAY = 93
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_USER_1 = 31010  # sim-bridge: lock-step time control

MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11

MAV_MISSION_TYPE_MISSION = 0

#: DO/CONDITION commands kept in the mission (as ItemKind.COMMAND) but executed only by the autopilot in AUTO,
#: never by the supervisor, which flies the path in GUIDED. None moves the vehicle along its path: each is
#: handled by ArduCopter's ModeAuto::start_command or AP_Mission::start_command_do_* without a position target.
#: The value says what the operator loses.
CARRIED_COMMANDS: dict[int, str] = {
    112: "condition delay (only times the DO items after it)",  # MAV_CMD_CONDITION_DELAY
    114: "condition distance (only times the DO items after it)",  # MAV_CMD_CONDITION_DISTANCE
    115: "heading change",  # MAV_CMD_CONDITION_YAW: the supervisor holds the heading
    178: "speed change",  # MAV_CMD_DO_CHANGE_SPEED that no navigation item follows directly, or climb/descent speed
    181: "relay",  # MAV_CMD_DO_SET_RELAY
    182: "relay",  # MAV_CMD_DO_REPEAT_RELAY
    183: "servo",  # MAV_CMD_DO_SET_SERVO
    184: "servo",  # MAV_CMD_DO_REPEAT_SERVO
    188: "marker (nothing to do in sequence)",  # MAV_CMD_DO_RETURN_PATH_START
    189: "marker (nothing to do in sequence)",  # MAV_CMD_DO_LAND_START: used only by an RTL with DO_LAND_START
    195: "region of interest (camera and heading)",  # MAV_CMD_DO_SET_ROI_LOCATION
    197: "region of interest (camera and heading)",  # MAV_CMD_DO_SET_ROI_NONE
    201: "region of interest (camera and heading)",  # MAV_CMD_DO_SET_ROI
    202: "camera",  # MAV_CMD_DO_DIGICAM_CONFIGURE
    203: "camera",  # MAV_CMD_DO_DIGICAM_CONTROL
    205: "gimbal",  # MAV_CMD_DO_MOUNT_CONTROL
    206: "camera",  # MAV_CMD_DO_SET_CAM_TRIGG_DIST
    207: "geofence enable/disable (the fence stays as it is)",  # MAV_CMD_DO_FENCE_ENABLE
    208: "parachute",  # MAV_CMD_DO_PARACHUTE
    211: "gripper",  # MAV_CMD_DO_GRIPPER
    214: "camera",  # MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL
    216: "sprayer",  # MAV_CMD_DO_SPRAYER
    531: "camera",  # MAV_CMD_SET_CAMERA_ZOOM
    532: "camera",  # MAV_CMD_SET_CAMERA_FOCUS
    600: "marker (nothing to do in sequence)",  # MAV_CMD_JUMP_TAG
    1000: "gimbal",  # MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
    2000: "camera",  # MAV_CMD_IMAGE_START_CAPTURE
    2001: "camera",  # MAV_CMD_IMAGE_STOP_CAPTURE
    2500: "camera",  # MAV_CMD_VIDEO_START_CAPTURE
    2501: "camera",  # MAV_CMD_VIDEO_STOP_CAPTURE
    42600: "winch",  # MAV_CMD_DO_WINCH
}
#: Commands whose x/y are not latitude/longitude: AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT passes
#: them through unscaled (every other command's x/y are degrees, x 1e7 in MISSION_ITEM_INT).
XY_NOT_LAT_LON = frozenset({202, 203, 1000, 42703})

#: Commands that change the flown path in a way the supervisor's straight GUIDED legs cannot reproduce: refused
#: with the reason, never dropped or flown as something else.
REFUSED_COMMANDS: dict[int, str] = {
    31: "climbs or descends on a loiter circle until it reaches an altitude; use a NAV_WAYPOINT at that altitude",
    82: "flies a curved spline through its neighbours and the legs are straight; use NAV_WAYPOINT",
    92: "hands the vehicle to an external navigation controller in AUTO",
    94: "descends until the payload touches down and releases it; the supervisor cannot fly that",
    177: "jumps back to repeat earlier items (a loop); write the repeated items out in order instead",
    179: "moves home, which changes where RTL returns and what later relative altitudes mean",
    601: "jumps to a JUMP_TAG (a loop or a skip); write the items out in the order they are flown instead",
    42702: "hands the vehicle to a Lua script (NAV_SCRIPT_TIME)",
    42703: "flies a fixed attitude for a time, not a position",
}

#: Items of the other two MAVLink mission lists (MAV_MISSION_TYPE_FENCE 1, _RALLY 2), as MAVProxy's ``fence save``
#: and ``rally save`` write them to QGC WPL 110 files: named as such when found in a mission file.
FENCE_RALLY_COMMANDS = {5000: "geofence", 5001: "geofence", 5002: "geofence", 5003: "geofence", 5004: "geofence",
                         5100: "rally point"}

#: The frames AP_Mission takes for a mission command with a location (mavlink_int_to_mission_cmd: anything else is
#: MAV_MISSION_UNSUPPORTED_FRAME); a carried DO/CONDITION item must have one of them (QGC writes 2, MISSION).
COMMAND_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
                            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                            MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})

ABSOLUTE_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
TERRAIN_FRAMES = frozenset({MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


def command_name(command: int) -> str:
    """``MAV_CMD_...`` name of a command number (or ``command N`` if unknown)."""
    try:
        from pymavlink.dialects.v20 import ardupilotmega  # common.xml plus ArduPilot's own (DO_AUX_FUNCTION, ...)

        entry = ardupilotmega.enums["MAV_CMD"].get(int(command))
        if entry is not None and not entry.name.endswith("ENUM_END"):
            return f"{entry.name} ({int(command)})"
    except Exception:  # pragma: no cover - pymavlink without the dialect: fall back to the number
        pass
    return f"command {int(command)}"


def short_command_name(command: int) -> str:
    """The command's name without ``MAV_CMD_`` and number (``DO_SET_MODE``), as in the daemon's one-line errors."""
    name = command_name(command)
    return name[len("MAV_CMD_"):].rsplit(" (", 1)[0] if name.startswith("MAV_CMD_") else str(int(command))


#: MAV_RESULT of a COMMAND_ACK, by number.
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}


class CopterMode(IntEnum):
    """ArduCopter's flight modes: HEARTBEAT custom_mode numbers (DESIGN.md §5)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


def mode_name(mode: int | None) -> str:
    """A custom_mode's name (``GUIDED``), ``mode N`` for a number Copter does not have, ``unknown`` for None."""
    if mode is None:
        return "unknown"
    try:
        return CopterMode(int(mode)).name
    except ValueError:
        return f"mode {mode}"
