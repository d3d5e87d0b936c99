"""One mission item (``MissionItem``), what each ``ItemKind`` does and takes, and the item's conversions between
local NED and lat/lon about the origin.

An item has either a local position, a global position, an altitude only (take-off: "climb here") or no
position at all (RTL, land here, loiter here). A ``COMMAND`` item is a DO/CONDITION mission item that does not
move the vehicle (camera, servo, relay, gimbal, ROI, condition, marker): it is kept exactly as MAVLink carries it
(command number, frame, seven params) so that it goes up to the autopilot and comes back unchanged, but it is
no point of the flown path; :func:`mission.mavlink_items.unexecuted_items` says which of them the supervisor does
not execute.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from mission.frames import AltFrame, Origin
from mission.geodesy import geodetic_to_ne_m, ne_to_geodetic_deg
from mission.mavlink_vocab import CARRIED_COMMANDS, COMMAND_FRAMES, XY_NOT_LAT_LON, command_name
from mission.values import MissionError, check_alt, check_finite, check_lat_lon, short_repr, wire_float

#: Largest north/east (m) of a local item from home: the local frame is the tangent plane at home, which holds
#: any multirotor mission with centuries of margin; beyond it a "local" point is a mistake, not a place.
MAX_LOCAL_OFFSET_M = 1_000_000.0


class ItemKind(StrEnum):
    """What an item asks the vehicle to do; the values are the names used in YAML files."""

    WAYPOINT = "waypoint"  #: MAV_CMD_NAV_WAYPOINT (16)
    LOITER_UNLIM = "loiter_unlim"  #: MAV_CMD_NAV_LOITER_UNLIM (17)
    LOITER_TURNS = "loiter_turns"  #: MAV_CMD_NAV_LOITER_TURNS (18)
    LOITER_TIME = "loiter_time"  #: MAV_CMD_NAV_LOITER_TIME (19)
    RTL = "rtl"  #: MAV_CMD_NAV_RETURN_TO_LAUNCH (20)
    LAND = "land"  #: MAV_CMD_NAV_LAND (21)
    TAKEOFF = "takeoff"  #: MAV_CMD_NAV_TAKEOFF (22)
    DELAY = "delay"  #: MAV_CMD_NAV_DELAY (93) with a delay in seconds: a hold where the vehicle is
    COMMAND = "command"  #: a DO/CONDITION item kept as MAVLink has it (mission.mavlink_vocab.CARRIED_COMMANDS)


#: Kinds whose position (when they have one) is a point of the flown path.
PATH_KINDS = frozenset({ItemKind.WAYPOINT, ItemKind.LOITER_UNLIM, ItemKind.LOITER_TURNS, ItemKind.LOITER_TIME,
                        ItemKind.TAKEOFF, ItemKind.LAND, ItemKind.DELAY})
#: Kinds for which "no position" means "where the vehicle is, at its current height".
HERE_ALT_KINDS = frozenset({ItemKind.LAND, ItemKind.LOITER_UNLIM, ItemKind.LOITER_TURNS, ItemKind.LOITER_TIME,
                            ItemKind.DELAY})
#: Kinds with a hold time (s) at their point: a waypoint's param1, a loiter's time, a NAV_DELAY's seconds.
HOLD_KINDS = frozenset({ItemKind.WAYPOINT, ItemKind.LOITER_TIME, ItemKind.DELAY})
#: Kinds whose location ArduCopter fills in from the current one where it is zero (``loc_from_cmd``).
ALT_ZERO_IS_CURRENT_KINDS = frozenset({ItemKind.WAYPOINT, ItemKind.LOITER_UNLIM, ItemKind.LOITER_TURNS,
                                       ItemKind.LOITER_TIME})
#: Kinds that end the flown path: nothing after them is flown as a leg.
END_KINDS = frozenset({ItemKind.RTL, ItemKind.LAND})
#: The optional fields each kind carries: exactly those that reach one of its MAVLink params
#: (mission.mavlink_items): WAYPOINT p1 hold, p2 acceptance radius; LOITER_TIME p1 time, p3 radius;
#: LOITER_TURNS p1 turns, p3 radius; LOITER_UNLIM p3 radius. ``speed_mps`` (a DO_CHANGE_SPEED item before
#: the item) goes with every kind. Any other field is refused rather than lost on upload or conversion.
KIND_FIELDS: dict[ItemKind, frozenset[str]] = {
    ItemKind.WAYPOINT: frozenset({"hold_s", "acceptance_radius_m"}),
    ItemKind.LOITER_TIME: frozenset({"hold_s", "loiter_radius_m"}),
    ItemKind.LOITER_TURNS: frozenset({"turns", "loiter_radius_m"}),
    ItemKind.LOITER_UNLIM: frozenset({"loiter_radius_m"}),
    ItemKind.RTL: frozenset(),
    ItemKind.LAND: frozenset(),
    ItemKind.TAKEOFF: frozenset(),
    ItemKind.DELAY: frozenset({"hold_s"}),
    ItemKind.COMMAND: frozenset({"command", "frame", "params"}),
}


@dataclass(frozen=True)
class MissionItem:
    """One mission item.

    :param kind: what the item does
    :param ned_m: local position (north, east, down) in metres about the origin, or None
    :param lat_deg: latitude (deg) of a global position, or None
    :param lon_deg: longitude (deg) of a global position, or None
    :param alt_m: altitude (m) in ``alt_frame`` of a global or altitude-only item, or None;
        unused when ``ned_m`` is given (its height is ``-ned_m[2]``, relative to home)
    :param alt_frame: reference of ``alt_m``
    :param hold_s: time (s) to wait at the item (waypoint hold, loiter time), >= 0
    :param acceptance_radius_m: radius (m) within which the item counts as reached, or None for the default
    :param speed_mps: horizontal speed (m/s) from the previous item to this one, or None to keep the current
    :param turns: number of turns of a LOITER_TURNS item, or None
    :param loiter_radius_m: radius (m) of a loiter, or None; negative = counter-clockwise, as MAVLink's and
        ArduPilot's param3 of LOITER_TURNS/UNLIM/TIME (Location::loiter_ccw), so the sign is kept, never 0
    :param command: MAV_CMD number of a COMMAND item (one of mission.mavlink_vocab.CARRIED_COMMANDS)
    :param frame: MAV_FRAME of a COMMAND item, as the file or the autopilot gave it
    :param params: a COMMAND item's param1..param4, x, y, z as MISSION_ITEM (float) carries them: x/y are degrees
        where the command holds a location (ROI), plain numbers otherwise
    Which optional fields a kind takes is :data:`KIND_FIELDS`; any other is refused with its name.
    """

    kind: ItemKind
    ned_m: tuple[float, float, float] | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    alt_frame: AltFrame = AltFrame.RELATIVE
    hold_s: float = 0.0
    acceptance_radius_m: float | None = None
    speed_mps: float | None = None
    turns: float | None = None
    loiter_radius_m: float | None = None
    command: int | None = None
    frame: int | None = None
    params: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        kind = ItemKind(self.kind)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "alt_frame", AltFrame(self.alt_frame))
        if kind is ItemKind.COMMAND:
            self._check_command()
        elif self.command is not None or self.frame is not None or self.params is not None:
            raise MissionError(f"{kind.value}: command, frame and params belong to 'command' items only")
        if self.ned_m is not None:
            if len(self.ned_m) != 3:
                raise MissionError(f"{kind.value}: ned_m needs 3 values (north, east, down), got {len(self.ned_m)}")
            ned = tuple(wire_float(v, f"{kind.value}.{axis}") for axis, v in zip(("north_m", "east_m", "down_m"),
                                                                                    self.ned_m, strict=True))
            for axis, v in zip(("north", "east"), ned, strict=False):
                if abs(v) > MAX_LOCAL_OFFSET_M:
                    raise MissionError(f"{kind.value}.{axis}_m: {v:g} m from home is not a local position (at most "
                                       f"{MAX_LOCAL_OFFSET_M:g} m; give lat_deg/lon_deg for a far place)")
            check_alt(-ned[2], f"{kind.value}.alt_m")
            object.__setattr__(self, "ned_m", ned)
            if self.lat_deg is not None or self.lon_deg is not None:
                raise MissionError(f"{kind.value}: give either a local position (ned_m) or lat/lon, not both")
        if (self.lat_deg is None) != (self.lon_deg is None):
            raise MissionError(f"{kind.value}: lat_deg and lon_deg come together")
        if self.lat_deg is not None:
            check_lat_lon(self.lat_deg, self.lon_deg, kind.value)
            if self.alt_m is None:
                raise MissionError(f"{kind.value}: a global position needs alt_m")
        if self.alt_m is not None:
            check_alt(self.alt_m, f"{kind.value}.alt_m")
        for name in ("hold_s", "acceptance_radius_m", "speed_mps", "turns", "loiter_radius_m"):
            value = getattr(self, name)
            if value is not None:
                check_finite(value, f"{kind.value}.{name}")
        for name in ("hold_s", "turns"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise MissionError(f"{kind.value}.{name} must be >= 0, got {value}")
        for name in ("acceptance_radius_m", "speed_mps"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise MissionError(f"{kind.value}.{name} must be > 0 (or left out), got {value}")
        if self.loiter_radius_m is not None and self.loiter_radius_m == 0:
            raise MissionError(f"{kind.value}.loiter_radius_m must be non-zero (negative = counter-clockwise) or "
                               "left out, got 0")
        for name in ("hold_s", "acceptance_radius_m", "turns", "loiter_radius_m"):
            value = getattr(self, name)
            if (value if name == "hold_s" else value is not None) and name not in KIND_FIELDS[kind]:
                if kind is ItemKind.COMMAND:
                    raise MissionError(f"command: {name} means nothing for a command item (it carries only "
                                       "command, frame, params and speed_mps)")
                takes = ", ".join(sorted(KIND_FIELDS[kind] | {"speed_mps"}))
                raise MissionError(f"{kind.value}: {name} means nothing for a {kind.value} item (no MAVLink "
                                   f"parameter carries it there, so it would be lost); a {kind.value} takes {takes}")
        horizontal = self.ned_m is not None or self.lat_deg is not None
        if kind is ItemKind.RTL and (horizontal or self.alt_m is not None):
            raise MissionError("rtl takes no position or altitude (ArduPilot's RTL_ALT decides)")
        if kind is ItemKind.DELAY and (horizontal or self.alt_m is not None or not self.hold_s > 0):
            raise MissionError("delay waits where the vehicle is: it takes hold_s > 0 (seconds) and no position or "
                               "altitude (MAV_CMD_NAV_DELAY)")
        if kind in (ItemKind.TAKEOFF, ItemKind.WAYPOINT) and not horizontal and self.alt_m is None:
            raise MissionError(f"{kind.value} needs a position or at least alt_m")
        if kind in HERE_ALT_KINDS and not horizontal and self.alt_m == 0.0:
            # ArduPilot reads altitude 0 on a land/loiter "here" as "the current altitude": the same as none
            object.__setattr__(self, "alt_m", None)

    def _check_command(self) -> None:
        if self.ned_m is not None or self.lat_deg is not None or self.alt_m is not None:
            raise MissionError("command: a command item keeps its location in params (x, y, z), not in "
                               "ned_m/lat_deg/lon_deg/alt_m")
        if isinstance(self.command, bool) or not isinstance(self.command, int | np.integer):
            raise MissionError(f"command: command must be a MAV_CMD number, got {short_repr(self.command)}")
        if int(self.command) not in CARRIED_COMMANDS:
            raise MissionError(f"command: {command_name(self.command)} is not a command the mission carries "
                               "unexecuted (see mission.mavlink_vocab.CARRIED_COMMANDS)")
        frame = 2 if self.frame is None else self.frame  # MAV_FRAME_MISSION, as QGC writes DO items
        if isinstance(frame, bool) or not isinstance(frame, int | np.integer) or not 0 <= int(frame) <= 255:
            raise MissionError(f"command: frame must be a MAV_FRAME number 0..255, got {short_repr(frame)}")
        if int(frame) not in COMMAND_FRAMES:
            # AP_Mission::mavlink_int_to_mission_cmd answers MAV_MISSION_UNSUPPORTED_FRAME to any other frame of
            # a command with a location (ROI, DO_LAND_START); for the others it ignores the frame, so a local,
            # body or unknown frame there is a broken file, not a choice
            raise MissionError(f"command: frame {int(frame)} is not a mission frame ArduPilot takes for "
                               f"{command_name(self.command)} (one of {', '.join(map(str, sorted(COMMAND_FRAMES)))}: "
                               "MAV_FRAME_GLOBAL*, MISSION, GLOBAL_RELATIVE_ALT*, GLOBAL_TERRAIN_ALT*)")
        params = (0.0,) * 7 if self.params is None else self.params
        if isinstance(params, str | bytes) or not hasattr(params, "__len__") or len(params) != 7:
            raise MissionError(f"command: params needs 7 numbers (param1..param4, x, y, z), got {short_repr(params)}")
        for index, value in enumerate(params):
            check_finite(value, f"command.params[{index}]")
        x, y = float(params[4]), float(params[5])
        if int(self.command) in XY_NOT_LAT_LON:
            # carried unscaled in MISSION_ITEM_INT's int32 x/y (AP_Mission keeps them in integer fields)
            if not (abs(round(x)) < 2**31 and abs(round(y)) < 2**31):
                raise MissionError(f"command: {command_name(self.command)} x/y {x:g}, {y:g} do not fit MAVLink's "
                                   "32-bit integer x/y")
        elif not (-90.0 <= x <= 90.0 and -180.0 <= y <= 180.0):
            raise MissionError(f"command: {command_name(self.command)} x/y {x:g}, {y:g} are not a latitude/longitude "
                               "in degrees (ArduPilot answers MAV_MISSION_INVALID_PARAM5_X/PARAM6_Y)")
        object.__setattr__(self, "command", int(self.command))
        object.__setattr__(self, "frame", int(frame))
        object.__setattr__(self, "params", tuple(float(v) for v in params))

    @property
    def is_local(self) -> bool:
        """True when the item's position is local NED."""
        return self.ned_m is not None

    @property
    def is_global(self) -> bool:
        """True when the item's position is latitude/longitude."""
        return self.lat_deg is not None

    def keeps_current_altitude(self) -> bool:
        """A waypoint or loiter at altitude 0 (under a centimetre), with or without a position: ArduCopter reads
        that 0 as "no altitude given" and flies at the current altitude (``ModeAuto::loc_from_cmd``)."""
        return (self.kind in ALT_ZERO_IS_CURRENT_KINDS and self.alt_m is not None
                and int(self.alt_m * 100.0) == 0)  # the wire altitude in whole cm, as AP_Mission stores it

    @property
    def has_horizontal(self) -> bool:
        """True when the item has a horizontal position (local or global)."""
        return self.ned_m is not None or self.lat_deg is not None

    def height_above_home_m(self, origin: Origin | None) -> float | None:
        """Height above home (m), or None if the item gives no altitude.

        :param origin: the mission origin (home); needed only for AMSL altitudes
        """
        if self.ned_m is not None:
            return -self.ned_m[2]
        if self.alt_m is None:
            return None
        if self.alt_frame is AltFrame.RELATIVE:
            return self.alt_m
        if origin is None:
            raise MissionError(f"{self.kind.value}: an AMSL altitude needs a mission origin to become a height")
        return self.alt_m - origin.alt_amsl_m

    def to_local_ned(self, origin: Origin | None, frame_origin: Origin | None = None) -> np.ndarray | None:
        """The item's position as local NED (m), shape (3,), or None if it has no horizontal position.

        :param origin: the mission origin (home), reference of relative heights and of local items
        :param frame_origin: express the result about this point instead (e.g. the EKF origin): north/east from
            it, down = -(AMSL altitude of the item - AMSL altitude of frame_origin); relative heights still
            count from ``origin`` (home), or from ``frame_origin`` when the mission has no origin
        """
        frame = frame_origin or origin
        if self.ned_m is not None:
            ned = np.array(self.ned_m, dtype=float)
            if frame_origin is None or frame_origin == origin:
                return ned
            if origin is None:
                raise MissionError("a local item cannot be moved to another frame without a mission origin")
            lat, lon = ne_to_geodetic_deg(ned[0], ned[1], origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
            n, e = geodetic_to_ne_m(lat, lon, frame.lat_deg, frame.lon_deg, frame.alt_amsl_m)
            return np.array([n, e, ned[2] - (origin.alt_amsl_m - frame.alt_amsl_m)])
        if self.lat_deg is None:
            return None
        if frame is None:
            raise MissionError(f"{self.kind.value}: a lat/lon item needs a mission origin to become local NED")
        n, e = geodetic_to_ne_m(self.lat_deg, self.lon_deg, frame.lat_deg, frame.lon_deg, frame.alt_amsl_m)
        height_m = self.height_above_home_m(origin if origin is not None else frame)
        home_alt = (origin or frame).alt_amsl_m
        return np.array([n, e, -(height_m + home_alt - frame.alt_amsl_m)])

    def as_local(self, origin: Origin | None) -> MissionItem:
        """This item with its position (if global) re-expressed as local NED about ``origin``."""
        if self.lat_deg is None:
            if self.ned_m is None and self.alt_m is not None and self.alt_frame is AltFrame.AMSL:
                return dataclasses.replace(self, alt_m=self.height_above_home_m(origin), alt_frame=AltFrame.RELATIVE)
            return self
        ned = self.to_local_ned(origin)
        return dataclasses.replace(self, ned_m=tuple(float(v) for v in ned), lat_deg=None, lon_deg=None, alt_m=None,
                                   alt_frame=AltFrame.RELATIVE)

    def as_global(self, origin: Origin, alt_frame: AltFrame = AltFrame.RELATIVE) -> MissionItem:
        """This item with its position (if local) re-expressed as lat/lon about ``origin``.

        :param origin: the anchor of the local frame (home)
        :param alt_frame: the altitude frame the converted item gets
        """
        if self.ned_m is None:
            return self
        lat, lon = ne_to_geodetic_deg(self.ned_m[0], self.ned_m[1], origin.lat_deg, origin.lon_deg,
                                      origin.alt_amsl_m)
        height = -self.ned_m[2]
        alt = height if alt_frame is AltFrame.RELATIVE else height + origin.alt_amsl_m
        return dataclasses.replace(self, ned_m=None, lat_deg=lat, lon_deg=lon, alt_m=alt, alt_frame=alt_frame)

    @classmethod
    def from_local_ned(cls, kind: ItemKind, ned_m: Sequence[float], **fields: object) -> MissionItem:
        """An item at a local NED position (m).

        :param kind: what the item does
        :param ned_m: (north, east, down) in metres about the origin
        :param fields: any other :class:`MissionItem` field (hold_s, acceptance_radius_m, speed_mps, ...)
        """
        return cls(kind=kind, ned_m=tuple(float(v) for v in ned_m), **fields)
