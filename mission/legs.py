"""Splitting a path into legs no longer than the bounding box: the paper's Algorithm 2, line 1.

Each segment between consecutive path points of length L becomes n = ceil(L / box) legs of equal length
L / n, so intermediate targets are evenly spaced and every original point is a leg target exactly (copied,
not recomputed). A point within MIN_LEG_M (1 um) of the previous target adds no leg, unless it has a hold
(a waypoint repeated with hold_s, a loiter "here") or is a take-off the vehicle is already at or above: then a
zero-length leg (start = target = the previous target) ends its item and keeps the hold. Pure functions, numpy
inside.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.model import HOLD_KINDS, ItemKind, Mission, MissionError, Origin

#: Default capture radius (m): the paper's "within a propeller arm span" of the target.
DEFAULT_ACCEPTANCE_RADIUS_M = 0.635
#: A point closer than this (m) to the previous target adds no leg (a zero-length one if it has a hold).
MIN_LEG_M = 1e-6
#: Relative slack when counting how many legs a segment needs, so L = k * box exactly gives k legs.
_COUNT_SLACK = 1e-9
#: Most legs one plan may have: a tiny box on a long path would otherwise take minutes and gigabytes
#: (the Langley path in a 0.0001 m box is 12 million legs); 100 000 is 100 km in 1 m legs.
MAX_LEGS = 100_000
#: Longest waypoint/loiter hold (s) ArduPilot stores: AP_Mission keeps param1 in a uint16.
_MAX_HOLD_S = 65_535


@dataclass(frozen=True, eq=False)
class Leg:
    """One granular navigation problem: fly from ``start_ned_m`` to ``target_ned_m``.

    :param index: position of the leg in the plan, from 0
    :param start_ned_m: where the leg starts (NED, m), shape (3,), read-only
    :param target_ned_m: the leg's target (NED, m), shape (3,), read-only (it is the next leg's start)
    :param item_seq: MAVLink mission seq (or waypoint index, for :func:`plan_legs`) of the item the leg flies to
    :param is_item_end: True when the target is that original item's position (the leg that completes it)
    :param corridor_half_width_m: how far (m) from the segment start-target the vehicle may stray
    :param acceptance_radius_m: radius (m) within which the target counts as reached
    :param length_m: distance from start to target (m)
    :param speed_mps: horizontal cruise speed on this leg (m/s)
    :param hold_s: time to wait at the target once reached (s); only on item ends
    """

    index: int
    start_ned_m: np.ndarray
    target_ned_m: np.ndarray
    item_seq: int
    is_item_end: bool
    corridor_half_width_m: float
    acceptance_radius_m: float
    length_m: float
    speed_mps: float | None = None
    hold_s: float = 0.0

    @property
    def direction_ned(self) -> np.ndarray:
        """Unit vector from start to target (zeros for a zero-length leg)."""
        d = self.target_ned_m - self.start_ned_m
        return d / self.length_m if self.length_m > 0 else np.zeros(3)

    def cross_track_m(self, position_ned_m: np.ndarray) -> float:
        """Distance (m) from a position to the leg's segment (clamped to its ends)."""
        return float(segment_distance_m(position_ned_m, self.start_ned_m, self.target_ned_m))

    def in_corridor(self, position_ned_m: np.ndarray) -> bool:
        """True when a position lies within the leg's corridor."""
        return self.cross_track_m(position_ned_m) <= self.corridor_half_width_m

    def reached(self, position_ned_m: np.ndarray) -> bool:
        """True when a position is within the acceptance radius of the target."""
        return float(np.linalg.norm(np.asarray(position_ned_m, dtype=float) - self.target_ned_m)) \
            <= self.acceptance_radius_m


def segment_distance_m(position_ned_m: np.ndarray | Sequence[float], start_ned_m: np.ndarray | Sequence[float],
                       target_ned_m: np.ndarray | Sequence[float]) -> np.ndarray:
    """Distance (m) from each position to the segment start-target, clamped to its ends (a zero-length
    segment is its point); all arguments broadcast over leading axes, (..., 3) -> (...)."""
    p = np.asarray(position_ned_m, float) - np.asarray(start_ned_m, float)
    d = np.asarray(target_ned_m, float) - np.asarray(start_ned_m, float)
    length2 = np.sum(d * d, axis=-1, keepdims=True)
    along = np.sum(p * d, axis=-1, keepdims=True)
    t = np.clip(np.divide(along, length2, out=np.zeros(np.broadcast_shapes(along.shape, length2.shape)),
                          where=length2 > 0), 0.0, 1.0)
    return np.linalg.norm(p - t * d, axis=-1)


