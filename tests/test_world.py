"""The world's physics in lockstep: the UGV, the deck, contact, estimator error, determinism."""

import math

import numpy as np
import pytest
from sim_helpers import airborne, run_until, stream, world

from sim_autopilot.estimator_error import EstimatorError
from sim_autopilot.modes import FlightMode
from sim_autopilot.world import World
from sim_autopilot.world_file import EstimatorErrorSpec, WorldConfig, parse_world


def scripted(segments, **ugv) -> World:
    return world(
        ugv={"motion": {"start": {"at_s": 0.0}, "segments": segments}, "start": {"north_m": 0.0}, **ugv}
    )


def test_constant_segment_drives_the_distance():
    w = scripted([{"type": "constant", "speed_m_s": 0.8, "duration_s": 10}])
    w.run_for(12)
    b = w.ugv_body
    # 10 s at 0.8 m/s, less the 0.8 s acceleration ramp (1 m/s^2) at each end, plus the stop
    assert b.north_m == pytest.approx(8.0, abs=0.1)
    assert abs(b.east_m) < 1e-6 and b.speed_m_s == 0.0


def test_turn_segment_drives_a_circle_of_radius_v_over_omega():
    w = scripted([{"type": "turn", "speed_m_s": 1.0, "rate_deg_s": math.degrees(0.1), "duration_s": 40}])
    pts = []
    for _ in range(400):
        w.run_for(0.1)
        pts.append((w.ugv_body.north_m, w.ugv_body.east_m))
    pts = np.array(pts[50:])  # after the ramp-up
    # algebraic circle fit: x^2 + y^2 = 2 a x + 2 b y + c
    a = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    (cx, cy, c), *_ = np.linalg.lstsq(a, (pts**2).sum(axis=1), rcond=None)
    radius = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    assert math.sqrt(c + cx**2 + cy**2) == pytest.approx(10.0, abs=0.1)
    assert radius.std() < 0.02
    assert cy > 0  # a positive rate turns right (clockwise seen from above, NED)


def test_accelerate_then_stop_then_waypoints():
    w = scripted(
        [
            {"type": "accelerate", "to_speed_m_s": 1.0, "accel_m_s2": 0.25},
            {"type": "stop", "duration_s": 5},
            {"type": "waypoints", "points": [[10, 5], [10, 15]], "speed_m_s": 0.8},
        ]
    )
    t = run_until(w, lambda: w.ugv_body.speed_m_s >= 0.999, 10, "accelerated")
    assert t == pytest.approx(4.0, abs=0.05)  # 1.0 m/s at 0.25 m/s^2
    run_until(w, lambda: w.ugv_body.speed_m_s == 0.0, 3, "stopped")
    run_until(w, lambda: w.ugv.script.done, 120, "waypoints done")
    assert math.hypot(w.ugv_body.north_m - 10, w.ugv_body.east_m - 15) < 0.6


def test_top_speed_and_acceleration_limits_hold():
    w = scripted([{"type": "constant", "speed_m_s": 5.0, "duration_s": 10}], shape={"max_speed_m_s": 1.0})
    w.run_for(0.5)
    assert w.ugv_body.speed_m_s == pytest.approx(0.5, abs=0.01)  # 1 m/s^2
    w.run_for(5)
    assert w.ugv_body.speed_m_s == pytest.approx(1.0)


def test_uav_resting_on_the_moving_deck_moves_with_it():
    w = World(parse_world({"ugv": {"motion": {"start": {"at_s": 1.0}}}, "wind": {"gust_sigma_m_s": 0.0}}))
    w.run_for(11.0)
    uav = w.uav_body.truth.pos_ned_m
    assert w.ugv_body.north_m > 3.0
    assert uav[0] == pytest.approx(w.ugv_body.north_m, abs=1e-3)  # carried by friction: its feet's give
    assert uav[2] == pytest.approx(-0.39, abs=0.006)  # on its feet's springs (5 mm under its weight)
    assert w.uav_body.truth.grounded and not w.recorder.touchdowns


def test_uav_on_a_turning_deck_turns_with_it():
    w = World(
        parse_world(
            {
                "uav": {"start": {"north_m": 0.3, "east_m": 0.0}},
                "ugv": {
                    "motion": {
                        "start": {"at_s": 0.0},
                        "segments": [{"type": "turn", "speed_m_s": 0.5, "rate_deg_s": 20, "duration_s": 30}],
                    }
                },
            }
        )
    )
    w.run_for(20.0)
    expect = w.ugv_body.deck_point_ned(0.3, 0.0)
    uav = w.uav_body.truth.pos_ned_m
    assert math.hypot(uav[0] - expect[0], uav[1] - expect[1]) < 0.01


