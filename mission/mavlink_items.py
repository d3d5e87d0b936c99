"""Mission <-> MAVLink mission items: the model <-> wire conversion (what ArduCopter keeps of each item is
:mod:`mission.copter_storage`; the command and frame numbers are :mod:`mission.mavlink_vocab`).

One place for the mapping, used by the transfer client, the simulator's mission server and the file formats
that are MAVLink items in disguise (QGC ``.plan``, ``.waypoints``):

- seq 0 is home: MAV_CMD_NAV_WAYPOINT, frame 0 (GLOBAL), z = home altitude AMSL.
- Relative heights are sent in frame 6 (GLOBAL_RELATIVE_ALT_INT), AMSL in frame 5 (GLOBAL_INT); ArduPilot
  answers downloads with 3 and 0, which read back the same. Terrain frames (10, 11) are refused: the
  supervisor flies heights above home.
- A waypoint's ``speed_mps`` becomes a MAV_CMD_DO_CHANGE_SPEED item right before it (that is how QGC and
  Mission Planner plan speeds); on reading, a DO_CHANGE_SPEED merges into the next navigation item.
- Latitude/longitude 0/0 on a take-off, land, loiter or waypoint means "where the vehicle is", as in
  ArduPilot; such an item reads back with no horizontal position.
- Home (seq 0) at latitude/longitude 0/0 reads as "no origin": ArduPilot sends zeros before it has a home.
- A loiter radius (param3 of LOITER_TURNS/UNLIM/TIME) keeps its sign: negative = counter-clockwise.
- Yaw (param4) is not kept: ArduPilot Copter heads along the path by WP_YAW_BEHAVIOR and ignores it.
- MAV_CMD_NAV_DELAY with a delay in seconds is a hold where the vehicle is (``ItemKind.DELAY``), as
  ModeAuto::do_nav_delay waits there; a delay until a UTC time of day is refused (it cannot be planned).
- DO/CONDITION items that do not move the vehicle (:data:`CARRIED_COMMANDS`: camera, gimbal, servo, relay,
  gripper, ROI, condition delay/distance/yaw, markers) are kept as ``ItemKind.COMMAND`` items with their
  command, frame and params, so an upload and a download keep them; the supervisor flies the path in GUIDED
  and executes none of them (:func:`unexecuted_items`, reported at preflight).
- Items that change the path in a way the leg-by-leg flight cannot reproduce (:data:`REFUSED_COMMANDS`: DO_JUMP
  loops, spline waypoints, payload place, DO_SET_HOME, ...) are refused with the item's seq and the reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from mission.mavlink_vocab import (
    ABSOLUTE_FRAMES,
    CARRIED_COMMANDS,
    FENCE_RALLY_COMMANDS,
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
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_MISSION,
    REFUSED_COMMANDS,
    RELATIVE_FRAMES,
    TERRAIN_FRAMES,
    XY_NOT_LAT_LON,
    command_name,
)
from mission.model import (
    MAX_ITEMS,
    AltFrame,
    ItemKind,
    Mission,
    MissionError,
    MissionItem,
    MissionSettings,
    Origin,
    short_repr,
    wire_float,
)

KIND_TO_COMMAND = {
    ItemKind.WAYPOINT: MAV_CMD_NAV_WAYPOINT,
    ItemKind.LOITER_UNLIM: MAV_CMD_NAV_LOITER_UNLIM,
    ItemKind.LOITER_TURNS: MAV_CMD_NAV_LOITER_TURNS,
    ItemKind.LOITER_TIME: MAV_CMD_NAV_LOITER_TIME,
    ItemKind.RTL: MAV_CMD_NAV_RETURN_TO_LAUNCH,
    ItemKind.LAND: MAV_CMD_NAV_LAND,
    ItemKind.TAKEOFF: MAV_CMD_NAV_TAKEOFF,
    ItemKind.DELAY: MAV_CMD_NAV_DELAY,
}
COMMAND_TO_KIND = {command: kind for kind, command in KIND_TO_COMMAND.items()}

@dataclass
class WireItem:
    """One MAVLink mission item, the fields of MISSION_ITEM (+ mission_type): x/y are floats, degrees for the
    commands with a lat/lon and plain numbers for :data:`XY_NOT_LAT_LON`, as ``.plan`` and ``.waypoints`` files
    hold them. MISSION_ITEM_INT's int32 degE7 lives only at the MAVLink edge (:meth:`from_message`,
    :meth:`to_message`, :meth:`xy_int`); degE7 -> degrees -> degE7 is exact over all of int32."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @classmethod
    def from_int(cls, seq: int, frame: int, command: int, current: int, autocontinue: int, param1: float,
                 param2: float, param3: float, param4: float, x: int, y: int, z: float,
                 mission_type: int = MAV_MISSION_TYPE_MISSION) -> WireItem:
        """From MISSION_ITEM_INT's fields (x, y as int32: degE7, or plain for XY_NOT_LAT_LON)."""
        return cls(seq, frame, command, current, autocontinue, param1, param2, param3, param4,
                   *xy_to_float(command, x, y), z, mission_type)

    @classmethod
    def from_message(cls, msg: object) -> WireItem:
        """From a pymavlink MISSION_ITEM_INT or MISSION_ITEM message; a MISSION_ITEM's float lat/lon are taken to
        the degE7 grid, as AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT stores them."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            x, y = xy_to_int(msg.command, x, y)
        return cls.from_int(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                            msg.param3, msg.param4, int(x), int(y), msg.z,
                            getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION))

    def xy_int(self) -> tuple[int, int]:
        """x, y as MISSION_ITEM_INT carries them (and AP_Mission stores them): degE7 rounded, or plain numbers."""
        return xy_to_int(self.command, self.x, self.y)

    def to_message(self, mav: object, target_system: int, target_component: int) -> object:
        """A pymavlink MISSION_ITEM_INT message ready for ``mav.send``.

        :param mav: a pymavlink ``MAVLink`` encoder (``connection.mav``)
        :raises ValueError: a mission_type other than 0 (flight missions only)
        """
        if self.mission_type != MAV_MISSION_TYPE_MISSION:
            raise ValueError(f"seq {self.seq}: only flight missions (mission_type 0) are sent, got {self.mission_type}")
        return mav.mission_item_int_encode(target_system, target_component, self.seq, self.frame, self.command,
                                           self.current, self.autocontinue, self.param1, self.param2,
                                           self.param3, self.param4, *self.xy_int(), float(self.z))


def degrees_to_e7(value_deg: float) -> int:
    """Degrees to MAVLink's int32 degE7, rounded to the nearest unit (1e-7 deg, ~1 cm)."""
    return int(round(float(value_deg) * 1e7))


