"""The app's global -> local NED projection is PX4's (azimuthal equidistant on a 6371 km sphere)."""

import math

import pytest

from offboard_lander.vehicle.geo import EARTH_RADIUS_M, global_from_local, local_ned_m
from offboard_lander.vehicle.interface import GeoPosition
from sim_autopilot.geo import GeoPoint, ned_to_geo

HOME = GeoPosition(47.397742, 8.545594, 488.0)


def great_circle(a: GeoPosition, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Haversine distance (m) and initial bearing (rad) on PX4's sphere, written independently."""
    p1, p2 = math.radians(a.lat_deg), math.radians(lat_deg)
    dl = math.radians(lon_deg - a.lon_deg)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    distance = 2 * EARTH_RADIUS_M * math.asin(math.sqrt(h))
    bearing = math.atan2(
        math.sin(dl) * math.cos(p2), math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    )
    return distance, bearing


def test_the_origin_is_zero_and_down_is_height_below_the_origin():
    assert local_ned_m(HOME, HOME.lat_deg, HOME.lon_deg, 480.0) == pytest.approx((0.0, 0.0, 8.0), abs=1e-9)


@pytest.mark.parametrize("lat, lon", [(47.4, 8.55), (47.2, 8.9), (46.0, 7.0), (47.397742, 8.6)])
def test_distance_and_bearing_from_the_origin_are_kept(lat, lon):
    """What an azimuthal equidistant projection is: true distance and direction from its centre."""
    n, e, _ = local_ned_m(HOME, lat, lon, HOME.alt_amsl_m)
    distance, bearing = great_circle(HOME, lat, lon)
    assert math.hypot(n, e) == pytest.approx(distance, rel=1e-9)
    assert math.atan2(e, n) == pytest.approx(bearing, abs=1e-9)


@pytest.mark.parametrize("north, east", [(20.0, -10.0), (-150.0, 80.0), (0.0, 300.0)])
def test_positions_from_the_simulators_gps_come_back_where_they_were(north, east):
    """The simulator reports GPS by its flat-earth map: within 1 cm of PX4's out to 300 m."""
    g = ned_to_geo(GeoPoint(HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m), north, east, -5.0)
    n, e, d = local_ned_m(HOME, g.lat_deg, g.lon_deg, g.alt_amsl_m)
    assert (n, e, d) == pytest.approx((north, east, -5.0), abs=0.01)


@pytest.mark.parametrize(
    "north, east, down", [(3.0, -2.5, -1.5), (-150.0, 80.0, 0.0), (0, 0, 4.0), (2e4, 3e4, 0)]
)
def test_global_from_local_is_the_inverse_of_the_projection(north, east, down):
    p = global_from_local(HOME, north, east, down)
    back = local_ned_m(HOME, p.lat_deg, p.lon_deg, p.alt_amsl_m)
    assert back == pytest.approx((north, east, down), abs=1e-6)
    distance, bearing = great_circle(HOME, p.lat_deg, p.lon_deg)  # written independently of both
    assert distance == pytest.approx(math.hypot(north, east), rel=1e-9, abs=1e-9)
    if north or east:
        assert bearing == pytest.approx(math.atan2(east, north), abs=1e-9)
