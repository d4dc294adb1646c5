"""The PX4 parameters `fly`'s preflight checks, as the simulator emulates them (their defaults and
their effect): the offboard-loss action, the ground-station and RC link losses, the land detector's
speed limits. PX4's logic is in src/modules/commander/failsafe/failsafe.cpp and
src/modules/land_detector/MulticopterLandDetector.cpp."""

from __future__ import annotations

import math

import pytest
from sim_helpers import airborne, height_m, run_until, stream, texts, world

from sim_autopilot.mavlink.telemetry import TelemetryEncoder
from sim_autopilot.modes import CommandResult, FlightMode

DECK_2_M_S = {"start": {"at_s": 0.0}, "segments": [{"type": "constant", "speed_m_s": 2.0, "duration_s": 600}]}


def _offboard(w, seconds: float = 2.0, vel=(0.0, 0.0, 0.0)):
    stream(w, 1.0, vel)
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
    stream(w, seconds, vel)


@pytest.mark.parametrize(
    ("value", "mode"),
    [
        (0, FlightMode.POSCTL),
        (1, FlightMode.ALTCTL),
        (3, FlightMode.RTL),
        (4, FlightMode.LAND),
        (5, FlightMode.HOLD),
    ],
)
def test_offboard_loss_flies_the_action_com_obl_rc_act_names(value, mode):
    w = airborne(world(uav={"params": {"COM_OBL_RC_ACT": value}}), 5.0)
    _offboard(w)
    run_until(w, lambda: w.uav.failsafe is not None, 2.0, "the offboard-loss failsafe")
    assert w.uav.nav_mode is mode and w.uav.mode is FlightMode.OFFBOARD
    assert "Failsafe activated" in texts(w)
    w.run_for(3.0)
    if mode is FlightMode.HOLD:
        assert height_m(w) == pytest.approx(5.0, abs=0.4)  # it stays where it was
    elif mode is FlightMode.RTL:
        assert height_m(w) > 6.0  # climbing to RTL_RETURN_ALT
    else:
        assert height_m(w) < 4.0  # descending


def test_the_offboard_loss_hold_ends_once_setpoints_arrive_again_but_a_link_loss_action_sticks():
    """PX4's offboard loss is a mode fallback that clears with its condition (Failsafe::checkModeFallback):
    setpoints again, OFFBOARD again, as measured on PX4 SITL (scripts/px4_offboard_resume.py); a
    ground-station link loss's action stays till a mode change or the disarm."""
    w = airborne(world(uav={"params": {"COM_OBL_RC_ACT": 5}}), 5.0)
    _offboard(w)
    run_until(w, lambda: w.uav.failsafe is not None, 2.0, "the offboard-loss failsafe")
    w.run_for(1.0)
    assert w.uav.nav_mode is FlightMode.HOLD
    stream(w, 0.2, (0.0, 0.0, 0.0))
    assert w.uav.failsafe is None and w.uav.nav_mode is FlightMode.OFFBOARD
    sticky = airborne(world(uav={"params": {"NAV_DLL_ACT": 1, "COM_DL_LOSS_T": 2}}), 5.0)
    sticky.uav.gcs_heartbeat()
    _offboard(sticky, 3.0)  # the setpoints on, the ground station silent
    assert sticky.uav.nav_mode is FlightMode.HOLD
    sticky.uav.gcs_heartbeat()  # the ground station back: its condition clears, its Hold stays
    stream(sticky, 0.5, (0.0, 0.0, 0.0))
    assert sticky.uav.nav_mode is FlightMode.HOLD  # till a mode change


def test_offboard_loss_with_disarm_stops_the_motors_in_the_air():
    w = airborne(world(uav={"params": {"COM_OBL_RC_ACT": 7}}), 5.0)
    _offboard(w)
    run_until(w, lambda: not w.uav.armed, 2.0, "the disarm")
    w.run_for(0.8)
    assert w.uav_body.truth.vel_ned_m_s[2] > 3.0  # falling


