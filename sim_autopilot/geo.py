"""Local NED <-> WGS84 around a home point (flat earth; good to centimetres over kilometres)."""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True, slots=True)
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def ned_to_geo(home: GeoPoint, north_m: float, east_m: float, down_m: float) -> GeoPoint:
    lat = home.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return GeoPoint(lat, lon, home.alt_amsl_m - down_m)


def geo_to_ned(
    home: GeoPoint, lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> tuple[float, float, float]:
    north = math.radians(lat_deg - home.lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    return north, east, home.alt_amsl_m - alt_amsl_m
