"""PX4's behaviour, in lockstep: the sequences and delays measured on real PX4 SITL
(tests/data/px4_sih/facts.md)."""

from __future__ import annotations

import math

import pytest
from sim_helpers import airborne, height_m, run_until, speed_down_m_s, stream, texts, world

from sim_autopilot.modes import CommandResult, FlightMode, LandedState
from sim_autopilot.setpoints import OffboardSetpoint, SetpointFrame

DENIED = "Arming denied: Resolve system health failures first"


def test_arming_is_refused_until_the_preflight_checks_pass():
    w = world()
    w.run_for(1.4)  # px4_sih/facts.md 3: an ARM 1.4 s after boot is refused
    assert w.uav.arm() is CommandResult.TEMPORARILY_REJECTED
    assert DENIED in texts(w)
    assert not w.uav.armed
    w.run_for(3.0)  # armable ~3.6-3.8 s after boot
    assert w.uav.arm() is CommandResult.ACCEPTED
    assert "Armed by external command" in texts(w)


def test_an_unhealthy_vehicle_never_arms():
    w = world(uav={"healthy": False})
    w.run_for(20.0)
    assert w.uav.arm() is CommandResult.TEMPORARILY_REJECTED
    assert DENIED in texts(w)
    assert not w.uav.armed and not w.uav.preflight_ok()


def test_takeoff_sequence_modes_texts_and_landed_states():
    w = world()
    w.run_for(4.0)
    w.uav.params.set("MIS_TAKEOFF_ALT", 7.0)
    w.uav.arm()
    w.run_for(1.5)  # MAVSDK's takeoff() comes about this long after arm()
    texts(w)
    assert w.uav.takeoff() is CommandResult.ACCEPTED
    t0 = w.time_s
    assert w.uav.nav_mode is FlightMode.TAKEOFF
    assert texts(w) == ["Using default takeoff altitude: 7.0 m"]
    t_detect = run_until(w, lambda: not w.uav.landed, 3.0, "Takeoff detected") - t0
    assert 0.55 <= t_detect <= 0.95  # real PX4: +0.6 to +0.9 s
    assert "Takeoff detected" in texts(w)
    assert w.uav.landed_state is LandedState.TAKING_OFF
    climbed_s = {}  # the truth's 10 % and 80 % of the climb
    while w.uav.nav_mode is not FlightMode.HOLD and w.time_s < t0 + 20:
        w.run_for(0.02)
        for frac in (0.1, 0.8):
            if frac not in climbed_s and height_m(w) > frac * 7.0:
                climbed_s[frac] = w.time_s - t0
    t_hold = w.time_s - t0
    # PX4 SITL: Hold 0.8 m (NAV_MC_ALT_RAD) short of 7 m, +8.13 s (facts.md) and +8.9 s after the
    # takeoff (scripts/px4_takeoff_timing.py: alone, the takeoff 1.5 s after the arm, Hold as the 1 Hz
    # heartbeat shows it), +9.8 to +10.8 s in fly's takeoffs (scripts/compare_px4_sitl.py); its truth
    # from 10 % to 80 % of 7 m in 4.1-4.2 s
    assert 8.0 <= t_hold <= 10.8
    assert 7.0 - height_m(w) == pytest.approx(0.8, abs=0.15)
    assert 3.6 <= climbed_s[0.8] - climbed_s[0.1] <= 4.8
    assert w.uav.landed_state is LandedState.TAKING_OFF
    t_in_air = run_until(w, lambda: w.uav.landed_state is LandedState.IN_AIR, 3.0, "IN_AIR") - t0
    assert 0.5 <= t_in_air - t_hold <= 1.5  # IN_AIR comes about 1 s after Hold
    # PX4 presses on the ground first: its truth lifts off +2.8 to +3.2 s after the takeoff (facts.md,
    # scripts/px4_takeoff_timing.py)
    assert 1.5 < w.recorder.liftoffs_s[0] - t0 < 3.8
    w.run_for(8.0)
    assert abs(height_m(w) - 7.0) < 0.4


