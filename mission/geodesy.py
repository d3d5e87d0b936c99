"""WGS-84 <-> local NED about an origin, horizontally exact (pymap3d), vertically as ArduPilot does it.

Horizontal positions go through pymap3d's ellipsoidal tangent-plane conversion at the origin's height.
Heights are handled explicitly instead of through the tangent plane: a local "down" is minus the height
above the origin, without the few millimetres of earth curvature over a few hundred metres that a strict
tangent plane would add. ArduPilot's own `Location::get_distance_NED` treats altitude the same way, so a
local setpoint and the mission altitude it came from agree exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d

#: WGS-84 semi-major axis (m) and first eccentricity squared, for the tests and for sanity bounds.
WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


def geodetic_to_ne_m(lat_deg: float, lon_deg: float, origin_lat_deg: float, origin_lon_deg: float,
                     origin_alt_m: float = 0.0) -> tuple[float, float]:
    """North and east (m) of a WGS-84 point from the origin, on the origin's tangent plane.

    :param lat_deg: latitude of the point (deg)
    :param lon_deg: longitude of the point (deg)
    :param origin_lat_deg: latitude of the origin (deg)
    :param origin_lon_deg: longitude of the origin (deg)
    :param origin_alt_m: ellipsoidal height of the origin (m); the point is taken at the same height
    """
    n, e, _ = pymap3d.geodetic2ned(lat_deg, lon_deg, origin_alt_m, origin_lat_deg, origin_lon_deg, origin_alt_m)
    return float(n), float(e)


def ne_to_geodetic_deg(north_m: float, east_m: float, origin_lat_deg: float, origin_lon_deg: float,
                       origin_alt_m: float = 0.0) -> tuple[float, float]:
    """Inverse of :func:`geodetic_to_ne_m`: latitude and longitude (deg) of a point north/east of the origin.

    :param north_m: metres north of the origin
    :param east_m: metres east of the origin
    :param origin_lat_deg: latitude of the origin (deg)
    :param origin_lon_deg: longitude of the origin (deg)
    :param origin_alt_m: ellipsoidal height of the origin (m)
    """
    # The point on the tangent plane lies slightly above the ellipsoid surface at that distance; find the
    # down offset that puts it back at the origin's height so the inverse is exact to well below 1 mm.
    down_m = (north_m * north_m + east_m * east_m) / (2.0 * WGS84_A_M)
    lat, lon, _ = pymap3d.ned2geodetic(north_m, east_m, down_m, origin_lat_deg, origin_lon_deg, origin_alt_m)
    return float(lat), float(lon)


def meridian_radius_m(lat_rad: float) -> float:
    """Radius of curvature of the WGS-84 meridian at a latitude (m): metres per radian of latitude."""
    s = math.sin(lat_rad)
    return WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s * s) ** 1.5


def prime_vertical_radius_m(lat_rad: float) -> float:
    """Radius of curvature of the WGS-84 prime vertical (m); times cos(lat) gives metres per radian of longitude."""
    s = math.sin(lat_rad)
    return WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)


def ne_array_m(lat_deg: np.ndarray, lon_deg: np.ndarray, origin_lat_deg: float, origin_lon_deg: float,
               origin_alt_m: float = 0.0) -> np.ndarray:
    """Vectorised :func:`geodetic_to_ne_m`: an (N, 2) array of north, east (m)."""
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    n, e, _ = pymap3d.geodetic2ned(lat, lon, np.full_like(lat, origin_alt_m), origin_lat_deg, origin_lon_deg,
                                   origin_alt_m)
    return np.stack([np.asarray(n, dtype=float), np.asarray(e, dtype=float)], axis=-1)
