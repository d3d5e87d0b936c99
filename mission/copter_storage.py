"""What ArduCopter 4.6 keeps of a mission item when it stores it (AP_Mission's Mission_Command): the emulation the
simulator serves downloads from, and the notes that tell an operator what a file or a mission loses on the vehicle.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from mission.mavlink_items import WireItem, mission_to_wire, xy_to_float
from mission.mavlink_vocab import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_MISSION,
    command_name,
)
from mission.model import Mission, MissionError, Origin

#: Commands AP_Mission keeps a location for (AP_Mission::stored_in_location); every other command downloads
#: with frame 0 and x = y = z = 0, whatever frame and position it was uploaded with.
STORED_IN_LOCATION = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 188, 189, 191, 195, 201, 84, 85, 94})
#: The parameters AP_Mission keeps of a command it has no location for, beyond param1..4 (x, y, z as sent).
_KEPT_XYZ = {202: "xyz", 203: "xy", 1000: "xz", 42703: "x"}
#: The params (0-based) AP_Mission stores of a DO/CONDITION command, where not all four (its Mission_Command
#: content: CONDITION_DELAY keeps only its seconds, DO_MOUNT_CONTROL pitch/roll/yaw, DO_SET_CAM_TRIGG_DIST
#: its distance and trigger flag, ...); a command not listed keeps all four.
_KEPT_PARAMS: dict[int, tuple[int, ...]] = {112: (0,), 114: (0,), 181: (0, 1), 182: (0, 1, 2), 183: (0, 1), 188: (),
                                           189: (), 201: (0,), 205: (0, 1, 2), 206: (0, 2), 207: (0,), 208: (0,),
                                           211: (0, 1), 216: (0,)}
#: What an item loses when ArduCopter stores it, by (command, field): said to the operator by copter_losses().
_LOSS_MEANING = {
    (16, "param1"): "hold time: ArduCopter keeps whole seconds",
    (16, "param2"): "acceptance radius: ArduCopter keeps none; the daemon flies flight.acceptance_radius_m",
    (16, "param3"): "pass radius: ArduCopter keeps none",
    (16, "param4"): "yaw: ArduCopter keeps none; it heads along the path by WP_YAW_BEHAVIOR",
    (17, "param3"): "loiter radius: ArduCopter keeps whole metres",
    (18, "param1"): "turns: ArduCopter keeps whole turns, at most 255",
    (18, "param3"): "loiter radius: ArduCopter keeps whole metres, tens of metres beyond 255 m",
    (19, "param1"): "loiter time: ArduCopter keeps whole seconds",
    (19, "param3"): "loiter radius: ArduCopter keeps only its direction",
    (21, "param1"): "abort altitude: ArduCopter keeps whole metres",
    (22, "param1"): "minimum pitch: ArduCopter keeps whole degrees",
}


def _u16(value: float) -> int:
    """A float param stored in a uint16 field (C truncation toward zero, kept in range)."""
    return min(65535, max(0, int(value))) if math.isfinite(value) else 0


def _f32(value: float) -> float:
    """A float param as MAVLink's float32 carries it (NaN read back as 0 where ArduPilot stores it)."""
    import struct

    return struct.unpack("<f", struct.pack("<f", value))[0] if math.isfinite(value) else 0.0


def copter_stored(item: WireItem) -> WireItem:
    """The item as ArduCopter 4.6 serves it back after storing it: what a download returns.

    AP_Mission converts an uploaded MISSION_ITEM_INT into its 15-byte Mission_Command
    (``mavlink_int_to_mission_cmd``) and back (``mission_cmd_to_mavlink_int``), keeping only what Copter uses:
    a waypoint keeps its hold in whole seconds and nothing else (no acceptance radius, pass radius or yaw); a
    LOITER_TIME keeps only the direction of its radius (param3 = -1 / 1); a LAND answers param4 = 1 (-1 for a
    negative yaw direction); a command without a location (:data:`STORED_IN_LOCATION`: RTL, DO_CHANGE_SPEED,
    NAV_DELAY, the camera and servo items) comes back in frame 0 with x = y = z = 0 (except the fields the
    camera and gimbal commands keep in x/y/z); x/y are int32 (degE7 for a lat/lon); altitudes are whole
    centimetres; the ``*_INT`` frames answer as
    0 / 3 / 10 (MISSION, 2, as 0). Other commands come back with their params as float32 (the integer fields
    they are stored in hold what ground stations send).

    :param item: an item as uploaded (seq 0, home, is returned as is)
    """
    if item.seq == 0:
        return item
    xi, yi = item.xy_int()  # Location::lat/lng and the x/y fields AP_Mission keeps are int32
    command = int(item.command)
    p = [float(item.param1), float(item.param2), float(item.param3), float(item.param4)]
    out = [0.0, 0.0, 0.0, 0.0]
    if command == MAV_CMD_NAV_WAYPOINT:
        out[0] = float(_u16(p[0]))
    elif command == MAV_CMD_NAV_LOITER_UNLIM:
        radius = _u16(abs(p[2]))
        out[2] = -float(radius) if p[2] < 0 else float(radius)
    elif command == MAV_CMD_NAV_LOITER_TURNS:
        out[0] = float(_u16(min(255.0, p[0])) & 0xFF)
        radius = abs(p[2])
        stored = float(int(radius)) if radius <= 255 else float(int(min(255.0, radius * 0.1))) * 10.0
        out[2] = -stored if p[2] < 0 else stored
        out[3] = 1.0 if p[3] > 0 else 0.0
    elif command == MAV_CMD_NAV_LOITER_TIME:
        out[0] = float(_u16(p[0]))
        out[2] = -1.0 if p[2] < 0 else 1.0
        out[3] = 1.0 if p[3] > 0 else 0.0
    elif command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
        pass
    elif command == MAV_CMD_NAV_LAND:
        out[0] = float(_u16(p[0]))
        out[3] = -1.0 if math.isfinite(p[3]) and p[3] < 0 else 1.0
    elif command == MAV_CMD_NAV_TAKEOFF:
        out[0] = float(_u16(p[0]))
    elif command == MAV_CMD_NAV_DELAY:  # seconds a float, the UTC hour/minute/second int8
        out = [_f32(p[0])] + [float(max(-128, min(127, int(v)))) if math.isfinite(v) else 0.0 for v in p[1:]]
    elif command == MAV_CMD_DO_CHANGE_SPEED:  # speed type uint8, speed and throttle floats, param4 unused
        out = [float(min(255, max(0, int(p[0])))) if math.isfinite(p[0]) else 0.0, _f32(p[1]), _f32(p[2]), 0.0]
    else:
        # kept in fields of their own (integer fields hold what GCSs send), the params a command has no field for
        # served back as 0 (mission_cmd_to_mavlink_int sets only the ones it stores)
        kept = _KEPT_PARAMS.get(command, (0, 1, 2, 3))
        out = [_f32(v) if n in kept else 0.0 for n, v in enumerate(p)]
    if command in STORED_IN_LOCATION:
        frame = STORED_FRAME.get(int(item.frame), int(item.frame))  # MISSION (2) is stored as absolute
        # Location::alt is whole cm: ``packet.z * 100.0f`` truncated, served back as ``alt * 0.01f``
        z = _f32(int(_f32(_f32(float(item.z)) * 100.0)) * 0.01)
    else:
        kept = _KEPT_XYZ.get(command, "")
        frame = 0
        xi = xi if "x" in kept else 0
        yi = yi if "y" in kept else 0
        z = _f32(float(item.z)) if "z" in kept else 0.0
    x, y = xy_to_float(command, xi, yi)
    return dataclasses.replace(item, frame=frame, current=0, autocontinue=1, param1=out[0], param2=out[1],
                               param3=out[2], param4=out[3], x=x, y=y, z=z)