def test_land_detection_and_auto_disarm_delays():
    w = airborne(world(uav={"airframe": "sih-quadx"}), 7.0)  # as measured: SIH, its range finder
    texts(w)
    assert w.uav.land() is CommandResult.ACCEPTED
    assert texts(w) == ["Landing at current position"]
    w.run_for(1.0)
    assert w.uav.landed_state is LandedState.LANDING
    t_landed = run_until(w, lambda: w.uav.landed, 40, "landed")
    touchdown = w.recorder.touchdowns[-1].time_s
    # PX4 SITL: 3.5 s after the true touchdown (scripts/px4_offboard_touchdown.py --auto-land), 3.7-4.6 s
    # in the recorded flights (tests/data/px4_sih: the thrust to zero)
    assert 3.2 <= t_landed - touchdown <= 4.9
    assert "Landing detected" in texts(w)
    assert w.uav.landed_state is LandedState.ON_GROUND
    t_disarm = run_until(w, lambda: not w.uav.armed, 5, "disarm")
    assert t_disarm - t_landed == pytest.approx(2.0, abs=0.02)  # COM_DISARM_LAND exactly
    assert "Disarmed by landing" in texts(w)
    assert w.uav.mode is FlightMode.HOLD  # AUTO.LOITER after the disarm


def _onto_the_ground(on_tick) -> None:
    """An OFFBOARD descent at 0.6 m/s onto the ground (SIH); on_tick(world, time since the touchdown)
    each 0.05 s after it, till it returns True."""
    w = airborne(world(uav={"airframe": "sih-quadx"}), 2.0)
    stream(w, 1.0, (0.0, 0.0, 0.6))
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
    for _ in range(300):
        stream(w, 0.05, (0.0, 0.0, 0.6))
        if w.recorder.touchdowns and on_tick(w, w.time_s - w.recorder.touchdowns[-1].time_s):
            return
    raise AssertionError("not landed")


def test_an_offboard_descent_onto_the_ground_goes_through_px4s_three_stages_and_thrust_cuts():
    """PX4 SITL under an OFFBOARD descent at 0.6 m/s (scripts/px4_offboard_touchdown.py): the thrust
    cut to MPC_THR_MIN (ground contact) 0.64 s after the true touchdown, to zero (landed) at 1.31 s;
    a disarm refused before maybe landed (Commander.cpp), accepted from it."""
    seen: dict[str, float] = {}

    def watch(w, t) -> bool:
        d, cmd = w.uav.detector, w.uav.attitude_cmd
        if d.ground_contact and not d.landed:
            seen.setdefault("contact", t)
            assert cmd.thrust_norm == pytest.approx(w.uav.params["MPC_THR_MIN"], abs=1e-6)  # cut, level
            assert cmd.attitude_flat[8] > math.cos(math.radians(2.0))  # by its estimate
        if d.ground_contact and not d.maybe_landed and "refused" not in seen:
            assert w.uav.disarm() is CommandResult.DENIED and "Disarming denied: not landed" in texts(w)
            seen["refused"] = t
        if d.landed:
            seen["landed"] = t
            assert cmd.thrust_norm == 0.0
        return d.landed

    _onto_the_ground(watch)
    assert seen["contact"] == pytest.approx(0.64, abs=0.25) and "refused" in seen
    assert seen["landed"] == pytest.approx(1.31, abs=0.3)

    def disarm_when_maybe_landed(w, t) -> bool:
        d = w.uav.detector
        if d.maybe_landed and not d.landed:
            assert w.uav.disarm() is CommandResult.ACCEPTED and not w.uav.armed
            return True
        assert not d.landed  # never past maybe landed unseen
        return False

    _onto_the_ground(disarm_when_maybe_landed)


@pytest.mark.parametrize("airframe", ["sih-quadx", "x500"])
def test_land_descends_at_px4_speeds(airframe):
    """FlightTaskAuto::_prepareLandSetpoints: MPC_LAND_SPEED below MPC_LAND_ALT2, faster above; the
    crawl below MPC_LAND_ALT3 only with a distance sensor (SIH has one, Gazebo's x500 none)."""
    w = airborne(world(uav={"airframe": airframe}), 7.0)
    w.uav.land()
    speeds = {}
    while not w.recorder.touchdowns or w.recorder.touchdowns[-1].time_s < w.time_s - 1:
        w.run_for(0.05)
        speeds.setdefault(round(height_m(w) * 2) / 2, []).append(speed_down_m_s(w))
        if w.time_s > 60:
            break
    mean = {h: sum(v) / len(v) for h, v in speeds.items() if v}
    assert mean[3.0] == pytest.approx(0.7, abs=0.1)
    assert mean[6.0] > 0.8  # 1.5 - 0.8 x (10 - 6) / 5 = 0.86 m/s at 6 m
    if airframe == "sih-quadx":
        assert mean[0.5] == pytest.approx(0.3, abs=0.06)  # MPC_LAND_CRWL
    else:
        assert mean[0.5] > 0.55  # no crawl: MPC_LAND_SPEED to the ground