def e7_to_degrees(value_e7: int) -> float:
    """MAVLink's int32 degE7 to degrees."""
    return int(value_e7) / 1e7


# --- model -> wire ---------------------------------------------------------------------------------------

def mission_to_wire(mission: Mission, home: Origin | None = None, upload: bool = True) -> list[WireItem]:
    """The mission as MAVLink items, seq 0 = home, as ArduPilot expects.

    :param mission: the mission (validated here)
    :param home: the vehicle's home; anchors local items when the mission has no origin, and fills seq 0;
        required when the mission has local items and no origin
    :param upload: for an upload: the *_INT frames (5, 6) as MISSION_ITEM_INT wants, and at most MAX_ITEMS + 1
        items; False gives frames 0, 3 and no limit (files)
    :raises MissionError: the mission cannot be expressed (no anchor for local items, too long to upload)
    """
    mission.validate()
    anchor = mission.origin or home
    home_item = home or mission.origin
    if home_item is None:
        # lat/lon items need no home, whatever their altitude frame (AMSL ones go as frame 5/0; altitude-only
        # AMSL items, which would, are refused by Mission.validate); seq 0 is then zeros, "no home yet"
        if mission.has_local_items:
            raise MissionError("this local mission needs the vehicle's home (or a mission origin) to become lat/lon")
        home_item = Origin(0.0, 0.0, 0.0)
    relative = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if upload else MAV_FRAME_GLOBAL_RELATIVE_ALT
    absolute = MAV_FRAME_GLOBAL_INT if upload else MAV_FRAME_GLOBAL
    out = [WireItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                    home_item.lat_deg, home_item.lon_deg, home_item.alt_amsl_m)]
    for item in mission.items:
        if item.speed_mps is not None:
            # param1 1 = ground speed, param3 -1 = throttle unchanged (ArduPilot's convention)
            out.append(WireItem(len(out), MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0,
                                float(item.speed_mps), -1.0, 0.0, 0.0, 0.0, 0.0))
        if item.kind is ItemKind.COMMAND:
            assert item.params is not None and item.command is not None and item.frame is not None
            out.append(WireItem(len(out), item.frame, item.command, 0, 1, *item.params))
            continue
        if item.kind is ItemKind.DELAY:  # param2..4 -1: no UTC time of day (MAVLink's "not used")
            out.append(WireItem(len(out), MAV_FRAME_MISSION, MAV_CMD_NAV_DELAY, 0, 1, float(item.hold_s), -1.0, -1.0,
                                -1.0, 0.0, 0.0, 0.0))
            continue
        if item.ned_m is not None:
            item = item.as_global(anchor, AltFrame.RELATIVE)  # anchor is not None: checked above
        lat = item.lat_deg if item.lat_deg is not None else 0.0
        lon = item.lon_deg if item.lon_deg is not None else 0.0
        alt = item.alt_m if item.alt_m is not None else 0.0
        frame = absolute if item.alt_frame is AltFrame.AMSL else relative
        p1 = p2 = p3 = 0.0
        kind = item.kind
        if kind is ItemKind.WAYPOINT:
            p1 = item.hold_s
            p2 = item.acceptance_radius_m or 0.0
        elif kind is ItemKind.LOITER_TIME:
            p1 = item.hold_s
            p3 = item.loiter_radius_m or 0.0
        elif kind is ItemKind.LOITER_TURNS:
            p1 = float(item.turns or 0.0)
            p3 = item.loiter_radius_m or 0.0
        elif kind is ItemKind.LOITER_UNLIM:
            p3 = item.loiter_radius_m or 0.0
        elif kind is ItemKind.RTL:
            frame, lat, lon, alt = relative, 0.0, 0.0, 0.0
        out.append(WireItem(len(out), frame, KIND_TO_COMMAND[kind], 0, 1, float(p1), float(p2), float(p3), 0.0,
                            float(lat), float(lon), float(alt)))
    if upload and len(out) > MAX_ITEMS + 1:
        raise MissionError(f"the mission needs {len(out)} MAVLink items; at most {MAX_ITEMS + 1} are supported")
    if len(out) > 1:
        out[1].current = 1
    else:
        out[0].current = 1
    return out


