"""The landing core, pure and synchronous: estimators, controller, phase machine."""

import math

import numpy as np
import pytest
from landing_loop import Loop, straight

from offboard_lander.landing.controller import HorizontalPid, vertical_velocity
from offboard_lander.landing.core import LandingCore, LandingInputs, Phase, Request, UavState, UgvReport
from offboard_lander.landing.estimators import KalmanTracker, PaperLeastSquares
from offboard_lander.landing.params import PAPER_PER_SAMPLE_AT_30_HZ, PidGains, preset
from offboard_lander.vision.transform import TagObservation

# -- estimators -------------------------------------------------------------------------------------


def test_paper_least_squares_equals_numpy_polyfit():
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(100, 110, 200))
    x = 3.0 + 0.7 * t + rng.normal(0, 0.2, t.size)
    y = -2.0 - 0.3 * t + rng.normal(0, 0.2, t.size)
    ls = PaperLeastSquares()
    for ti, xi, yi in zip(t, x, y, strict=True):
        ls.update(ti, xi, yi)
    vx, vy = ls.slope()
    assert vx == pytest.approx(np.polyfit(t, x, 1)[0], rel=1e-9)
    assert vy == pytest.approx(np.polyfit(t, y, 1)[0], rel=1e-9)
    est = ls.estimate(110.0)
    assert est.pos_ne_m[0] == pytest.approx(np.polyval(np.polyfit(t, x, 1), 110.0), rel=1e-9)


def test_paper_convergence_is_successive_estimates_closer_than_the_threshold():
    ls = PaperLeastSquares(converge_m_s=0.05, min_samples=3)
    ls.update(0.0, 0.0, 0.0)
    ls.update(0.1, 0.1, 0.0)  # 1 m/s
    assert not ls.estimate(0.1).converged
    ls.update(0.2, 0.4, 0.0)  # the slope jumps: not converged
    assert not ls.estimate(0.2).converged
    for k in range(3, 30):
        ls.update(k * 0.1, 0.4 + (k - 2) * 0.1 * 2.0, 0.0)
    assert ls.estimate(3.0).converged
    ls.update(2.0, 99.0, 99.0)  # older than the last sample: ignored
    assert ls.n == 30