def test_offboard_is_refused_in_the_air_without_a_setpoint_stream():
    w = airborne(world())
    texts(w)
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.TEMPORARILY_REJECTED
    assert texts(w) == ["Switching to Offboard is currently not available"]
    assert w.uav.nav_mode is FlightMode.HOLD
    stream(w, 1.0)
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
    assert w.uav.nav_mode is FlightMode.OFFBOARD


def test_offboard_selected_on_the_ground_blocks_arming_as_on_px4():
    w = world()
    w.run_for(5.0)
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED  # px4_sih/facts.md 4: accepted (!)
    assert not w.uav.preflight_ok()
    assert w.uav.arm() is CommandResult.TEMPORARILY_REJECTED
    assert DENIED in texts(w)


def test_offboard_loss_falls_back_after_com_of_loss_t_then_descends_lands_and_disarms():
    w = airborne(world(), 7.0)
    stream(w, 2.0)
    assert w.uav.set_mode(FlightMode.OFFBOARD) is CommandResult.ACCEPTED
    stream(w, 3.0)
    texts(w)
    last_setpoint = w.time_s - 0.05
    t_fs = run_until(w, lambda: w.uav.failsafe, 3.0, "failsafe")
    assert 0.95 <= t_fs - last_setpoint <= 1.06  # COM_OF_LOSS_T = 1.0 (real PX4: +0.953 s)
    assert w.uav.nav_mode is FlightMode.POSCTL and w.uav.mode is FlightMode.OFFBOARD
    assert "Failsafe activated" in texts(w)
    x0 = w.uav_body.truth.pos_ned_m.copy()
    w.run_for(3.0)
    descent = [speed_down_m_s(w)]
    for _ in range(20):
        w.run_for(0.1)
        descent.append(speed_down_m_s(w))
    assert sum(descent) / len(descent) == pytest.approx(0.7, abs=0.08)  # MPC_LAND_SPEED
    drift = w.uav_body.truth.pos_ned_m[:2] - x0[:2]
    assert float((drift**2).sum() ** 0.5) < 1.5  # holds position horizontally
    assert w.uav.landed_state is LandedState.IN_AIR  # no LANDING state: this is not AUTO.LAND
    t_landed = run_until(w, lambda: w.uav.landed, 30, "landed")
    t_disarm = run_until(w, lambda: not w.uav.armed, 5, "disarmed")
    assert t_disarm - t_landed == pytest.approx(2.0, abs=0.02)
    assert w.uav.nav_mode is FlightMode.OFFBOARD  # the user's intention shows again after the disarm


def test_auto_disarm_when_armed_but_never_taking_off():
    w = world()
    w.run_for(4.0)
    w.uav.arm()
    t_arm = w.time_s
    t = run_until(w, lambda: not w.uav.armed, 15, "preflight auto-disarm")
    assert t - t_arm == pytest.approx(10.0, abs=0.02)  # COM_DISARM_PRFLT
    assert "Disarmed by auto preflight disarming" in texts(w)


def test_disarm_is_refused_in_the_air_unless_forced():
    w = airborne(world())
    assert w.uav.disarm() is CommandResult.DENIED
    assert w.uav.armed
    assert w.uav.disarm(force=True) is CommandResult.ACCEPTED
    run_until(w, lambda: bool(w.recorder.touchdowns), 10, "falls")
    assert w.recorder.touchdowns[-1].rel_speed_m_s > 3.0  # it fell


def test_offboard_velocity_and_position_setpoints_are_followed():
    w = airborne(world())
    stream(w, 1.0)
    w.uav.set_mode(FlightMode.OFFBOARD)
    stream(w, 8.0, vel=(1.0, 0.0, 0.0), every_s=0.01)
    assert w.uav_body.truth.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.15)

    target = (20.0, -5.0, -6.0)
    for _ in range(2000):
        w.uav.offboard_setpoint(OffboardSetpoint(SetpointFrame.LOCAL_NED, pos_m=target, yaw_rad=0.0))
        w.run_for(0.01)
    assert [round(float(v), 1) for v in w.uav.est.pos_ned_m] == pytest.approx(list(target), abs=0.3)


