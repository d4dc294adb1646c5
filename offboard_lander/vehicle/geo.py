"""A global position (WGS84 latitude, longitude, altitude) in a vehicle's local NED frame.

PX4 defines its local frame by an azimuthal equidistant projection about the local origin on a
sphere of 6371 km (its lib/geo MapProjection), not on the WGS84 ellipsoid. Projecting the same way
puts a GPS position (the UGV's) where the UAV's own local position would put it.
"""

from __future__ import annotations

import math

from .interface import GeoPosition

EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


def local_ned_m(
    origin: GeoPosition, lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> tuple[float, float, float]:
    """(north, east, down) in metres of a global position, about ``origin`` (the local frame's)."""
    lat0, lat = math.radians(origin.lat_deg), math.radians(lat_deg)
    d_lon = math.radians(lon_deg - origin.lon_deg)
    sin0, cos0, sin1, cos1 = math.sin(lat0), math.cos(lat0), math.sin(lat), math.cos(lat)
    cos_d_lon = math.cos(d_lon)
    c = math.acos(max(-1.0, min(1.0, sin0 * sin1 + cos0 * cos1 * cos_d_lon)))  # the central angle
    k = 1.0 if c < 1e-12 else c / math.sin(c)
    north = k * (cos0 * sin1 - sin0 * cos1 * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos1 * math.sin(d_lon) * EARTH_RADIUS_M
    return north, east, origin.alt_amsl_m - alt_amsl_m


def home_down_m(origin: GeoPosition, home: GeoPosition) -> float:
    """Home's down coordinate in the local frame: the level that altitudes above home start from
    (not 0 when the vehicle armed higher or lower than where its local frame began)."""
    return local_ned_m(origin, home.lat_deg, home.lon_deg, home.alt_amsl_m)[2]


def global_from_local(origin: GeoPosition, north_m: float, east_m: float, down_m: float) -> GeoPosition:
    """The global position of a point in the local frame about ``origin``: the inverse of
    ``local_ned_m`` (PX4's MapProjection::reproject, src/lib/geo/geo.cpp)."""
    lat0, lon0 = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c < 1e-15:
        lat, lon = lat0, lon0
    else:
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return GeoPosition(math.degrees(lat), math.degrees(lon), origin.alt_amsl_m - down_m)