def test_landing_on_the_deck_is_recorded_with_the_marker_distance():
    w = world(ugv={"start": {"north_m": 0.0, "east_m": 0.0}})
    w.uav_body.truth.pos_ned_m[:] = [0.1, 0.05, -0.39]  # resting on the deck, off the marker's centre
    w.uav.origin_ned_m[:] = w.uav_body.truth.pos_ned_m
    w.uav_body.truth.surface = w._surface_at(0.1, 0.05)
    airborne(w, 3.0)
    w.uav.land()
    run_until(w, lambda: not w.uav.armed, 40, "landed and disarmed")
    td = w.recorder.touchdowns[-1]
    assert td.on_ugv_deck and td.surface == "ugv_deck"
    assert td.marker_distance_m < 0.5
    assert td.rel_speed_m_s < 0.8  # MPC_LAND_SPEED 0.7 m/s: the x500 has no distance sensor to crawl on


def test_reported_state_is_not_the_truth_but_close():
    w = world(uav={"estimator_error": {"enabled": True, "pos_horizontal_sigma_m": 0.3}})
    errs = []
    for _ in range(600):
        w.run_for(0.5)
        errs.append(w.uav.est.pos_ned_m[:2] - (w.uav_body.truth.pos_ned_m[:2] - w.uav.origin_ned_m[:2]))
    errs = np.array(errs)
    assert 0.1 < errs.std() < 0.5  # sigma 0.3 m, slow (tau 20 s), so the sample std scatters
    assert np.abs(errs).max() < 2.0


def test_ugv_gps_error_is_about_a_metre_by_default():
    w = World(WorldConfig(seed=3))
    errs = []
    for _ in range(400):
        w.run_for(1.0)
        b = w.ugv_body
        errs.append(w.ugv.est.pos_ned_m[:2] - np.array([b.north_m, b.east_m]))
    assert 0.5 < np.array(errs).std() < 1.6


def test_same_seed_same_world_different_seed_different_world():
    def flight(seed):
        w = World(parse_world({"seed": seed}))
        w.run_for(4)
        w.uav.arm()
        w.uav.takeoff()
        w.run_for(20)
        return w.recorder.report()

    assert flight(5) == flight(5)
    assert flight(5) != flight(6)


def test_wind_pushes_a_hovering_vehicle_until_the_integrator_catches_up():
    w = world(wind={"mean_east_m_s": 5.0, "gust_sigma_m_s": 0.0}, uav={"airframe": "sih-quadx"})
    airborne(w, 5.0)
    stream(w, 1.0)
    w.uav.set_mode(FlightMode.OFFBOARD)
    x0 = w.uav_body.truth.pos_ned_m[1]
    stream(w, 30.0, vel=(0.0, 0.0, 0.0))
    # SIH's 1 N/(m/s) drag in 5 m/s of wind: PX4's velocity loop tilts into it and holds still
    assert abs(w.uav_body.truth.vel_ned_m_s[1]) < 0.1
    assert w.uav_body.truth.pos_ned_m[1] > x0  # blown downwind before the integrator caught up


def test_reported_position_error_is_smooth_like_an_ekf():
    err = EstimatorError(EstimatorErrorSpec(pos_horizontal_sigma_m=0.3), np.random.default_rng(4))
    samples = []
    for _ in range(6000):  # 60 s at 100 Hz
        err.step(0.01)
        samples.append(err.pos_ned_m[:2].copy())
    samples = np.array(samples)
    fake_velocity = np.diff(samples, axis=0) / 0.01
    assert np.abs(fake_velocity).max() < 0.2  # a bare Gauss-Markov process would read ~1 m/s here
    assert 0.1 < samples.std() < 0.6


def test_on_the_ground_the_reported_height_converges_to_the_truth_at_the_given_rate():
    cfg = EstimatorErrorSpec(pos_vertical_sigma_m=0.8, pos_correlation_time_s=60.0, ground_converge_m_s=0.25)
    err = EstimatorError(cfg, np.random.default_rng(4))
    for _ in range(100):  # a second in the air
        err.step(0.01)
    start = err.pos_ned_m[2]
    assert abs(start) > 0.4  # a height error to take away
    heights, vds = [], []
    for _ in range(1000):  # 10 s landed
        err.step(0.01, grounded=True)
        heights.append(err.pos_ned_m[2])
        vds.append(err.vel_ned_m_s[2])
    assert abs(heights[-1]) < 0.02  # the distance sensor's truth
    assert max(abs(v) for v in vds) == pytest.approx(0.25, abs=0.06)  # moving at the rate, and seen to
    flying = EstimatorError(EstimatorErrorSpec(pos_vertical_sigma_m=0.8), np.random.default_rng(4))
    for _ in range(1100):
        flying.step(0.01, grounded=True)  # without ground_converge_m_s nothing changes
    assert abs(flying.pos_ned_m[2]) > 0.1