def xy_to_int(command: int, x: float, y: float) -> tuple[int, int]:
    """MISSION_ITEM's float x/y as MISSION_ITEM_INT carries them (degE7, or unscaled for XY_NOT_LAT_LON), as
    AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT decides by the command, not the frame."""
    if int(command) in XY_NOT_LAT_LON:
        return int(round(x)), int(round(y))
    return degrees_to_e7(x), degrees_to_e7(y)


def xy_to_float(command: int, x: int, y: int) -> tuple[float, float]:
    """MISSION_ITEM_INT's x/y as MISSION_ITEM carries them (AP_Mission::convert_MISSION_ITEM_INT_to_MISSION_ITEM):
    degrees, or the plain numbers for XY_NOT_LAT_LON."""
    if int(command) in XY_NOT_LAT_LON:
        return float(x), float(y)
    return e7_to_degrees(x), e7_to_degrees(y)


# --- wire -> model ---------------------------------------------------------------------------------------

def wire_to_mission(items: Sequence[WireItem], settings: MissionSettings | None = None,
                    name: str | None = None, where: str = "seq") -> Mission:
    """A mission from MAVLink items, as downloaded or read from a file; item seq 0 is home (the origin).

    :param items: the items in seq order, starting with home; none at all is a mission without items or origin
        (ArduPilot 4.6 with no mission answers MISSION_COUNT 0, not even home), as a home alone is
    :param settings: mission settings to attach (defaults otherwise)
    :param name: label for the mission
    :param where: how to name an item's position in error messages ("seq", "line", "item")
    :raises MissionError: unsupported commands or frames, seq gaps, bad values, a mission_type other than 0;
        the message names the item
    """
    if not items:
        return Mission(items=[], settings=settings or MissionSettings(), name=name)
    if len(items) > MAX_ITEMS + 1:
        raise MissionError(f"{len(items)} mission items; at most {MAX_ITEMS + 1} are supported")
    for index, item in enumerate(items):
        if int(item.seq) != index:
            raise MissionError(f"{where} {item.seq}: expected seq {index} (items must be numbered 0..n-1 in order)")
    home = items[0]
    origin: Origin | None = None
    for value, what in ((home.x, "latitude"), (home.y, "longitude"), (home.z, "altitude")):
        if not _finite(value):
            raise MissionError(f"{where} 0 (home): {what} is not a finite number: {value}")
    if home.frame in TERRAIN_FRAMES:
        raise MissionError(f"{where} 0 (home): terrain frames are not supported")
    if not (home.x == 0 and home.y == 0):
        try:
            origin = Origin(float(home.x), float(home.y), float(home.z))
        except MissionError as exc:
            raise MissionError(f"{where} 0 (home): {exc}") from None
    out: list[MissionItem] = []
    pending_speed: tuple[int, float] | None = None
    for item in items:
        _check_wire_fields(item, f"{where} {item.seq}" + (" (home)" if item.seq == 0 else ""))
    for position, item in enumerate(items[1:], start=1):
        label = f"{where} {item.seq}"
        command = int(item.command)
        if command == MAV_CMD_DO_CHANGE_SPEED:
            if not _finite(item.param2):
                raise MissionError(f"{label}: {command_name(command)} speed (param2) is not a finite number: "
                                   f"{short_repr(item.param2)}")
            speed = float(item.param2)
            following = items[position + 1] if position + 1 < len(items) else None
            # a horizontal speed (type 0 airspeed, 1 ground speed: the same for a copter) rides on the item right
            # after it, so the seqs stay exact; a climb/descent speed, one followed by another speed change or
            # one at the very end (nothing left to fly at it) is kept as a command item
            # (a speed <= 0, MAVLink's "-1: no change", changes nothing: ModeAuto::do_change_speed needs > 0)
            if speed > 0 and float(item.param1) in (0.0, 1.0) and (
                    following is not None and int(following.command) != MAV_CMD_DO_CHANGE_SPEED):
                pending_speed = (int(item.seq), speed)
                continue
        kind = COMMAND_TO_KIND.get(command)
        if command in REFUSED_COMMANDS:
            raise MissionError(f"{label}: {command_name(command)} cannot be flown by the supervisor: it "
                               f"{REFUSED_COMMANDS[command]}")
        if command in FENCE_RALLY_COMMANDS:  # a .waypoints file of MAVProxy's `fence save` / `rally save`
            what = FENCE_RALLY_COMMANDS[command]
            raise MissionError(f"{label}: {command_name(command)} is a {what} item (mission_type "
                               f"{1 if what == 'geofence' else 2}), not a mission item: this file holds a {what}, "
                               f"which the mission tools neither check nor upload; load it with the ground station "
                               f"(MAVProxy `{'fence' if what == 'geofence' else 'rally'} load`, QGC)")
        if kind is None and command not in CARRIED_COMMANDS:
            supported = ", ".join(command_name(c) for c in sorted(COMMAND_TO_KIND)) + ", " + command_name(
                MAV_CMD_DO_CHANGE_SPEED)
            raise MissionError(f"{label}: {command_name(command)} is not supported (navigation: {supported}; "
                               "camera, gimbal, servo, relay, ROI and condition items are carried but not executed)")
        try:
            model_item = _wire_item_to_model(item, kind) if kind is not None else _wire_item_to_command(item)
        except MissionError as exc:
            raise MissionError(f"{label}: {exc}") from None
        if pending_speed is not None:
            model_item = dataclasses.replace(model_item, speed_mps=pending_speed[1])
            pending_speed = None
        out.append(model_item)
    mission = Mission(items=out, origin=origin, settings=settings or MissionSettings(), name=name)
    return mission