def line_distance_m(position_ned_m: np.ndarray | Sequence[float], start_ned_m: np.ndarray | Sequence[float],
                    target_ned_m: np.ndarray | Sequence[float]) -> np.ndarray:
    """Distance (m) from each position to the infinite line through start and target (the paper's cross-track
    error; a zero-length leg gives the distance to its point), broadcast as :func:`segment_distance_m`."""
    p = np.asarray(position_ned_m, float) - np.asarray(start_ned_m, float)
    d = np.asarray(target_ned_m, float) - np.asarray(start_ned_m, float)
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.divide(d, norm, out=np.zeros(np.broadcast_shapes(d.shape, norm.shape)), where=norm > 1e-9)
    return np.linalg.norm(p - np.sum(p * u, axis=-1, keepdims=True) * u, axis=-1)


def polyline_distance_m(position_ned_m: np.ndarray | Sequence[float],
                        vertices_ned_m: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    """Distance (m) from each position to a polyline: the nearest of its segments (one vertex: the point).

    :param position_ned_m: (..., 3) positions
    :param vertices_ned_m: (V, 3) one polyline for every position, or (..., V, 3) one per position (a batch of
        vehicles each on its own path; pad a shorter path by repeating its last vertex, which adds no distance)
    :returns: (...) distances
    """
    p = np.asarray(position_ned_m, float)
    v = np.asarray(vertices_ned_m, float)
    if v.ndim < 2 or v.shape[-1] != 3 or v.shape[-2] == 0:
        raise ValueError(f"vertices_ned_m must have shape (..., V >= 1, 3), got {v.shape}")
    if v.shape[-2] == 1:
        return np.linalg.norm(p - v[..., 0, :], axis=-1)
    per_segment = segment_distance_m(p[..., None, :], v[..., :-1, :], v[..., 1:, :])
    return per_segment.min(axis=-1)


def plan_legs(waypoints_ned_m: np.ndarray | Sequence[Sequence[float]], box_m: float = 20.0,
              start_ned_m: np.ndarray | Sequence[float] | None = None, *,
              item_seqs: Sequence[int] | None = None,
              acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
              item_acceptance_radii_m: Sequence[float | None] | None = None,
              corridor_half_width_m: float | None = None,
              speeds_mps: Sequence[float | None] | None = None,
              holds_s: Sequence[float] | None = None,
              item_always_ends: Sequence[bool] | None = None) -> list[Leg]:
    """Split a path through waypoints into legs no longer than ``box_m``.

    :param waypoints_ned_m: (N, 3) path points, NED metres
    :param box_m: the bounding box (m): no leg is longer; > 0
    :param start_ned_m: where the vehicle starts; None to start at the first waypoint (which then adds no leg,
        unless it has a hold: a zero-length leg keeps it)
    :param item_seqs: the item seq of each waypoint (default: its index)
    :param acceptance_radius_m: capture radius (m) of intermediate targets and of waypoints without their own
    :param item_acceptance_radii_m: per-waypoint capture radius (m), None entries take the default
    :param corridor_half_width_m: corridor half-width (m); default half the box, the paper's out-of-bounds margin
    :param speeds_mps: per-waypoint cruise speed (m/s) for the legs flying to it, None entries keep the previous
    :param holds_s: per-waypoint hold time (s) once reached
    :param item_always_ends: per waypoint, True to end its item with a zero-length leg even when it is where the last
        target was and has no hold (a take-off the vehicle is already above: ArduCopter completes it at once)
    :raises ValueError: bad shapes, non-finite coordinates, non-positive box
    :raises mission.model.MissionError: (a ValueError) more than :data:`MAX_LEGS` legs would be needed
    """
    points = np.asarray(waypoints_ned_m, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"waypoints_ned_m must have shape (N, 3), got {points.shape}")
    if not (isinstance(box_m, int | float) and math.isfinite(box_m) and box_m > 0):
        raise ValueError(f"box_m must be a finite number > 0, got {box_m!r}")
    if not np.all(np.isfinite(points)):
        raise ValueError("waypoints_ned_m contains NaN or infinite coordinates")
    count = len(points)
    seqs = list(range(count)) if item_seqs is None else [int(s) for s in item_seqs]
    radii = [None] * count if item_acceptance_radii_m is None else list(item_acceptance_radii_m)
    speeds = [None] * count if speeds_mps is None else list(speeds_mps)
    holds = [0.0] * count if holds_s is None else [float(h) for h in holds_s]
    always_end = [False] * count if item_always_ends is None else [bool(a) for a in item_always_ends]
    for name, values in (("item_seqs", seqs), ("item_acceptance_radii_m", radii), ("speeds_mps", speeds),
                         ("holds_s", holds), ("item_always_ends", always_end)):
        if len(values) != count:
            raise ValueError(f"{name} has {len(values)} entries for {count} waypoints")
    half_width = box_m / 2.0 if corridor_half_width_m is None else float(corridor_half_width_m)

    if start_ned_m is not None:
        start = np.asarray(start_ned_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(start)):
            raise ValueError("start_ned_m contains NaN or infinite coordinates")
        path = np.vstack([start, points])
        first_target = 0
    elif count and holds[0] > 0:
        # starting at a first waypoint that holds (a waypoint's hold_s, a loiter "here"): the vehicle is there, so
        # its hold is a zero-length leg, as for any point repeated with a hold; it was dropped with the point
        path = np.vstack([points[:1], points])
        first_target = 0
    else:
        if count == 0:
            return []
        path = points
        first_target = 1
    if len(path) < 2:
        return []
    seg_lengths = np.sqrt(np.sum(np.diff(path, axis=0) ** 2, axis=1))
    with np.errstate(over="ignore"):
        needed = float(np.sum(np.maximum(np.ceil(seg_lengths / box_m - _COUNT_SLACK), 1.0)))
    if needed > MAX_LEGS:
        total_m = float(np.sum(seg_lengths))
        raise MissionError(f"a bounding box of {box_m:g} m splits the {total_m:.1f} m path into {needed:.3g} legs; "
                           f"at most {MAX_LEGS} are planned: use a box of at least {total_m / MAX_LEGS:.3g} m")

    legs: list[Leg] = []
    speed: float | None = speeds[0] if first_target == 1 else None
    previous = path[0].copy()
    previous.setflags(write=False)
    new_leg = Leg  # local name: this loop runs once per leg
    acceptance_m = float(acceptance_radius_m)
    for s in range(len(path) - 1):
        wp_index = s + first_target
        if speeds[wp_index] is not None:
            speed = speeds[wp_index]
        b = path[s + 1]
        seg = b - previous
        length = math.sqrt(float(seg @ seg))
        seq = seqs[wp_index]
        radius = radii[wp_index] if radii[wp_index] is not None else acceptance_radius_m
        if length <= MIN_LEG_M:
            if holds[wp_index] > 0 or always_end[wp_index]:
                # the same point again with a hold (a waypoint's hold, a loiter "here"), or a take-off with
                # nothing to climb: a zero-length leg that starts and ends at the last target, so the item still
                # ends (and is reported reached) and its hold is kept; legs still chain
                legs.append(new_leg(len(legs), previous, previous, seq, True, half_width, float(radius), 0.0,
                                    speed, holds[wp_index]))
            continue  # without a hold: nothing to fly or wait for, no leg
        n = max(int(math.ceil(length / box_m - _COUNT_SLACK)), 1)
        # all targets of the segment in one operation; the last row is the original point, copied exactly
        targets = previous + (np.arange(1, n + 1, dtype=float) / n)[:, None] * seg
        targets[-1] = b
        targets.setflags(write=False)  # each row is also the next leg's start: read-only so neither can drift
        piece_m = length / n
        for k in range(n - 1):
            target = targets[k]
            legs.append(new_leg(len(legs), previous, target, seq, False, half_width, acceptance_m, piece_m,
                                speed, 0.0))
            previous = target
        target = targets[n - 1]
        legs.append(new_leg(len(legs), previous, target, seq, True, half_width, float(radius), piece_m, speed,
                            holds[wp_index]))
        previous = target
    return legs


def mission_legs(mission: Mission, box_m: float | None = None, start_ned_m: np.ndarray | Sequence[float] | None = None,
                 frame_origin: Origin | None = None, corridor_half_width_m: float | None = None) -> list[Leg]:
    """The legs of a mission's flown path, each tagged with the MAVLink seq of its item.

    The path is :meth:`Mission.path_ned_m`: take-off climbs over the start, items without a position fly over
    the previous point (a hold there is a zero-length leg), RTL/LAND end it.

    :param mission: the mission (local or global items; global ones need its origin)
    :param box_m: longest leg (m); default the mission's ``settings.bounding_box_m``
    :param start_ned_m: the vehicle's position in the same frame; None starts at the first path point
    :param frame_origin: express legs about this point (e.g. the EKF origin) instead of the mission origin
    :param corridor_half_width_m: corridor half-width (m); default half the box
    :raises mission.model.MissionError: the mission holds an item the legs cannot fly as ArduCopter would
        (:func:`flight_refusal`)
    """
    from mission.mavlink_items import mavlink_seqs  # the one place that numbers items

    refusal = flight_refusal(mission)
    if refusal is not None:
        raise MissionError(refusal)
    settings = mission.settings
    box = settings.bounding_box_m if box_m is None else box_m
    path = mission.path_ned_m(frame_origin, start_ned_m)  # take-off and "here" items start where it stands
    if not path:
        return []
    seq_of = mavlink_seqs(mission)
    points = np.array([p for _, p in path], dtype=float)
    items = [mission.items[i] for i, _ in path]
    # a speed change before a command item (a camera trigger, say) applies from the next path item on
    carried: dict[int, float] = {}
    pending: float | None = None
    path_indices = {i for i, _ in path}
    for index, item in enumerate(mission.items):
        if item.speed_mps is not None:
            pending = item.speed_mps
        if index in path_indices and pending is not None:
            carried[index] = pending
            pending = None
    speeds: list[float | None] = [carried.get(i) for i, _ in path]
    if speeds and speeds[0] is None:
        speeds[0] = settings.speed_mps
    return plan_legs(points, box, start_ned_m, item_seqs=[seq_of[i] for i, _ in path],
                     acceptance_radius_m=settings.acceptance_radius_m,
                     item_acceptance_radii_m=[item.acceptance_radius_m for item in items],
                     corridor_half_width_m=corridor_half_width_m, speeds_mps=speeds,
                     holds_s=[_flown_hold_s(item) for item in items],
                     item_always_ends=[item.kind is ItemKind.TAKEOFF for item in items])


def _flown_hold_s(item: object) -> float:
    """The hold ArduCopter flies: a waypoint's or loiter's param1 is stored as whole seconds (AP_Mission
    ``cmd.p1 = packet.param1``, a uint16, so 2.5 s holds 2 s); a NAV_DELAY keeps its float seconds."""
    if item.kind not in HOLD_KINDS:
        return 0.0
    return item.hold_s if item.kind is ItemKind.DELAY else float(math.floor(item.hold_s))


def flight_refusal(mission: Mission) -> str | None:
    """Why the supervisor's straight GUIDED legs cannot fly this mission as ArduCopter's AUTO would, or None.

    - NAV_LOITER_TURNS circles its point (ModeAuto::do_circle; a radius of 0 circles at CIRCLE_RADIUS): legs to
      the centre would fly something else.
    - NAV_LOITER_UNLIM never completes (ModeAuto::verify_loiter_unlimited is always false), so a navigation item
      after it is never reached in AUTO; flying on to it would fly another mission.
    """
    from mission.mavlink_items import mavlink_seqs
    from mission.mavlink_vocab import command_name

    seqs = mavlink_seqs(mission)
    loiter_unlim: int | None = None
    for index, item in enumerate(mission.items):
        if item.kind is ItemKind.COMMAND:
            continue
        if loiter_unlim is not None:
            return (f"seq {seqs[loiter_unlim]}: {command_name(17)} never completes in ArduCopter (it loiters "
                    "until a pilot or GCS changes mode), so seq "
                    f"{seqs[index]} ({command_name(_command_of(item))}) after it would never be flown; end the "
                    "mission with it, or hold for a time with NAV_LOITER_TIME")
        if item.kind is ItemKind.LOITER_TURNS:
            radius = f"{abs(item.loiter_radius_m):g} m" if item.loiter_radius_m else "CIRCLE_RADIUS"
            return (f"seq {seqs[index]}: {command_name(18)} circles its point ({item.turns:g} turns at {radius}) in "
                    "ArduCopter, and the supervisor flies straight legs; hold there with NAV_LOITER_TIME or put "
                    "waypoints around the circle")
        if item.kind in (ItemKind.WAYPOINT, ItemKind.LOITER_TIME) and item.hold_s > _MAX_HOLD_S:
            return (f"seq {seqs[index]}: {command_name(_command_of(item))} hold {item.hold_s:g} s does not fit "
                    f"ArduPilot's 16-bit hold time (at most {_MAX_HOLD_S} s)")
        if item.kind is ItemKind.LOITER_UNLIM:
            loiter_unlim = index
        if item.kind in (ItemKind.RTL, ItemKind.LAND):
            return None  # nothing after the end of the path is flown
    return None


def _command_of(item: object) -> int:
    from mission.mavlink_items import KIND_TO_COMMAND

    return KIND_TO_COMMAND[item.kind]


def total_length_m(legs: Sequence[Leg]) -> float:
    """Sum of the legs' lengths (m)."""
    return float(sum(leg.length_m for leg in legs))


def estimated_time_s(legs: Sequence[Leg], default_speed_mps: float = 3.0) -> float:
    """Flight time (s) at cruise speed along the legs plus holds; ignores acceleration (a lower bound).

    :param legs: the legs
    :param default_speed_mps: speed for legs that carry none (m/s), > 0
    """
    total = 0.0
    for leg in legs:
        speed = leg.speed_mps or default_speed_mps
        total += leg.length_m / speed + leg.hold_s
    return total
