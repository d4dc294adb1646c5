"""The UGV's PX4-rover behaviour in lockstep: arming, offboard position setpoints, goto, failsafe."""

import math

import pytest
from sim_helpers import run_until, world

from sim_autopilot.modes import CommandResult, FlightMode
from sim_autopilot.setpoints import OffboardSetpoint, SetpointFrame


def driven():
    w = world(ugv={"motion": None, "start": {"north_m": 0.0}, "gps": {"sigma_m": 0.0, "vel_sigma_m_s": 0.0}})
    w.run_for(4.0)
    assert w.ugv.arm() is CommandResult.ACCEPTED
    return w


def test_offboard_position_setpoint_drives_there_and_stops():
    w = driven()
    sp = OffboardSetpoint(SetpointFrame.LOCAL_NED, pos_m=(6.0, 4.0, 0.0))
    w.ugv.offboard_setpoint(sp)
    assert w.ugv.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
    for _ in range(300):
        w.ugv.offboard_setpoint(sp)
        w.run_for(0.1)
    b = w.ugv_body
    assert math.hypot(b.north_m - 6.0, b.east_m - 4.0) < 0.35
    assert b.speed_m_s == pytest.approx(0.0, abs=0.01)


def test_goto_in_hold_and_offboard_loss_stops_the_rover():
    w = driven()
    assert w.ugv.goto((-5.0, 0.0, 0.0)) is CommandResult.ACCEPTED
    run_until(w, lambda: math.hypot(w.ugv_body.north_m + 5.0, w.ugv_body.east_m) < 0.35, 40, "goto reached")
    vel = OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=(0.5, 0.0, 0.0))
    w.ugv.offboard_setpoint(vel)
    w.ugv.set_mode(FlightMode.OFFBOARD)
    for _ in range(50):
        w.ugv.offboard_setpoint(vel)
        w.run_for(0.1)
    assert w.ugv_body.speed_m_s == pytest.approx(0.5, abs=0.02)
    run_until(w, lambda: w.ugv.failsafe, 2.0, "offboard loss")
    w.run_for(1.5)
    assert w.ugv_body.speed_m_s == pytest.approx(0.0, abs=0.01)


def test_rover_refuses_flight_commands_and_offboard_without_a_stream():
    w = driven()
    assert w.ugv.takeoff() is CommandResult.UNSUPPORTED
    assert w.ugv.land() is CommandResult.UNSUPPORTED
    assert w.ugv.set_mode(FlightMode.OFFBOARD) is CommandResult.TEMPORARILY_REJECTED
    assert w.ugv.set_mode(FlightMode.MISSION) is CommandResult.TEMPORARILY_REJECTED  # no script loaded