def _track(
    kf: KalmanTracker, traj, seconds: float, hz: float = 30.0, noise: float = 0.02, latency: float = 0.035
):
    """Feed (capture-time stamped) noisy positions of traj(t) -> ((n, e), (vn, ve)); worst velocity error
    after the first 3 s, measured at the current time (prediction over the latency)."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(int(seconds * hz)):
        t = k / hz
        (n, e), _ = traj(t)
        kf.update(t, n + rng.normal(0, noise), e + rng.normal(0, noise))
        if t > 3.0:
            est = kf.estimate(t + latency)
            _, (vn, ve) = traj(t + latency)
            worst = max(worst, math.hypot(est.vel_ne_m_s[0] - vn, est.vel_ne_m_s[1] - ve))
    return worst


def test_kalman_tracks_constant_velocity_and_converges_within_2_s():
    p = preset("default")
    kf = KalmanTracker(p.kalman_accel_sigma_m_s2, p.kalman_meas_sigma_m, p.kalman_converge_sigma_m_s)
    converged_at = None
    for k in range(60):
        kf.update(k / 30, 0.4 * k / 30 + np.random.default_rng(k).normal(0, 0.02), 0.0)
        if converged_at is None and kf.estimate(k / 30) and kf.estimate(k / 30).converged:
            converged_at = k / 30
    est = kf.estimate(2.0)
    assert converged_at is not None and converged_at < 2.0  # the goal: a converged estimate within 2 s
    assert est.vel_sigma_m_s < 0.08
    assert est.vel_ne_m_s[0] == pytest.approx(0.4, abs=0.05)


def test_kalman_tracks_an_accelerating_ugv():
    def ramp(t):  # 0 -> 1.5 m/s at 0.3 m/s^2, then constant
        v = min(0.3 * t, 1.5)
        x = 0.15 * t**2 if t < 5 else 3.75 + 1.5 * (t - 5)
        return (x, 0.0), (v, 0.0)

    assert _track(KalmanTracker(), ramp, 15.0) < 0.2  # worst lag while accelerating at 0.3 m/s^2


def test_kalman_tracks_a_turning_ugv():
    def turn(t):  # 1 m/s on a 10 m radius
        w = 0.1
        return (10 * math.sin(w * t), 10 * (1 - math.cos(w * t))), (math.cos(w * t), math.sin(w * t))

    assert _track(KalmanTracker(), turn, 30.0) < 0.12


def test_paper_least_squares_cannot_follow_a_turn():
    def turn(t):
        return (10 * math.sin(0.1 * t), 10 * (1 - math.cos(0.1 * t))), (math.cos(0.1 * t), math.sin(0.1 * t))

    ls = PaperLeastSquares()
    for k in range(900):
        t = k / 30
        (n, e), _ = turn(t)
        ls.update(t, n, e)
    _, (vn, ve) = turn(30.0)
    v = ls.estimate(30.0).vel_ne_m_s
    assert math.hypot(v[0] - vn, v[1] - ve) > 0.5  # all samples, one straight line: the paper's limit


def test_kalman_ignores_out_of_order_fixes_and_fuses_reported_velocity():
    kf = KalmanTracker()
    kf.update(1.0, 0.0, 0.0)
    kf.update(0.5, 50.0, 50.0)
    assert kf.n == 1
    kf.update(1.01, 0.0, 0.0)
    for k in range(1, 10):
        kf.fuse_velocity(1.0 + k * 0.1, 0.8, 0.0, 0.05)
    assert kf.estimate(2.0).vel_ne_m_s[0] == pytest.approx(0.8, abs=0.05)


# -- controller ---------------------------------------------------------------------------------------


def test_pid_feedforward_and_proportional_response_in_si_units():
    pid = HorizontalPid(PidGains(kp_per_s=0.5, ki_per_s2=0.0, kd_s=0.2), 3.0)
    assert pid.step(0.0, (0.0, 0.0), (0.0, 0.0), (0.4, -0.1)) == pytest.approx((0.4, -0.1))
    vn, ve = pid.step(0.01, (1.0, -2.0), (0.5, 0.0), (0.4, 0.0))
    assert (vn, ve) == pytest.approx((0.4 + 0.5 + 0.1, -1.0))


def test_pid_integral_is_per_second_not_per_call():
    a, b = (
        HorizontalPid(PidGains(kp_per_s=0, ki_per_s2=0.2, kd_s=0), 3.0),
        HorizontalPid(PidGains(kp_per_s=0, ki_per_s2=0.2, kd_s=0), 3.0),
    )
    for k in range(101):  # 1 s at 100 Hz
        out_a = a.step(k * 0.01, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    for k in range(31):  # 1 s at 30 Hz
        out_b = b.step(k / 30, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert a.integral_m_s[0] == pytest.approx(0.2, abs=1e-9) and b.integral_m_s[0] == pytest.approx(
        0.2, abs=1e-9
    )
    assert out_a[0] == pytest.approx(0.198, abs=0.003) and out_b[0] == pytest.approx(0.193, abs=0.008)


def test_pid_output_is_clamped_and_does_not_wind_up():
    pid = HorizontalPid(PidGains(kp_per_s=2.0, ki_per_s2=1.0, kd_s=0.0, integral_limit_m_s=0.5), 3.0)
    for k in range(1000):  # 10 s of a huge error: saturated all along
        out = pid.step(k * 0.01, (10.0, 10.0), (0.0, 0.0), (0.0, 0.0))
        assert math.hypot(*out) <= 3.0 + 1e-9
    assert pid.integral_m_s == [0.0, 0.0]  # it never grew while saturated
    unsat = HorizontalPid(PidGains(kp_per_s=0.1, ki_per_s2=1.0, kd_s=0.0, integral_limit_m_s=0.5), 3.0)
    for k in range(1000):
        unsat.step(k * 0.01, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert unsat.integral_m_s[0] == pytest.approx(0.5)  # bounded


def test_vertical_p_towards_the_reference():
    assert vertical_velocity(7.0, 5.0, 1.0, 1.5) == pytest.approx(1.5)  # too high: descend, clamped
    assert vertical_velocity(5.0, 5.5, 1.0, 1.5) == pytest.approx(-0.5)  # too low: climb


# -- phase machine, driven by the synthetic loop ------------------------------------------------------


@pytest.mark.parametrize("speed", [0.0, 0.4, 1.0])
@pytest.mark.parametrize("name", ["default", "paper"])
def test_every_nominal_transition_in_order_and_a_precise_touchdown(name, speed):
    loop = Loop(preset(name), straight(speed), seed=3)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert loop.phases() == [
        Phase.SEARCH,
        Phase.ESTIMATE,
        Phase.FOLLOW,
        Phase.DESCEND,
        Phase.TOUCHDOWN,
        Phase.DONE,
    ]
    assert out.request is Request.LAND
    assert loop.touchdown_error_m < 0.1
    assert all(tr.reason for tr in loop.core.transitions)


def test_the_literal_per_sample_reading_of_the_papers_gains_never_centres():
    loop = Loop(preset("paper", pid=PAPER_PER_SAMPLE_AT_30_HZ.model_dump()), straight(0.4), seed=3)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.ABORT and "not centred" in loop.core.transitions[-1].reason


def test_tag_lost_high_up_is_re_acquired_instead_of_descending_blind():
    hidden = [math.inf, math.inf]
    loop = Loop(preset("default"), straight(0.4), visible=lambda t: not hidden[0] <= t <= hidden[1], seed=1)
    start = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW)
    hidden[:] = [start.t_s + 0.5, start.t_s + 4.5]  # 4 s without the tag, high up
    assert start.height_m > 3.0
    loop.run(4.5, until=None)
    lost = [tr for tr in loop.core.transitions if tr.new is Phase.REACQUIRE]
    assert lost and lost[0].old in (Phase.FOLLOW, Phase.DESCEND), loop.core.transitions
    assert "lost" in lost[0].reason and lost[0].reason.endswith("re-acquiring (attempt 1 of 3)")
    blind = [o for o in loop.log if hidden[0] + 0.3 < o.t_s < hidden[1]]
    assert all(o.vel_ned_m_s[2] <= 1e-9 for o in blind)  # never descends while blind up there
    out = loop.run(120, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert Phase.FOLLOW in [
        tr.new for tr in loop.core.transitions if tr.reason.startswith("tag 16 re-acquired")
    ]


def test_lost_near_the_deck_finishes_the_descent_on_the_estimate():
    loop = Loop(preset("default"), straight(0.4), seed=1)
    loop.run(150, until=lambda o: o.phase is Phase.DESCEND and o.height_m is not None and o.height_m < 0.3)
    loop.visible = lambda t: False  # the tag leaves the view in the last centimetres
    out = loop.run(30, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert loop.core.retries == 0


def test_retries_exhausted_abort_to_a_hover_at_search_altitude():
    p = preset("default", max_retries=1)
    state = {"on": True}
    loop = Loop(p, straight(0.0), visible=lambda t: state["on"], seed=1)
    loop.run(150, until=lambda o: o.phase is Phase.FOLLOW)
    state["on"] = False
    out = loop.run(60, until=lambda o: o.phase is Phase.ABORT)
    assert out.phase is Phase.ABORT
    assert (
        "re-acquisitions used up" in loop.core.transitions[-1].reason
        or "not re-acquired" in loop.core.transitions[-1].reason
    )
    loop.run(30)
    holds = [o for o in loop.log if o.request is Request.HOLD]
    assert len(holds) == 1  # asked once
    assert holds[0].height_m == pytest.approx(7.0, abs=0.5)  # a safe hover at the search altitude


def test_search_times_out_with_a_reason_and_never_climbs_above_search_altitude():
    loop = Loop(preset("default", search_timeout_s=20.0), straight(0.0), visible=lambda t: False, seed=1)
    out = loop.run(40, until=lambda o: o.phase is Phase.ABORT)
    assert out.phase is Phase.ABORT and "no tag within the search timeout" in loop.core.transitions[-1].reason
    assert max(-o.vel_ned_m_s[2] for o in loop.log) <= 1.5


def test_estimate_timeout_and_the_estimate_lost_path():
    core = LandingCore(preset("default", estimate_timeout_s=2.0, min_estimate_samples=1000))
    uav = UavState(0.0, (0.0, 0.0, -7.39), (0.0, 0.0, 0.0))
    ugv = UgvReport(0.0, (0.0, 0.0, -0.39), (0.0, 0.0, 0.0))
    out = None
    for k in range(400):
        t = k * 0.01
        tags = (TagObservation(t, 16, (0.0, 0.0, 7.0), (0.0, 0.0, -0.39), 0.1, 20.0),) if k % 3 == 0 else ()
        out = core.step(LandingInputs(UavState(t, uav.pos_ned_m, uav.vel_ned_m_s), ugv, tags), t)
    assert out.phase is Phase.ABORT and "not converged within 2 s" in core.transitions[-1].reason


def _core_in(phase: Phase, params) -> LandingCore:
    core = LandingCore(params)
    core.phase = phase
    core._deck_down_m = -0.39
    return core


def test_the_approach_is_limited_by_what_it_can_stop_in():
    """SEARCH flies at P x distance, but no faster than sqrt(2 a d), and adds the UGV's velocity."""
    p = preset("default")
    for d_m in (40.0, 8.0, 2.0, 0.5):
        core = _core_in(Phase.SEARCH, p)
        uav = UavState(0.0, (0.0, 0.0, -7.39), (0.0, 0.0, 0.0))
        ugv = UgvReport(0.0, (d_m, 0.0, -0.39), (0.0, 0.0, 0.0))
        vn, ve, _ = core.step(LandingInputs(uav, ugv), 0.0).vel_ned_m_s
        expected = min(
            p.search_speed_m_s, p.search_position_gain_per_s * d_m, math.sqrt(2 * p.search_decel_m_s2 * d_m)
        )
        assert vn == pytest.approx(expected) and ve == pytest.approx(0.0)
    moving = UgvReport(0.0, (0.5, 0.0, -0.39), (1.0, 0.5, 0.0))
    vn, ve, _ = _core_in(Phase.SEARCH, p).step(LandingInputs(uav, moving), 0.0).vel_ned_m_s
    assert vn == pytest.approx(0.5 + 1.0) and ve == pytest.approx(0.5)