def _check_wire_fields(item: WireItem, label: str) -> None:
    """Every field of an item fits its MAVLink field, whether or not the item uses it (a take-off's param1, the
    x/y/z of a DO_CHANGE_SPEED): uint16 command, uint8 frame, float32 params. NaN passes here, as QGC's "unused"
    (null); each use of a value refuses it where it matters."""
    if not 0 <= int(item.command) <= 65535:
        raise MissionError(f"{label}: command {short_repr(item.command)} is not a MAV_CMD number (MAVLink's uint16, "
                           "0..65535)")
    if int(item.mission_type) != MAV_MISSION_TYPE_MISSION:
        raise MissionError(f"{label}: mission_type {item.mission_type} is not a flight mission")
    if not 0 <= int(item.frame) <= 255:
        raise MissionError(f"{label}: frame {short_repr(item.frame)} is not a MAV_FRAME number (MAVLink's uint8, "
                           "0..255)")
    for name in ("param1", "param2", "param3", "param4", "x", "y", "z"):
        value = getattr(item, name)
        if isinstance(value, float) and math.isnan(value):
            continue
        wire_float(value, f"{label}: {command_name(item.command)} {name}")


def _wire_item_to_model(item: WireItem, kind: ItemKind) -> MissionItem:
    frame = int(item.frame)
    for value, what in ((item.param1, "param1"), (item.param2, "param2"), (item.param3, "param3"),
                        (item.x, "x/latitude"), (item.y, "y/longitude"), (item.z, "z/altitude")):
        if not _finite(value):
            raise MissionError(f"{what} is not a finite number: {short_repr(value)}")
    if kind is ItemKind.RTL:
        return MissionItem(kind=kind)
    if kind is ItemKind.DELAY:
        # ModeAuto::do_nav_delay: param1 > 0 is a delay in seconds where the vehicle is; otherwise param2..4
        # are a UTC hour/minute/second to wait for, which no plan can turn into a hold time
        if float(item.param1) <= 0:
            raise MissionError(f"{command_name(item.command)} until a UTC time of day (param1 {item.param1:g}, "
                               f"param2..4 {item.param2:g}:{item.param3:g}:{item.param4:g}) cannot be planned; "
                               "give the delay in seconds (param1 > 0)")
        return MissionItem(kind=kind, hold_s=float(item.param1))
    if frame in TERRAIN_FRAMES:
        raise MissionError(f"{command_name(item.command)} in frame {frame} (altitude above terrain) cannot be flown: "
                           "the supervisor does not know the terrain and will not fly it as a height above home; "
                           "give heights above home (frame 3/6) or AMSL (frame 0/5)")
    if frame in ABSOLUTE_FRAMES:
        alt_frame = AltFrame.AMSL
    elif frame in RELATIVE_FRAMES:
        alt_frame = AltFrame.RELATIVE
    else:
        raise MissionError(f"frame {frame} is not supported for {command_name(item.command)}: use 0/5 (AMSL) or "
                           "3/6 (relative to home)")
    lat, lon, alt = float(item.x), float(item.y), float(item.z)
    horizontal = not (lat == 0.0 and lon == 0.0)
    fields: dict[str, object] = {"kind": kind, "alt_m": alt, "alt_frame": alt_frame}
    if horizontal:
        fields.update(lat_deg=lat, lon_deg=lon)
    if kind is ItemKind.WAYPOINT:
        fields["hold_s"] = float(item.param1)
        if float(item.param2) > 0:
            fields["acceptance_radius_m"] = float(item.param2)
    elif kind is ItemKind.LOITER_TIME:
        fields["hold_s"] = float(item.param1)
        if float(item.param3) != 0:
            fields["loiter_radius_m"] = float(item.param3)  # signed: negative = counter-clockwise
    elif kind is ItemKind.LOITER_TURNS:
        fields["turns"] = float(item.param1)
        if float(item.param3) != 0:
            fields["loiter_radius_m"] = float(item.param3)  # signed: negative = counter-clockwise
    elif kind is ItemKind.LOITER_UNLIM:
        if float(item.param3) != 0:
            fields["loiter_radius_m"] = float(item.param3)  # signed: negative = counter-clockwise
    return MissionItem(**fields)  # (a land/loiter "here" at altitude 0 becomes "no altitude" in the model)


