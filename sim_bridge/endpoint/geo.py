"""Latitude/longitude <-> local NED about the EKF origin, the way ArduPilot's Location class does it.

ArduPilot converts with a flat-earth approximation (AP_Common/Location.cpp: LATLON_TO_M and a longitude
scale of cos(latitude)); the endpoint uses the same one so that positions it reports and targets it is sent
round-trip exactly as they would on a real Copter. Integers are degrees * 1e7, as on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# metres per 1e-7 degree of latitude (ArduPilot's LATLON_TO_M, from its earth radius 6378100 m)
LATLON_TO_M = 6378100.0 * math.pi / 180.0 * 1e-7


def longitude_scale(lat_e7: int | float) -> float:
    """cos(latitude), floored at 0.01 as ArduPilot floors it near the poles."""
    return max(math.cos(math.radians(float(lat_e7) * 1e-7)), 0.01)


def check_latlng(lat_e7: int | float, lon_e7: int | float) -> bool:
    """ArduPilot's check_latlng: |lat| <= 90 deg and |lon| <= 180 deg."""
    return abs(float(lat_e7)) <= 90e7 and abs(float(lon_e7)) <= 180e7


@dataclass(frozen=True)
class GeoOrigin:
    """A geodetic reference point (the EKF origin or home).

    :param lat_e7: latitude, degrees * 1e7
    :param lon_e7: longitude, degrees * 1e7
    :param alt_amsl_m: altitude above mean sea level, m
    """

    lat_e7: int
    lon_e7: int
    alt_amsl_m: float

    @classmethod
    def from_degrees(cls, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> GeoOrigin:
        """:param lat_deg: latitude in degrees; :param lon_deg: longitude in degrees."""
        return cls(int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(alt_amsl_m))

    def ne_from_latlon(self, lat_e7: int | float, lon_e7: int | float) -> tuple[float, float]:
        """North/east metres of a lat/lon from this origin."""
        north_m = (float(lat_e7) - self.lat_e7) * LATLON_TO_M
        east_m = (float(lon_e7) - self.lon_e7) * LATLON_TO_M * longitude_scale(self.lat_e7)
        return north_m, east_m

    def latlon_from_ne(self, north_m: float, east_m: float) -> tuple[int, int]:
        """Lat/lon (degrees * 1e7, rounded) of a north/east offset from this origin."""
        lat = self.lat_e7 + north_m / LATLON_TO_M
        lon = self.lon_e7 + east_m / (LATLON_TO_M * longitude_scale(self.lat_e7))
        return int(round(lat)), int(round(lon))
