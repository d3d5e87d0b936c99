"""The one mission model: an origin, an ordered list of items and mission-level settings (``Mission``), and the
flown path they make; importers take every mission name from here (items, frames, values are re-exported).

Frames, stated once:
- A local position ``ned_m`` is (north, east, down) in metres about the mission origin. Its height,
  ``-down``, is the height above home, exactly ArduPilot's relative altitude frame.
- A global position is latitude/longitude (deg, WGS-84) plus ``alt_m`` in an explicit :class:`AltFrame`:
  ``RELATIVE`` (above home, MAV_FRAME_GLOBAL_RELATIVE_ALT) or ``AMSL`` (MAV_FRAME_GLOBAL).
- The origin is the vehicle's home: the anchor of the local frame and the reference of relative heights.
  ``origin=None`` means a plain local frame that gets its anchor (the vehicle's home) only at upload.

Rooms: ``mission.values`` (the numbers a mission may hold, ``MissionError``), ``mission.frames`` (``Origin``,
``AltFrame``), ``mission.item`` (``MissionItem``, ``ItemKind`` and what each kind takes), this module (the
settings, the mission and its path).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mission.frames import AltFrame, Origin
from mission.item import (
    ALT_ZERO_IS_CURRENT_KINDS,
    END_KINDS,
    HERE_ALT_KINDS,
    HOLD_KINDS,
    KIND_FIELDS,
    MAX_LOCAL_OFFSET_M,
    PATH_KINDS,
    ItemKind,
    MissionItem,
)
from mission.values import FLOAT32_MAX, MAX_ALT_M, MissionError, check_alt, check_finite, short_repr, wire_float

__all__ = [
    "ALT_ZERO_IS_CURRENT_KINDS", "END_KINDS", "FLOAT32_MAX", "HERE_ALT_KINDS", "HOLD_KINDS", "KIND_FIELDS",
    "MAX_ALT_M", "MAX_ITEMS", "MAX_LOCAL_OFFSET_M", "MIN_BOUNDING_BOX_M", "PATH_KINDS", "AltFrame", "ItemKind",
    "Mission", "MissionError", "MissionItem", "MissionSettings", "Origin", "short_repr", "wire_float",
]

#: Smallest bounding box (m) a mission file or the CLI accepts: legs shorter than about the capture radius
#: (0.635 m) are reached as soon as they begin, and a tiny box only multiplies legs (see mission.legs.MAX_LEGS).
MIN_BOUNDING_BOX_M = 1.0

#: Longest mission a file or a vehicle transfer may hold. The wire limit is 65 535 (uint16 seq); ArduPilot
#: stores ~700 items on a 16 KiB-FRAM board and a few thousand with BRD_SD_MISSION, and answers NO_SPACE
#: beyond that. 10 000 leaves room for any real vehicle and keeps a hostile file from costing minutes.
MAX_ITEMS = 10_000


@dataclass(frozen=True)
class MissionSettings:
    """Mission-level settings.

    :param bounding_box_m: longest leg (m); the paper's bounding box, 20 m; >= MIN_BOUNDING_BOX_M
    :param default_alt_m: height above home (m) for items that give none
    :param speed_mps: horizontal cruise speed (m/s), ArduPilot's WPNAV_SPEED; the paper's 3 m/s
    :param acceptance_radius_m: default radius (m) within which a leg target counts as reached;
        0.635 m is the paper's "propeller arm span" capture radius
    """

    bounding_box_m: float = 20.0
    default_alt_m: float = 10.0
    speed_mps: float = 3.0
    acceptance_radius_m: float = 0.635

    def __post_init__(self) -> None:
        for name in ("bounding_box_m", "speed_mps", "acceptance_radius_m"):
            value = getattr(self, name)
            check_finite(value, f"settings.{name}")
            if value <= 0:
                raise MissionError(f"settings.{name} must be > 0, got {value}")
        if self.bounding_box_m < MIN_BOUNDING_BOX_M:
            raise MissionError(f"settings.bounding_box_m must be >= {MIN_BOUNDING_BOX_M:g} m, got "
                               f"{self.bounding_box_m}")
        check_alt(self.default_alt_m, "settings.default_alt_m")


@dataclass
class Mission:
    """A mission: an optional origin, items in flight order, and settings.

    :param items: the items, in order (seq 1.. on the vehicle; seq 0 is home)
    :param origin: the vehicle's home anchoring the local frame, or None for a plain local frame
    :param settings: mission-level settings
    :param name: a label for humans
    :param notes: what the file held besides the mission and is not part of it (a QGC plan's geofence and rally
        points), for the operator; not compared and not written
    """

    items: list[MissionItem]
    origin: Origin | None = None
    settings: MissionSettings = field(default_factory=MissionSettings)
    name: str | None = None
    notes: tuple[str, ...] = field(default=(), compare=False)

    def validate(self) -> None:
        """Raise :class:`MissionError` naming the first problem: empty, too long, or unusable positions."""
        if not self.items:
            raise MissionError("the mission has no items")
        if len(self.items) > MAX_ITEMS:
            raise MissionError(f"the mission has {len(self.items)} items; at most {MAX_ITEMS} are supported")
        for i, item in enumerate(self.items):
            if not isinstance(item, MissionItem):
                raise MissionError(f"item {i} is a {type(item).__name__}, not a MissionItem")
            if self.origin is None and item.alt_frame is AltFrame.AMSL and item.alt_m is not None:
                if item.lat_deg is None:
                    raise MissionError(f"item {i} ({item.kind.value}): an AMSL altitude needs a mission origin")
            if item.kind is ItemKind.LOITER_TURNS and item.turns is None:
                raise MissionError(f"item {i} (loiter_turns) needs turns")

    @property
    def has_local_items(self) -> bool:
        """True when some item is given in local NED (so an upload needs an anchor)."""
        return any(item.ned_m is not None for item in self.items)

    def to_local_ned(self, frame_origin: Origin | None = None) -> Mission:
        """This mission with every global item re-expressed as local NED about its origin.

        :param frame_origin: must be None or the mission origin; use :meth:`path_ned_m` for other frames
        """
        if frame_origin is not None and frame_origin != self.origin:
            raise MissionError("to_local_ned keeps the mission origin; use path_ned_m(frame_origin=...) instead")
        return dataclasses.replace(self, items=[item.as_local(self.origin) for item in self.items])

    def from_local_ned(self, origin: Origin | None = None, alt_frame: AltFrame = AltFrame.RELATIVE) -> Mission:
        """This mission with every local item re-expressed as lat/lon.

        :param origin: anchor for the local items; defaults to the mission origin; becomes the mission origin
        :param alt_frame: altitude frame of the converted items
        """
        anchor = origin or self.origin
        if anchor is None:
            if self.has_local_items:
                raise MissionError("a local mission needs an origin (the vehicle's home) to become lat/lon")
            return dataclasses.replace(self)
        return dataclasses.replace(self, origin=anchor,
                                   items=[item.as_global(anchor, alt_frame) for item in self.items])

    to_global = from_local_ned

    def path_ned_m(self, frame_origin: Origin | None = None,
                   start_ned_m: np.ndarray | Sequence[float] | None = None) -> list[tuple[int, np.ndarray]]:
        """The flown path as (item index, NED position) pairs, in order.

        Items without a horizontal position fly where the vehicle is, as ArduCopter's ModeAuto does for
        latitude/longitude 0/0 (``loc_from_cmd``, ``do_loiter_unlimited``): "where it is" is the previous path
        point (the destination it has just reached), or ``start_ned_m`` (else home on the ground) for the
        first one. So a waypoint or loiter with only an altitude is a vertical leg over that point, and one
        with no altitude either (a loiter "here") stays at that point: a zero-length leg that keeps its hold.
        Take-off climbs straight up in the same way: like ArduCopter's take-off, it uses only the item's
        altitude, whatever position it carries, and never descends (above that altitude it keeps the current
        height, as ``ModeAuto::takeoff_start`` takes the higher of the two). The path ends with
        :meth:`path_end` (a LAND with a position adds its point at the current height; RTL and a LAND "here"
        add nothing).

        :param frame_origin: express positions about this point instead of the mission origin
        :param start_ned_m: where the vehicle is before the first item (same frame), or None
        """
        shift = 0.0  # down of home in the output frame (heights above home -> that frame)
        if frame_origin is not None and self.origin is not None:
            shift = self.origin.alt_amsl_m - frame_origin.alt_amsl_m
        start = None if start_ned_m is None else np.asarray(start_ned_m, dtype=float).reshape(3)
        points: list[tuple[int, np.ndarray]] = []

        def here() -> np.ndarray:
            if points:
                return points[-1][1]
            return start if start is not None else np.array([0.0, 0.0, -shift])

        end = self.path_end()
        for index, item in enumerate(self.items):
            if item is end and item.kind is ItemKind.RTL:
                break
            ned = item.to_local_ned(self.origin, frame_origin)
            if item is end:
                if ned is not None:  # fly over at the current height, then descend
                    down = here()[2] if points or start is not None else ned[2]
                    points.append((index, np.array([ned[0], ned[1], down])))
                break
            if item.kind is ItemKind.TAKEOFF or (ned is None and item.kind in PATH_KINDS):
                prev = here()
                if ned is not None:  # a take-off's position: only its height counts
                    down = ned[2]
                else:
                    height = item.height_above_home_m(self.origin)
                    down = prev[2] if height is None or item.keeps_current_altitude() else -height - shift
                if item.kind is ItemKind.TAKEOFF:
                    # ModeAuto::takeoff_start: the target is MAX(item altitude, current altitude): a take-off
                    # never descends (already above it, the vehicle stays at its height)
                    down = min(down, prev[2])
                ned = np.array([prev[0], prev[1], down])
            elif ned is not None and item.keeps_current_altitude():
                ned = np.array([ned[0], ned[1], here()[2]])
            if ned is None:
                continue
            points.append((index, ned))
        return points

    def path_end(self) -> MissionItem | None:
        """The item that ends the flown path: the first RTL or LAND (None when the path just stops after its
        last point). Items after it are never flown; it decides how the flight ends."""
        return next((item for item in self.items if item.kind in (ItemKind.RTL, ItemKind.LAND)), None)
