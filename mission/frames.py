"""Where a mission's positions are measured from: the origin (the vehicle's home, anchor of the local NED frame)
and the reference of a global item's altitude (above home or above mean sea level).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from mission.values import check_alt, check_lat_lon


class AltFrame(StrEnum):
    """Reference of a global item's altitude."""

    RELATIVE = "relative"  #: metres above home (MAV_FRAME_GLOBAL_RELATIVE_ALT)
    AMSL = "amsl"  #: metres above mean sea level (MAV_FRAME_GLOBAL)


@dataclass(frozen=True)
class Origin:
    """The anchor of the local frame: the vehicle's home.

    :param lat_deg: latitude (deg, WGS-84), in [-90, 90]
    :param lon_deg: longitude (deg, WGS-84), in [-180, 180]
    :param alt_amsl_m: altitude above mean sea level (m)
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def __post_init__(self) -> None:
        check_lat_lon(self.lat_deg, self.lon_deg, "origin")
        check_alt(self.alt_amsl_m, "origin.alt_amsl_m")
