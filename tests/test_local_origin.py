"""The UGV's GPS position goes into the UAV's local frame from that frame's origin, not from home,
which PX4 moves to wherever the UAV arms (a second flight from where the first one landed); the
altitudes of takeoff and goto are above home, as PX4's takeoff altitude is."""

from __future__ import annotations

import math

import pytest
from sim_helpers import world

from offboard_lander.actions.flight import height_above_home_m
from offboard_lander.actions.land_on_ugv import ugv_report
from offboard_lander.mission.manager import MissionManager
from offboard_lander.mission.schema import Goto
from offboard_lander.vehicle.geo import local_ned_m
from offboard_lander.vehicle.inprocess import InProcessVehicle
from offboard_lander.vehicle.interface import GeoPosition, VehicleState


def test_a_uav_armed_away_from_its_origin_still_places_the_ugv_where_it_is():
    w = world()
    w.run_for(w.uav.ready_after_s + 0.1)
    w.uav_body.truth.pos_ned_m[:2] = (8.0, 3.0)  # it landed here after an earlier flight
    w.run_for(0.1)
    assert w.uav.arm().name == "ACCEPTED"
    uav, ugv = InProcessVehicle(w, "uav").state(), InProcessVehicle(w, "ugv").state()
    home_n, home_e, _ = local_ned_m(uav.origin, uav.home.lat_deg, uav.home.lon_deg, uav.home.alt_amsl_m)
    assert math.hypot(home_n - 8.0, home_e - 3.0) < 0.05  # home moved on arming; the origin did not

    deck_n, deck_e, _ = ugv_report(uav, ugv, 0.39).deck_ned_m
    origin = w.uav.origin_ned_m
    true_n, true_e = w.ugv_body.north_m - origin[0], w.ugv_body.east_m - origin[1]
    assert math.hypot(deck_n - true_n, deck_e - true_e) < 2.5  # the UGV's GPS error, no more


def _armed_above_origin(height_m: float, down_m: float) -> VehicleState:
    """A UAV whose home is ``height_m`` above its local frame's origin (it armed on the UGV's deck)."""
    origin = GeoPosition(47.397742, 8.545594, 488.0)
    home = GeoPosition(47.397800, 8.545700, 488.0 + height_m)
    return VehicleState(
        t_s=0.0, pos_ned_m=(6.4, 8.0, down_m), vel_ned_m_s=(0.0, 0.0, 0.0), roll_rad=0.0, pitch_rad=0.0,
        yaw_rad=0.0, position=home, home=home, origin=origin, armed=True, in_air=True,
        landed_state="IN_AIR", flight_mode="HOLD",
    )  # fmt: skip


class _Still:
    name = "uav"

    def __init__(self, st: VehicleState):
        self.st = st

    def state(self) -> VehicleState:
        return self.st


def test_goto_and_takeoff_altitudes_are_above_home_as_px4_takeoff_is():
    st = _armed_above_origin(0.4, -7.4)
    assert height_above_home_m(st) == pytest.approx(7.0, abs=1e-6)
    local = Goto(action="goto", north_m=-10.0, east_m=20.0, altitude_m=7.0, expected_s=25)
    assert MissionManager._goto_target(_Still(st), local) == pytest.approx((-10.0, 20.0, -7.4), abs=1e-6)
    there = Goto(action="goto", lat_deg=47.3978, lon_deg=8.5457, altitude_m=5.0, expected_s=25)
    n, e, d = MissionManager._goto_target(_Still(st), there)
    assert (n, e) == pytest.approx(local_ned_m(st.origin, 47.3978, 8.5457, 488.0)[:2], abs=1e-6)
    assert d == pytest.approx(-5.4, abs=1e-6)
