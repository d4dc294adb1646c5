"""The UGV's GPS position goes into the UAV's local frame from that frame's origin, not from home,
which PX4 moves to wherever the UAV arms (a second flight from where the first one landed)."""

from __future__ import annotations

import math

from sim_helpers import world

from offboard_lander.actions.land_on_ugv import ugv_report
from offboard_lander.vehicle.geo import local_ned_m
from sim_autopilot.lockstep.vehicle import InProcessVehicle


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