@pytest.mark.parametrize("name", ["default", "paper"])
def test_descent_speed_scales_with_height_and_the_paper_descends_at_constant_speed(name):
    p = preset(name)
    core = _core_in(Phase.DESCEND, p)
    speeds = {h: core._descent_speed(h) for h in (6.0, 3.0, 1.0, 0.5, 0.2)}
    if name == "paper":
        assert set(speeds.values()) == {0.3}
        return
    assert speeds[6.0] == speeds[3.0] == p.descent_speed_m_s  # high up: the top speed
    assert speeds[1.0] == pytest.approx(p.descent_gain_per_s * 1.0)  # a constant time to contact
    assert speeds[0.5] == pytest.approx(max(p.final_descent_speed_m_s, p.descent_gain_per_s * 0.5))
    assert speeds[0.2] == p.final_descent_speed_m_s  # the last centimetres: slow and steady


def test_following_lowers_the_reference_only_while_the_error_is_small():
    p = preset("default")
    core = _core_in(Phase.FOLLOW, p)
    core._t_prev, core._href = 0.0, 6.0
    assert core._lower_href(1.0, UavState(1.0, (0, 0, -6.39), (0, 0, 0)), p.descent_pause_error_m * 2) == 6.0
    core._t_prev = 1.0
    lowered = core._lower_href(2.0, UavState(2.0, (0, 0, -6.39), (0, 0, 0)), 0.0)
    assert lowered == pytest.approx(6.0 - p.follow_descent_rate_m_s)