def _wire_item_to_command(item: WireItem) -> MissionItem:
    """A carried DO/CONDITION item, exactly as the wire has it (x/y in degrees unless XY_NOT_LAT_LON)."""
    command = int(item.command)
    params = [item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z]
    for index, value in enumerate(params):
        if isinstance(value, float) and math.isnan(value):
            params[index] = 0.0  # QGC's null ("unused"); ArduPilot stores these params as integers, NaN as 0
        elif not _finite(value):
            raise MissionError(f"{command_name(command)}: param{index + 1} is not a finite number: {short_repr(value)}")
    if command not in XY_NOT_LAT_LON and not (-90.0 <= float(item.x) <= 90.0 and -180.0 <= float(item.y) <= 180.0):
        raise MissionError(f"{command_name(command)}: x/y {item.x}, {item.y} are not a latitude/longitude in degrees "
                           "(ArduPilot answers MAV_MISSION_INVALID_PARAM5_X/PARAM6_Y)")
    return MissionItem(kind=ItemKind.COMMAND, command=command, frame=int(item.frame),
                       params=tuple(float(v) for v in params))


def unexecuted_items(mission: Mission) -> list[tuple[int, int, str]]:
    """The mission's carried DO/CONDITION items, which the supervisor does not execute: (seq, command, what).

    :param mission: the mission (as downloaded or read from a file)
    """
    seqs = mavlink_seqs(mission)
    return [(seqs[n], int(item.command), CARRIED_COMMANDS[int(item.command)])
            for n, item in enumerate(mission.items) if item.kind is ItemKind.COMMAND]


def unexecuted_report(mission: Mission) -> str | None:
    """One line for the operator naming every item the supervisor does not execute, or None if there is none.

    The daemon reports it at preflight, next to the speed changes it does not fly; the ``mission`` CLI prints it.
    """
    items = unexecuted_items(mission)
    if not items:
        return None
    listed = "; ".join(f"seq {seq} {command_name(command)}: {what}" for seq, command, what in items)
    return (f"{len(items)} mission item{'s are' if len(items) > 1 else ' is'} not executed by the supervisor "
            f"(it flies the path in GUIDED; these act only when the autopilot flies the mission in AUTO): {listed}")


def _finite(value: object) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond any double
        return False


def mavlink_seqs(mission: Mission) -> list[int]:
    """The MAVLink seq each model item gets on upload (home is 0; a speed change takes a seq before its item)."""
    seqs: list[int] = []
    seq = 1
    for item in mission.items:
        if item.speed_mps is not None:
            seq += 1
        seqs.append(seq)
        seq += 1
    return seqs