def test_return_to_launch_climbs_returns_and_lands():
    w = airborne(world(uav={"params": {"RTL_RETURN_ALT": 10.0}}))
    stream(w, 1.0)
    w.uav.set_mode(FlightMode.OFFBOARD)
    stream(w, 6.0, vel=(2.0, 1.0, 0.0), every_s=0.01)
    assert w.uav.return_to_launch() is CommandResult.ACCEPTED
    run_until(w, lambda: not w.uav.armed, 120, "RTL to disarm")
    final = w.uav_body.truth.pos_ned_m
    assert float(final[0] ** 2 + final[1] ** 2) ** 0.5 < 1.5
    assert w.recorder.uav.max_height_m > 9.0


def _armed(w) -> float:
    """Armed once it may be, 1.5 s before a takeoff (as MAVSDK's takeoff after its arm); home's AMSL."""
    w.run_for(4.0)
    w.uav.arm()
    w.run_for(1.5)
    return w.home.alt_amsl_m


def test_takeoff_to_a_commanded_altitude():
    w = world()
    home_amsl = _armed(w)
    assert w.uav.takeoff(home_amsl + 4.0, home_amsl) is CommandResult.ACCEPTED
    assert texts(w) == ["Armed by external command"]  # no "default altitude" text
    run_until(w, lambda: w.uav.nav_mode is FlightMode.HOLD, 20, "takeoff complete")
    w.run_for(6.0)
    assert height_m(w) == pytest.approx(4.0, abs=0.3)


def test_a_takeoff_in_the_air_climbs_from_where_it_is_and_never_goes_down():
    """In the air PX4's takeoff neither presses down nor ramps (Takeoff.cpp's flight state), and a
    target below the vehicle is its own altitude (src/modules/navigator/takeoff.cpp)."""
    w = airborne(world(), 5.0)
    home_amsl = w.home.alt_amsl_m
    texts(w)
    assert w.uav.takeoff(home_amsl + 8.0, home_amsl) is CommandResult.ACCEPTED
    lowest = height_m(w)
    while w.uav.nav_mode is FlightMode.TAKEOFF and w.time_s < 60:
        w.run_for(0.05)
        lowest = min(lowest, height_m(w))
    assert w.uav.nav_mode is FlightMode.HOLD and lowest > 4.8
    w.run_for(8.0)
    assert height_m(w) == pytest.approx(8.0, abs=0.3)
    texts(w)
    assert w.uav.takeoff(home_amsl + 3.0, home_amsl) is CommandResult.ACCEPTED
    assert "Already higher than takeoff altitude" in texts(w)
    w.run_for(0.1)
    assert w.uav.nav_mode is FlightMode.HOLD
    w.run_for(5.0)
    assert height_m(w) == pytest.approx(8.0, abs=0.3)


def test_a_takeoff_lower_than_the_acceptance_radius_is_reached_at_half_its_height():
    """PX4 halves NAV_MC_ALT_RAD for a takeoff lower than it (mission_block.cpp)."""
    w = world()
    home_amsl = _armed(w)
    assert w.uav.takeoff(home_amsl + 0.5, home_amsl) is CommandResult.ACCEPTED
    run_until(w, lambda: w.uav.nav_mode is FlightMode.HOLD, 20, "takeoff complete")
    assert 0.2 <= height_m(w) <= 0.35  # 0.25 m short, within a tick's climb
    w.run_for(6.0)
    assert height_m(w) == pytest.approx(0.5, abs=0.2)


def test_body_frame_velocity_follows_the_heading():
    w = airborne(world(uav={"start": {"on_ugv": False, "yaw_deg": 90.0}}))
    stream(w, 1.0)
    w.uav.set_mode(FlightMode.OFFBOARD)
    for _ in range(600):  # 1 m/s forward while facing east
        w.uav.offboard_setpoint(
            OffboardSetpoint(SetpointFrame.BODY_NED, vel_m_s=(1.0, 0.0, 0.0), yaw_rate_rad_s=0.0)
        )
        w.run_for(0.01)
    v = w.uav_body.truth.vel_ned_m_s
    assert v[1] == pytest.approx(0.9, abs=0.15) and abs(v[0]) < 0.1
    assert w.uav.est.yaw_rad == pytest.approx(math.pi / 2, abs=0.05)
