"""GUIDED (mode_guided.cpp): SET_POSITION_TARGET_* decoded into a submode and target, GUID_TIMEOUT, pausing.

The target is kept on the vehicle (``vehicle.guided``) in NED about the EKF origin, SI; this module decodes,
checks and hands it to the cascade.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mission.mavlink_vocab import (
    MAV_FRAME_BODY_NED,
    MAV_FRAME_BODY_OFFSET_NED,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
)
from sim_bridge.endpoint import speeds
from sim_bridge.endpoint.copter import TAKEOFF_DONE_TOLERANCE_M, GuidedSubmode, Mode
from sim_bridge.endpoint.geo import check_latlng

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")

# position_target type_mask bits (common.xml POSITION_TARGET_TYPEMASK)
MASK_POS = 0x007
MASK_VEL = 0x038
MASK_ACC = 0x1C0
MASK_FORCE = 0x200
MASK_YAW = 0x400
MASK_YAW_RATE = 0x800

ABSURD_LIMIT = 1000.0  # ArduPilot's sane_vel_or_acc_vector bound (m/s, m/s/s)
ABSURD_POSITION_M = 1.0e6  # a local target farther than this is garbage, not a destination

GUID_OPTION_WPNAV_FOR_POSITION = 1 << 6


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


def enter(vehicle: Vehicle) -> None:
    """ModeGuided::init: a stop, with nothing to expire."""
    vehicle.guided = GuidedTarget(updated_s=vehicle.time_s, timed_out=True)
    if vehicle.flying():
        vehicle.sim.brake(0)


def stop(vehicle: Vehicle, why: str) -> None:
    """ModeGuided::init(true): zero velocity target, i.e. stop and hold (logged)."""
    log.warning("GUIDED target refused (%s): stopping", why)
    vehicle.guided = GuidedTarget(submode=GuidedSubmode.VELACCEL, updated_s=vehicle.time_s, timed_out=True)
    vehicle.takeoff_target_ned_m = None
    vehicle.wp_target_ned_m = None
    if vehicle.flying():
        vehicle.sim.brake(0)


def set_position_target_local(vehicle: Vehicle, frame: int, type_mask: int,
                              position_ned_m: tuple[float, float, float],
                              velocity_ned_mps: tuple[float, float, float],
                              accel_ned_mpss: tuple[float, float, float], yaw_rad: float,
                              yaw_rate_radps: float) -> None:
    """SET_POSITION_TARGET_LOCAL_NED, decoded as ArduCopter's handler decodes it."""
    if vehicle.mode != Mode.GUIDED:
        return
    if frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED, MAV_FRAME_BODY_NED,
                     MAV_FRAME_BODY_OFFSET_NED):
        stop(vehicle, f"unsupported frame {frame}")
        return
    ignored = ignored_fields(vehicle, type_mask)
    if ignored is None:
        return
    pos_ignore, vel_ignore, acc_ignore = ignored
    body = frame in (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED)
    yaw_now = vehicle.yaw_rad
    c, s = math.cos(yaw_now), math.sin(yaw_now)

    def rotate(v: np.ndarray) -> np.ndarray:
        return np.array([v[0] * c - v[1] * s, v[0] * s + v[1] * c, v[2]]) if body else v

    position = velocity = accel = None
    if not pos_ignore:
        p = usable_vector(vehicle, position_ned_m, ABSURD_POSITION_M, "position")
        if p is None:
            return
        p = rotate(p)
        if frame != MAV_FRAME_LOCAL_NED:
            p = p + vehicle.position_ned_m
        position = p
    moving = usable_motion(vehicle, velocity_ned_mps, accel_ned_mpss, vel_ignore, acc_ignore)
    if moving is None:
        return
    velocity, accel = (None if v is None else rotate(v) for v in moving)
    yaw_target = decode_yaw(vehicle, type_mask, yaw_rad, yaw_rate_radps, relative=body)
    if yaw_target is None:
        return
    dispatch(vehicle, type_mask, position, velocity, accel, *yaw_target)