def test_ground_station_link_loss_acts_only_when_nav_dll_act_says_so():
    quiet = airborne(world(), 5.0)
    quiet.uav.gcs_heartbeat()
    quiet.run_for(12.0)  # COM_DL_LOSS_T = 10 s; NAV_DLL_ACT = 0: nothing
    assert quiet.uav.failsafe is None and quiet.uav.nav_mode is FlightMode.HOLD

    w = airborne(world(uav={"params": {"NAV_DLL_ACT": 2}}), 5.0)
    w.run_for(12.0)
    assert w.uav.failsafe is None  # never a ground station: never lost
    w.uav.gcs_heartbeat()
    w.run_for(9.0)
    assert w.uav.failsafe is None
    t = run_until(w, lambda: w.uav.failsafe is not None, 2.0, "the data-link-loss failsafe")
    assert w.uav.nav_mode is FlightMode.RTL
    assert t > 10.0


def test_ground_station_link_loss_does_not_interrupt_a_landing():
    w = airborne(world(uav={"params": {"NAV_DLL_ACT": 2}}), 10.0)
    w.uav.gcs_heartbeat()
    w.uav.land()
    w.run_for(11.0)
    assert w.uav.failsafe is None and w.uav.nav_mode is FlightMode.LAND


def test_the_most_severe_failsafe_flies():
    w = airborne(world(uav={"params": {"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5}}), 5.0)
    w.uav.gcs_heartbeat()  # the link and the setpoints go silent together
    _offboard(w, 0.5)
    run_until(w, lambda: w.uav.failsafe is not None, 2.0, "the offboard-loss failsafe")
    assert w.uav.nav_mode is FlightMode.POSCTL
    run_until(w, lambda: w.uav.nav_mode is FlightMode.LAND, 6.0, "the link-loss failsafe's Land")


def _joystick(w, seconds: float, vel=None):
    for _ in range(round(seconds / 0.05)):
        w.uav.manual_control()
        if vel is not None:
            stream(w, 0.05, vel)
        else:
            w.run_for(0.05)


def test_rc_loss_in_offboard_returns_unless_com_rcl_except_excepts_offboard():
    for mask, expected in ((0, FlightMode.RTL), (4, FlightMode.OFFBOARD)):
        w = world(uav={"params": {"COM_RCL_EXCEPT": mask}})
        w.run_for(4.0)
        _joystick(w, 0.5)
        assert w.uav.arm() is CommandResult.ACCEPTED  # with a joystick present
        w.uav.takeoff()
        _joystick(w, 12.0)
        _joystick(w, 1.0, vel=(0.0, 0.0, 0.0))  # the joystick stays through the OFFBOARD entry
        assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
        _joystick(w, 1.0, vel=(0.0, 0.0, 0.0))
        assert w.uav.nav_mode is FlightMode.OFFBOARD and w.uav.failsafe is None
        stream(w, 1.0)  # the joystick stops: COM_RC_LOSS_T = 0.5 s; NAV_RCL_ACT = 2 (Return)
        assert w.uav.nav_mode is expected, mask


def test_rc_that_appears_after_arming_is_watched_from_then_on():
    w = airborne(world(), 5.0)  # armed with no joystick
    _joystick(w, 1.0)  # one appears (PX4 clears its "lost at arming" when manual control is back)
    w.run_for(1.0)  # and goes: RC loss in Hold, NAV_RCL_ACT = 2
    assert w.uav.nav_mode is FlightMode.RTL


def test_no_rc_at_arming_means_no_rc_loss_failsafe():
    w = airborne(world(), 5.0)  # no joystick ever: PX4 treats manual control as optional
    _offboard(w, 3.0)
    assert w.uav.failsafe is None and w.uav.nav_mode is FlightMode.OFFBOARD


def test_a_joystick_is_ignored_when_com_rc_in_mode_takes_none():
    w = world(uav={"params": {"COM_RC_IN_MODE": 4}})
    w.run_for(4.0)
    _joystick(w, 0.5)
    w.uav.arm()
    w.uav.takeoff()
    w.run_for(12.0)  # the joystick is gone: with manual control disabled, nothing happens
    assert w.uav.failsafe is None and w.uav.nav_mode is FlightMode.HOLD


def test_the_land_detector_needs_a_commanded_descent_in_offboard():
    """PX4 counts ground contact in velocity control only while told to descend at least
    1.1 x LNDMC_Z_VEL_MAX (0.275 m/s by default)."""
    for vz, lands in ((0.2, False), (0.4, True)):
        w = airborne(world(), 2.0)
        _offboard(w, 1.0, (0.0, 0.0, 0.6))
        for _ in range(100):
            if w.uav_body.truth.grounded:
                break
            stream(w, 0.1, (0.0, 0.0, 0.6))
        stream(w, 6.0, (0.0, 0.0, vz))
        assert w.uav.failsafe is None and w.uav_body.truth.grounded
        assert w.uav.landed is lands, vz


def test_the_land_detector_never_fires_on_a_deck_faster_than_lndmc_xy_vel_max():
    """On the deck, the EKF's velocity is the deck's: above LNDMC_XY_VEL_MAX PX4 is never sure."""
    results = {}
    for limit in (1.5, 3.0):
        w = world(
            uav={"start": {"on_ugv": True}, "params": {"LNDMC_XY_VEL_MAX": limit}},
            ugv={"start": {"north_m": 0.0}, "shape": {"max_speed_m_s": 3.0}, "motion": DECK_2_M_S},
        )
        w.run_for(4.0)
        assert w.uav.arm() is CommandResult.ACCEPTED
        w.uav.takeoff()  # PX4 declares the takeoff while still pressing on the deck ...
        run_until(w, lambda: not w.uav.landed, 5.0, "takeoff detected")  # noqa: B023
        w.uav.land()  # ... and lands at once: ground contact, on a deck at 2 m/s
        w.run_for(8.0)
        assert w.uav_body.truth.grounded
        assert math.hypot(*w.uav.est.vel_ned_m_s[:2]) > 1.8  # riding the deck
        results[limit] = w.uav.landed
    assert results == {1.5: False, 3.0: True}


@pytest.mark.parametrize(
    ("value", "then"),
    [(3, FlightMode.RTL), (1, FlightMode.RTL), (2, FlightMode.LAND), (0, None)],
)
def test_a_critical_battery_holds_com_fail_act_t_then_flies_what_com_low_bat_act_names(value, then):
    """As PX4 SITL (main of 2025-02) did with its battery drained in OFFBOARD: "Critical battery",
    "Failsafe activated: entering Hold for 5 seconds", Hold, then Return (COM_LOW_BAT_ACT 3, its
    default); 0 only warns."""
    w = airborne(world(uav={"params": {"COM_LOW_BAT_ACT": value}}), 5.0)
    _offboard(w)
    texts(w)
    w.uav.battery_critical()
    stream(w, 0.2)
    said = texts(w)
    assert "Critical battery" in said
    if then is None:
        stream(w, 6.0)
        assert w.uav.nav_mode is FlightMode.OFFBOARD and not any("Failsafe" in t for t in said + texts(w))
        return
    assert w.uav.nav_mode is FlightMode.HOLD and "Failsafe activated: entering Hold for 5 seconds" in said
    stream(w, 4.5)
    assert w.uav.nav_mode is FlightMode.HOLD and height_m(w) == pytest.approx(5.0, abs=0.4)
    stream(w, 0.6)
    assert w.uav.nav_mode is then and "Failsafe activated" in texts(w)


def test_a_critical_battery_without_a_delay_acts_at_once_and_is_reported_at_the_critical_level():
    w = airborne(world(uav={"params": {"COM_FAIL_ACT_T": 0.0}}), 5.0)
    enc = TelemetryEncoder(w.uav, 1, 2, w.home, w.uav.origin_ned_m, 0.0)
    assert enc.battery_remaining(w.time_s) > 90
    w.uav.battery_critical()
    w.run_for(0.1)
    assert w.uav.nav_mode is FlightMode.RTL
    assert enc.battery_remaining(w.time_s) == 7  # BAT_CRIT_THR 0.07


def test_a_mode_change_during_the_battery_hold_takes_over_for_good_and_a_landing_is_not_turned_away():
    w = airborne(world(), 5.0)
    _offboard(w)
    w.uav.battery_critical()
    stream(w, 1.0)
    assert w.uav.nav_mode is FlightMode.HOLD  # the failsafe's delay
    assert w.uav.set_mode(FlightMode.HOLD) is CommandResult.ACCEPTED  # a ground station's own Hold
    w.run_for(6.0)
    assert w.uav.nav_mode is FlightMode.HOLD and w.uav.failsafe is None  # no Return after the delay
    landing = airborne(world(), 5.0)
    assert landing.uav.land() is CommandResult.ACCEPTED
    landing.uav.battery_critical()
    landing.run_for(6.0)
    assert (
        landing.uav.nav_mode is FlightMode.LAND and landing.uav.failsafe is None
    )  # a Return never replaces it