#: A location's frame as ArduPilot answers downloads (AP_Mission stores relative/terrain flags, not the frame).
STORED_FRAME = {MAV_FRAME_MISSION: MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
                 MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: MAV_FRAME_GLOBAL_TERRAIN_ALT}


#: File values (a ``.waypoints`` or ``.plan`` item's params) that neither ArduCopter (AP_Mission stores a waypoint's
#: param1 alone, a take-off's param1 alone) nor the mission model keeps: said to the operator by file_losses().
_UNKEPT_MEANING = {
    (16, "param3"): "pass radius: ArduCopter keeps none",
    (16, "param4"): "yaw: ArduCopter keeps none; it heads along the path by WP_YAW_BEHAVIOR",
    (22, "param4"): "yaw: ArduCopter keeps none; it takes off on its current heading",
}


def file_losses(wire: Sequence[WireItem]) -> str | None:
    """One line naming the values of a ground-station file that its mission does not keep, or None.

    They are the ones ArduCopter does not store either (:data:`_UNKEPT_MEANING`: a waypoint's yaw and pass radius,
    a take-off's yaw), so nothing the vehicle would fly is lost, but a file from Mission Planner or QGC that sets
    them must not lose them silently on conversion or upload.

    :param wire: the file's items, seq 0 = home, as read
    """
    found = []
    for item in wire[1:]:
        for name in ("param3", "param4"):
            meaning = _UNKEPT_MEANING.get((int(item.command), name))
            value = float(getattr(item, name))
            if meaning and math.isfinite(value) and value != 0:
                found.append(f"seq {item.seq} {command_name(item.command)} {name} {value:g} ({meaning})")
    if not found:
        return None
    return (f"{len(found)} value{'s' if len(found) > 1 else ''} of the file {'are' if len(found) > 1 else 'is'} "
            f"not kept (uploaded and written as 0): {'; '.join(found)}")


def copter_losses(mission: Mission) -> str | None:
    """One line naming what ArduCopter will not keep of the mission's items (:func:`copter_stored`), or None.

    Only losses that mean something to an operator are named (:data:`_LOSS_MEANING`: a waypoint's acceptance
    radius, fractional holds, ...); a frame or an unused zero coming back different is no loss.

    :param mission: the mission as it will be uploaded
    """
    # the params do not depend on where the local frame is anchored, so any anchor will do
    try:
        items = mission_to_wire(mission, home=mission.origin or Origin(0.0, 0.0, 0.0))
    except MissionError:
        return None  # not uploadable at all (too many items): the upload says why; this note has nothing to add
    found = []
    for item in items[1:]:
        stored = copter_stored(item)
        for name in ("param1", "param2", "param3", "param4"):
            sent, kept = float(getattr(item, name)), float(getattr(stored, name))
            meaning = _LOSS_MEANING.get((int(item.command), name))
            # a 0 sent means "not used": coming back as a default (LOITER_TIME's 1) loses nothing
            if meaning and math.isfinite(sent) and sent != 0 and abs(sent - kept) > 1e-6 * max(1.0, abs(sent)):
                found.append(f"seq {item.seq} {command_name(item.command)} {name} {sent:g} -> {kept:g} ({meaning})")
    if not found:
        return None
    return (f"ArduCopter stores {len(found)} value{'s' if len(found) > 1 else ''} of this mission differently from "
            f"the file: {'; '.join(found)}")