def set_position_target_global(vehicle: Vehicle, frame: int, type_mask: int, lat_e7: int, lon_e7: int, alt_m: float,
                               velocity_ned_mps: tuple[float, float, float],
                               accel_ned_mpss: tuple[float, float, float], yaw_rad: float,
                               yaw_rate_radps: float) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT, decoded as ArduCopter's handler decodes it."""
    if vehicle.mode != Mode.GUIDED:
        return
    ignored = ignored_fields(vehicle, type_mask)
    if ignored is None:
        return
    pos_ignore, vel_ignore, acc_ignore = ignored
    position = velocity = accel = None
    if not pos_ignore:
        if not check_latlng(lat_e7, lon_e7):
            stop(vehicle, f"latitude/longitude {lat_e7}, {lon_e7} invalid")
            return
        if not math.isfinite(alt_m):
            stop(vehicle, f"altitude {alt_m} not usable")
            return
        position = vehicle.ned_from_global(lat_e7, lon_e7, alt_m, frame)
        if position is None:
            stop(vehicle, f"unsupported frame {frame}")
            return
        if not vel_ignore and frame in (MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            stop(vehicle, "position+velocity above terrain unsupported")
            return
    moving = usable_motion(vehicle, velocity_ned_mps, accel_ned_mpss, vel_ignore, acc_ignore)
    if moving is None:
        return
    velocity, accel = moving
    yaw_target = decode_yaw(vehicle, type_mask, yaw_rad, yaw_rate_radps, relative=False)
    if yaw_target is None:
        return
    dispatch(vehicle, type_mask, position, velocity, accel, *yaw_target)


def ignored_fields(vehicle: Vehicle, type_mask: int) -> tuple[bool, bool, bool] | None:
    """Whether the type_mask ignores the position, the velocity and the acceleration; None after a stop (a force
    target, which ArduCopter does not take)."""
    acc_ignore = bool(type_mask & MASK_ACC)
    if type_mask & MASK_FORCE and not acc_ignore:
        stop(vehicle, f"force targets unsupported (type_mask 0x{type_mask:04X})")
        return None
    return bool(type_mask & MASK_POS), bool(type_mask & MASK_VEL), acc_ignore


def usable_vector(vehicle: Vehicle, values: tuple[float, float, float], bound: float,
                  what: str) -> np.ndarray | None:
    """``values`` as a vector when finite and within ``bound`` per axis; else the target is refused (stop)."""
    v = np.array(values, dtype=float)
    if not np.all(np.isfinite(v)) or np.any(np.abs(v) > bound):
        stop(vehicle, f"{what} {values} not usable")
        return None
    return v


def usable_motion(vehicle: Vehicle, velocity_ned_mps: tuple[float, float, float],
                  accel_ned_mpss: tuple[float, float, float], vel_ignore: bool,
                  acc_ignore: bool) -> tuple[np.ndarray | None, np.ndarray | None] | None:
    """The velocity and acceleration targets the type_mask selects (None each when ignored), as ArduPilot's
    sane_vel_or_acc_vector checks them; None after a stop."""
    velocity = accel = None
    if not vel_ignore:
        velocity = usable_vector(vehicle, velocity_ned_mps, ABSURD_LIMIT, "velocity")
        if velocity is None:
            return None
    if not acc_ignore:
        accel = usable_vector(vehicle, accel_ned_mpss, ABSURD_LIMIT, "acceleration")
        if accel is None:
            return None
    return velocity, accel


def decode_yaw(vehicle: Vehicle, type_mask: int, yaw_rad: float, yaw_rate_radps: float,
               relative: bool) -> tuple[float | None, float | None] | None:
    """The yaw and yaw-rate targets the type_mask selects (None each when ignored); None after a stop."""
    target_yaw_rad = target_rate_radps = None
    if not type_mask & MASK_YAW:
        if not math.isfinite(yaw_rad):
            stop(vehicle, f"yaw {yaw_rad} not usable")
            return None
        target_yaw_rad = yaw_rad + (vehicle.yaw_rad if relative else 0.0)
    if not type_mask & MASK_YAW_RATE:
        if not math.isfinite(yaw_rate_radps) or abs(yaw_rate_radps) > ABSURD_LIMIT:
            stop(vehicle, f"yaw rate {yaw_rate_radps} not usable")
            return None
        target_rate_radps = yaw_rate_radps
    return target_yaw_rad, target_rate_radps


def dispatch(vehicle: Vehicle, type_mask: int, position: np.ndarray | None, velocity: np.ndarray | None,
             accel: np.ndarray | None, yaw_rad: float | None, yaw_rate_radps: float | None) -> None:
    if position is not None and velocity is not None:
        set_target(vehicle, GuidedSubmode.POSVELACCEL, position, velocity, accel, yaw_rad, yaw_rate_radps)
    elif position is None and velocity is not None:
        set_target(vehicle, GuidedSubmode.VELACCEL, None, velocity, accel, yaw_rad, yaw_rate_radps)
    elif position is None and velocity is None and accel is not None:
        set_target(vehicle, GuidedSubmode.ACCEL, None, None, accel, yaw_rad, yaw_rate_radps)
    elif position is not None and velocity is None and accel is None:
        set_target(vehicle, GuidedSubmode.POS, position, None, None, yaw_rad, yaw_rate_radps)
    else:
        stop(vehicle, f"unsupported type_mask 0x{type_mask:04X}")


def set_target(vehicle: Vehicle, submode: GuidedSubmode, position: np.ndarray | None = None,
               velocity: np.ndarray | None = None, accel: np.ndarray | None = None,
               yaw_rad: float | None = None, yaw_rate_radps: float | None = None) -> None:
    zero = np.zeros(3)
    if submode != vehicle.guided.submode:
        speeds.clear(vehicle)  # ModeGuided::*_control_start load the default speeds again
    vehicle.guided = GuidedTarget(
        submode=submode,
        position_ned_m=zero.copy() if position is None else position,
        velocity_ned_mps=zero.copy() if velocity is None else velocity,
        accel_ned_mpss=zero.copy() if accel is None else accel,
        yaw_rad=yaw_rad, yaw_rate_radps=yaw_rate_radps, updated_s=vehicle.time_s, integrated_s=vehicle.time_s)
    vehicle.takeoff_target_ned_m = None
    vehicle.wp_target_ned_m = position.copy() if submode == GuidedSubmode.POS and position is not None else None
    if submode == GuidedSubmode.POSVELACCEL or (submode == GuidedSubmode.POS and not uses_wpnav(vehicle)):
        vehicle.guided_pos_report_ned_m = vehicle.guided.position_ned_m.copy()
    apply(vehicle)


def uses_wpnav(vehicle: Vehicle) -> bool:
    """GUID_OPTIONS bit 6 (WPNavUsedForPosControl): ModeGuided::set_destination hands position targets to
    WPNav (submode WP) and returns before it stores guided_pos_target_cm. Flown here with the position
    controller as always (DISCREPANCIES.md); only the report differs."""
    return bool(int(vehicle.params.get("GUID_OPTIONS")) & GUID_OPTION_WPNAV_FOR_POSITION)


def apply(vehicle: Vehicle) -> None:
    """Hand the GUIDED target to the cascade, unless on the ground (ArduPilot ignores targets there)."""
    if not vehicle.flying() or vehicle.guided_paused:
        return
    g = vehicle.guided
    g.applied = True
    yaw_kw: dict[str, float] = {}
    if g.yaw_rate_radps is not None:
        yaw_kw["yaw_rate_radps"] = g.yaw_rate_radps
    elif g.yaw_rad is not None:
        yaw_kw["yaw_rad"] = g.yaw_rad
    if g.submode == GuidedSubmode.POS:
        vehicle.sim.set_target(0, position_ned_m=g.position_ned_m, **yaw_kw)
    elif g.submode == GuidedSubmode.POSVELACCEL:
        vehicle.sim.set_target(0, position_ned_m=g.position_ned_m, velocity_ned_mps=g.velocity_ned_mps,
                               accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)
    elif g.submode == GuidedSubmode.VELACCEL:
        vehicle.sim.set_target(0, velocity_ned_mps=g.velocity_ned_mps, accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)
    elif g.submode == GuidedSubmode.ACCEL:
        vehicle.sim.set_target(0, velocity_ned_mps=g.velocity_ned_mps, accel_ned_mpss=g.accel_ned_mpss, **yaw_kw)


def update(vehicle: Vehicle) -> None:
    if vehicle.guided_paused:
        return  # ModeGuided::run → pause_control_run: hold where it stopped
    g = vehicle.guided
    if not g.applied and not g.timed_out and g.submode != GuidedSubmode.TAKEOFF and vehicle.flying():
        apply(vehicle)  # a target that arrived during the take-off's first instants on the ground
    if g.submode == GuidedSubmode.TAKEOFF:
        target = vehicle.takeoff_target_ned_m
        if target is not None and abs(vehicle.position_ned_m[2] - target[2]) < TAKEOFF_DONE_TOLERANCE_M:
            log.info("takeoff complete at %.1f m above home", vehicle.altitude_above_home_m())
            vehicle.takeoff_target_ned_m = None
        return
    if g.timed_out or g.submode == GuidedSubmode.POS:
        if g.submode == GuidedSubmode.POS and g.yaw_rate_radps is not None and not g.timed_out \
                and vehicle.time_s - g.updated_s > vehicle.params.get("GUID_TIMEOUT"):
            g.timed_out = True
            g.yaw_rate_radps = None
            g.yaw_rad = vehicle.yaw_rad
            apply(vehicle)
        return
    if vehicle.time_s - g.updated_s <= vehicle.params.get("GUID_TIMEOUT"):
        integrate_accel(vehicle, g)
        return
    if not g.timed_out:
        g.timed_out = True
        log.info("GUIDED %s target not refreshed for GUID_TIMEOUT %.1f s: braking", g.submode.value,
                 vehicle.params.get("GUID_TIMEOUT"))
        g.velocity_ned_mps = np.zeros(3)
        g.accel_ned_mpss = np.zeros(3)
        if g.yaw_rate_radps is not None:
            g.yaw_rate_radps = None
        if not vehicle.flying():
            return
        if g.submode == GuidedSubmode.POSVELACCEL:
            vehicle.sim.set_target(0, position_ned_m=g.position_ned_m, yaw_rad=vehicle.yaw_rad)
        else:
            vehicle.sim.brake(0)


def integrate_accel(vehicle: Vehicle, g: GuidedTarget) -> None:
    """ArduPilot's input_accel / input_vel_accel move the velocity target along the acceleration;
    the cascade here takes the velocity target, so the integration happens at each vehicle tick."""
    dt = vehicle.time_s - g.integrated_s
    g.integrated_s = vehicle.time_s
    if g.submode not in (GuidedSubmode.ACCEL, GuidedSubmode.VELACCEL) or not np.any(g.accel_ned_mpss) \
            or dt <= 0 or not vehicle.flying():
        return
    v = g.velocity_ned_mps + g.accel_ned_mpss * dt
    speed_xy = float(np.hypot(v[0], v[1]))
    limit_xy = speeds.limit_mps(vehicle, "WPNAV_SPEED")
    if speed_xy > limit_xy:
        v[:2] *= limit_xy / speed_xy
    v[2] = min(max(v[2], -speeds.limit_mps(vehicle, "WPNAV_SPEED_UP")), speeds.limit_mps(vehicle, "WPNAV_SPEED_DN"))
    g.velocity_ned_mps = v
    apply(vehicle)
