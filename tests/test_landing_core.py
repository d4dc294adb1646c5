"""The landing core, pure and synchronous: estimators, controller, phase machine."""

import dataclasses
import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from landing_loop import DECK_DOWN_M, DT, Braking, Loop, straight, turning

from offboard_lander.fly import LiveStatus
from offboard_lander.landing.controller import HorizontalPid, vertical_velocity
from offboard_lander.landing.core import (
    CONTACT_SETTLE_S,
    LandingCore,
    LandingInputs,
    Phase,
    Request,
    UavState,
    UgvReport,
)
from offboard_lander.landing.estimators import KalmanTracker, PaperLeastSquares
from offboard_lander.landing.params import PAPER_PER_SAMPLE_AT_30_HZ, PidGains, preset
from offboard_lander.vision.transform import TagObservation


def descending_below(height_m: float):
    """An ``until`` for Loop.run: in DESCEND, the core's height above the deck under ``height_m``."""
    return lambda o: o.phase is Phase.DESCEND and o.height_m is not None and o.height_m < height_m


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
    kf = KalmanTracker(p.kalman_accel_sigma_m_s2, p.kalman_meas_sigma_m, p.converge_m_s)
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


def test_kalman_drops_fixes_older_than_its_track_and_fuses_reported_velocity():
    kf = KalmanTracker()
    kf.update(1.0, 0.0, 0.0)
    kf.update(0.5, 50.0, 50.0)  # before the track began: nothing to fold it into
    assert kf.n == 1 and kf.stats["dropped"] == 1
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
    assert out.request is Request.DISARM  # on the deck, pressing down; PX4 disarms once it agrees
    assert out.vel_ned_m_s[2] == loop.core.p.press_speed_m_s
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
    t_lost = lost[0].t_s
    h_lost = min(o.height_m for o in loop.log if abs(o.t_s - t_lost) < 0.02)
    assert blind[-1].height_m > h_lost + 0.5  # ... it climbs, towards the search altitude
    out = loop.run(120, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert Phase.FOLLOW in [
        tr.new for tr in loop.core.transitions if tr.reason.startswith("tag 16 re-acquired")
    ]


def test_lost_near_the_deck_finishes_the_descent_on_the_estimate():
    loop = Loop(preset("default"), straight(0.4), seed=1)
    loop.run(150, until=descending_below(0.3))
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
    # a constant time to contact, but never faster than the deck takes within PX4's offboard timeout
    assert speeds[1.0] == pytest.approx(min(p.descent_gain_per_s * 1.0, p.safe_contact_speed_m_s))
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


# -- out-of-sequence fixes, outliers, frame jumps -----------------------------------------------------


def _max_command_step(
    loop: Loop, t0: float, t1: float, horizontal: bool = False, across_phases: bool = True
) -> float:
    """The largest tick-to-tick change of the velocity command (m/s) between t0 and t1 (not across
    a phase change, where the command may step: DESCEND's descent begins, unless ``across_phases``)."""
    axes = 2 if horizontal else 3
    outs = [o for o in loop.log if t0 <= o.t_s <= t1]
    return max(
        float(np.linalg.norm(np.subtract(b.vel_ned_m_s[:axes], a.vel_ned_m_s[:axes])))
        for a, b in itertools.pairwise(outs)
        if across_phases or a.phase is b.phase
    )


def test_every_tag_fix_of_a_landing_is_fused_even_those_older_than_the_last_velocity():
    loop = Loop(preset("default"), straight(0.4), seed=3)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE
    stats = loop.core.estimator.stats
    fixes = stats["fused"] + stats["dropped"] + stats["rejected"] + stats["reinit"]
    assert fixes > 200 and stats["fused"] >= 0.99 * fixes  # 81 % before: those older than the latest
    assert stats["out_of_sequence"] >= 0.1 * fixes  # velocity fusion (at the tick) were dropped


def _follow_then(params, event, seed: int = 1) -> tuple[Loop, float]:
    """Land on a UGV at 0.4 m/s with ``event(loop, t)`` 0.5 s into FOLLOW; the event's time."""
    loop = Loop(params, straight(0.4), seed=seed)
    t_event = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW).t_s + 0.5
    event(loop, t_event)
    loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    return loop, t_event


def _wild_fix(loop: Loop, t_s: float, off: tuple[float, float, float] = (3.0, 0.0, -1.0)) -> None:
    """With the first fix after t_s, one 3 m off the tag and 1 m above it (a wrong detection)."""
    step = loop.core.step

    def with_a_wild_fix(inputs, t):
        if t >= t_s and inputs.tags and loop.core.step is with_a_wild_fix:
            tag = inputs.tags[-1]
            off_m = np.array(off)
            rel, local = tuple(np.add(tag.rel_ned_m, off_m)), tuple(np.add(tag.local_ned_m, off_m))
            t_capture = tag.capture_time_s + 1e-3
            wild = dataclasses.replace(tag, capture_time_s=t_capture, rel_ned_m=rel, local_ned_m=local)
            inputs = dataclasses.replace(inputs, tags=(*inputs.tags, wild))
            loop.core.step = step
        return step(inputs, t)

    loop.core.step = with_a_wild_fix


def test_a_wild_tag_fix_while_following_is_rejected_and_does_not_step_the_command():
    loop, t_wild = _follow_then(preset("default"), _wild_fix)
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1
    # ungated: 1.0 m/s (the height); across DESCEND's start only the descent steps
    assert _max_command_step(loop, t_wild - 0.05, t_wild + 0.5, across_phases=False) < 0.15
    assert _max_command_step(loop, t_wild - 0.05, t_wild + 0.5, horizontal=True) < 0.15
    assert loop.core.estimator.stats["rejected"] == 1
    assert [o for o in loop.log if o.note and "rejected" in o.note]


@pytest.mark.parametrize("off_m", [0.3, 0.5, 0.7])
def test_a_wrong_fix_within_the_gates_floor_is_down_weighted_and_does_not_step_the_command(off_m):
    """A fix 0.3-0.7 m off passes the gate on its 0.2 m floor; the first in a row is down-weighted."""
    loop, t_wild = _follow_then(preset("default"), lambda lp, t: _wild_fix(lp, t, (off_m, 0.0, 0.0)))
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1
    stats = loop.core.estimator.stats
    assert stats["rejected"] == 0 and stats["downweighted"] >= 1
    step = _max_command_step(loop, t_wild - 0.05, t_wild + 0.5, across_phases=False)
    assert step < 0.15  # 0.085 m/s, as with no such fix
    assert _max_command_step(loop, t_wild - 0.05, t_wild + 0.5, horizontal=True) < 0.15


def _frame_jump(loop: Loop, t_s: float) -> None:
    loop.frame_jumps.append((t_s, (0.6, -0.8, 0.0)))  # 1 m: an EKF reset of the UAV's local position


def test_a_jump_of_the_uavs_local_frame_while_following_does_not_step_the_command():
    loop, t_jump = _follow_then(preset("default"), _frame_jump)
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert _max_command_step(loop, t_jump - 0.05, t_jump + 1.0, horizontal=True) < 0.15  # 0.05 as usual
    (noted,) = [o for o in loop.log if o.note and "frame jumped" in o.note]
    assert t_jump - 0.011 < noted.t_s < t_jump + 0.031 and "(+0.60, -0.80, +0.00) m" in noted.note
    blind, _ = _follow_then(preset("default", frame_jump_m=1e9), _frame_jump)  # not followed: kp x 1 m
    assert _max_command_step(blind, t_jump - 0.05, t_jump + 1.0, horizontal=True) > 2.0


def test_the_pid_integral_fades_when_told_and_integrates_again_after():
    pid = HorizontalPid(PidGains(kp_per_s=0.0, ki_per_s2=1.0, kd_s=0.0, integral_limit_m_s=10.0), 5.0)
    pid.step(0.0, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    pid.step(1.0, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert pid.integral_m_s[0] == pytest.approx(1.0)
    out = pid.step(1.5, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), fade_s=0.5)
    assert out[0] == pytest.approx(1.0)  # what it had learnt, this once
    assert pid.integral_m_s[0] == pytest.approx(math.exp(-1.0))  # faded over 0.5 s, nothing added
    pid.step(2.0, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert pid.integral_m_s[0] == pytest.approx(math.exp(-1.0) + 0.5)


def test_while_the_ugv_brakes_the_integral_only_fades():
    ugv = Braking(1.0, 2.0)
    loop = Loop(preset("default"), ugv, seed=1)
    loop.run(90, until=descending_below(4.0))
    ugv.t_brake_s = loop.t
    norms = []  # the integral's size on each tick while the UGV is seen to manoeuvre

    def record(_):
        if loop.core._manoeuvre.active:
            norms.append(math.hypot(*loop.core.pid.integral_m_s))
        return False

    loop.run(1.5, until=record)
    assert len(norms) > 10  # the brake was seen
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(norms))  # the estimate lags: not learnt


def _landing(loop: Loop) -> None:
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1, loop.core.transitions


@pytest.mark.parametrize("decel_m_s2", [2.0, 4.0])
@pytest.mark.parametrize("brake_height_m", [5.0, 2.5])
def test_a_ugv_braking_during_the_descent_is_tracked_not_rejected(decel_m_s2, brake_height_m):
    """A real manoeuvre is not an outlier: the gate's innovation sigma has a floor (the CV model with a
    0.25 m/s^2 noise and a sub-centimetre tag noise near the deck predicts a brake far too tightly)."""
    ugv = Braking(1.0, decel_m_s2)
    loop = Loop(preset("default"), ugv, seed=1)
    loop.run(90, until=descending_below(brake_height_m))
    ugv.t_brake_s = loop.t
    _landing(loop)
    stats = loop.core.estimator.stats
    assert stats["rejected"] == 0 and stats["reinit"] == 0  # before: 4 rejected, then a restart at 0 m/s
    # before: 1.2-1.9 m/s in one tick (the restart); the gate off, as now: 0.10-0.14 m/s
    assert _max_command_step(loop, ugv.t_brake_s - 0.05, loop.t, horizontal=True) < 0.3


def test_a_ugv_turning_at_1_m_s_on_a_10_m_radius_is_never_rejected():
    loop = Loop(preset("default"), turning(1.0, 10.0), seed=1)
    _landing(loop)
    assert loop.core.estimator.stats["rejected"] == 0 and loop.core.estimator.stats["reinit"] == 0


def test_a_car_turning_at_5_m_s_on_a_30_m_radius_is_landed_on_with_its_turn_as_the_trackers_input():
    """0.83 m/s^2 across its course: no manoeuvre, so the track is held to the UGV's reports; the
    constant-velocity filter alone lags the turn till the track is dropped as not the deck's."""
    car = {"search_speed_m_s": 14.0, "max_horizontal_speed_m_s": 14.0}  # missions/land_car.yaml
    loop = Loop(preset("default", **car), turning(5.0, 30.0), seed=1)
    _landing(loop)
    undriven = Loop(preset("default", ugv_accel_input_min_m_s2=None, **car), turning(5.0, 30.0), seed=1)
    out = undriven.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.ABORT and "not its deck" in undriven.core.transitions[-1].reason


def test_a_stale_ugv_report_stops_driving_the_tracker():
    loop = Loop(preset("default"), turning(2.0, 5.0), seed=1, ugv_silent=lambda t: t > 8.0)  # 0.8 m/s^2
    loop.run(8.0)
    assert math.hypot(loop.core.estimator.an, loop.core.estimator.ae) > 0.5
    loop.run(1.0)  # the last report 1 s old: stale
    assert (loop.core.estimator.an, loop.core.estimator.ae) == (0.0, 0.0)


def _stalls(seed: int, t0_s: float, t1_s: float) -> list[tuple[float, float]]:
    """Stalls of the UAV's state stream of 0.1-0.2 s, 0.2-0.6 s apart, from t0_s to t1_s."""
    rng = np.random.default_rng(seed)
    out, t = [], t0_s
    while t < t1_s:
        t = round(t + rng.uniform(0.2, 0.6), 2)
        out.append((t, round(rng.uniform(0.1, 0.2), 2)))
        t += out[-1][1]
    return out


def _jump_notes(loop: Loop) -> list[tuple[float, str]]:
    return [(t, n) for t, n in _notes(loop) if "frame jump" in n]


def test_arrival_jitter_of_the_uav_state_fakes_no_frame_jump():
    """The state is stamped when it arrives: a late one at 2.5 m/s looks 0.25-0.5 m off its velocity
    (then the next one as far back), all along the direction of flight: a timing error, not a jump."""
    loop = Loop(preset("default"), straight(2.5), seed=1, uav_stalls=_stalls(0, 0.0, 60.0))
    _landing(loop)
    assert _jump_notes(loop) == [] and not loop.core._jumps  # before: 38 "jumps", each undone by the next


@pytest.mark.parametrize("stall", ["none", "spanning", "from"])
def test_a_frame_jump_at_2_5_m_s_amid_arrival_jitter_is_followed_at_its_size(stall):
    """A 1 m EKF reset at 2.5 m/s while the state's arrival jitters by up to 0.2 s: detected and followed.
    A stall spanning the jump: the state before it arrives late, then the first after it. A stall from
    the jump: the first state after it arrives 0.15 s late, so it seems 0.37 m short of the jump (its
    timing, along the flight): a candidate, and the next is the jump's first (before: followed at
    once, then refined; now followed once confirmed, at its size)."""
    loop = Loop(preset("default"), straight(2.5), seed=1, uav_stalls=_stalls(1, 0.0, 60.0))
    t_jump = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW).t_s + 0.5
    loop.uav_stalls = [s for s in loop.uav_stalls if not t_jump - 0.4 < s[0] < t_jump + 0.5]
    seen_at = {"none": t_jump, "spanning": t_jump + 0.06, "from": t_jump + 0.15}[stall]
    if stall != "none":
        loop.uav_stalls.append((round(t_jump - (0.1 if stall == "spanning" else 0.0), 2), 0.15))
    _frame_jump(loop, t_jump - 0.005)  # between ticks: the state made at t_jump is the first in the new frame
    _landing(loop)
    (t_noted, noted), *refined = _jump_notes(loop)
    assert seen_at - 0.011 < t_noted < seen_at + 0.031 and "jumped" in noted  # at most 2 states later
    assert refined == []  # shifted once, at its size
    ((_, *jump),) = loop.core._jumps
    assert jump == pytest.approx((0.6, -0.8, 0.0), abs=0.02)  # the reset's size, jitter or not
    if stall == "none":  # no stall within 0.4 s of it (a stall steps the command by itself)
        assert _max_command_step(loop, t_jump - 0.05, t_jump + 0.45, horizontal=True) < 0.15


@pytest.mark.parametrize("jitter_s", [0.0, 0.25])
def test_a_late_state_is_a_candidate_the_next_state_takes_back(jitter_s):
    """One state 0.15 s late at 2.5 m/s is 0.37 m off its velocity, all along the flight; the next state
    steps back: nothing is shifted or said, and the late state is flown by where the states before it
    put the UAV at its stamp (before, with no jitter allowance: a "jump" said, shifted, then undone)."""
    core = LandingCore(preset("default", frame_jump_jitter_s=jitter_s))
    notes, held = [], {}
    for k in range(200):  # 100 Hz; from 1.00 s the stream stalls, and the state made then arrives at 1.15 s
        made, stamp = (99, 0.99) if 100 <= k < 115 else ((100, 1.15) if k == 115 else (k, k * 0.01))
        uav = UavState(stamp, (2.5 * made * 0.01, 0.0, -7.0), (2.5, 0.0, 0.0))
        pose = core.pose_ned_m(uav)  # for vision's poses, asked before the step (pure)
        assert core.pose_ned_m(uav) == pose  # the late one: at its stamp (no allowance: as it came)
        assert pose[0] == pytest.approx(2.5 * (stamp if jitter_s else made * 0.01), abs=1e-6)
        out = core.step(LandingInputs(uav, UgvReport(stamp, (50.0, 0.0, -0.39), (2.5, 0.0, 0.0))), stamp)
        notes += [(k, out.note)] if out.note else []
        held[k] = core._frame.held_ned_m[0]
    assert notes == [] and not core._jumps
    assert held[115] == pytest.approx(2.5 * 0.15, abs=1e-6) and held[116] == pytest.approx(0.0, abs=1e-6)


def test_a_stalled_uav_state_stream_does_not_step_the_error():
    """The UAV flies over the UGV at 2.5 m/s; from 3.0 s its states stall for 0.15 s (the state made
    at 3.00 s arrives at 3.15 s, then fresh ones) while tag fixes keep coming. The error stays put:
    the track is predicted back to the stalled stamp (before: it ran 0.22 m ahead with the fixes),
    and the late state is flown by where the UAV is at its stamp (before: the false jump did it)."""
    core = LandingCore(preset("default"))
    errors = {}
    for k in range(400):
        made, stamp = (299, 2.99) if 300 <= k < 315 else ((300, 3.15) if k == 315 else (k, k * 0.01))
        north = 2.5 * made * 0.01
        uav = UavState(stamp, (north, 0.0, -7.39), (2.5, 0.0, 0.0))
        ugv = UgvReport(stamp, (north, 0.0, -0.39), (2.5, 0.0, 0.0))
        t_fix = (k - 4) * 0.01  # captured 40 ms before it arrives, every third tick
        tags = (TagObservation(t_fix, 16, (0.0, 0.0, 7.0), (2.5 * t_fix, 0.0, -0.39), 0.1, 60.0),)
        out = core.step(LandingInputs(uav, ugv, tags if k % 3 == 0 and k >= 4 else ()), stamp)
        if k >= 250:  # tracked, in DESCEND
            errors[k] = out.error_ne_m[0]
    assert max(abs(e) for e in errors.values()) < 0.02, max(errors.items(), key=lambda ke: abs(ke[1]))


def _second_marker(loop: Loop, t0_s: float, t1_s: float) -> None:
    """From t0_s to t1_s every frame also yields a fix 3 m off the tag (another marker, a reflection)."""
    step = loop.core.step

    def with_a_wrong_fix(inputs, t):
        if t0_s <= t < t1_s and inputs.tags:
            tag = inputs.tags[-1]
            off = (3.0, 0.0, 0.0)
            wrong = dataclasses.replace(
                tag, capture_time_s=tag.capture_time_s + 1e-3,
                rel_ned_m=tuple(np.add(tag.rel_ned_m, off)), local_ned_m=tuple(np.add(tag.local_ned_m, off)),
            )  # fmt: skip
            inputs = dataclasses.replace(inputs, tags=(*inputs.tags, wrong))
        return step(inputs, t)

    loop.core.step = with_a_wrong_fix


def test_a_stream_of_rejected_fixes_is_said_once_then_at_most_once_a_second_with_a_count():
    loop = Loop(preset("default"), straight(0.4), seed=1)
    t0 = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW).t_s + 0.5
    _second_marker(loop, t0, t0 + 3.0)
    _landing(loop)
    rejected = loop.core.estimator.stats["rejected"]
    assert rejected > 80  # a wrong fix with every frame for 3 s, all rejected
    notes = [(t, n) for t, n in _notes(loop) if "rejected" in n]
    assert len(notes) <= 5  # before: one a frame, 90 in 3 s
    (t_first, first), *summaries = notes
    assert t_first == pytest.approx(t0, abs=0.05) and first.startswith("tag fix at")
    assert all(b - a >= 1.0 for (a, _), (b, _) in itertools.pairwise(notes))
    assert summaries and summaries[-1][0] < t0 + 3.0 + 1.05  # the last said within a second of the end
    counts = [int(n.split()[0]) for _, n in summaries]
    assert 1 + sum(counts) == rejected  # every rejection counted, none twice


# -- stale or inconsistent inputs -------------------------------------------------------------------


def _notes(loop: Loop) -> list[tuple[float, str]]:
    return [(o.t_s, o.note) for o in loop.log if o.note is not None]


def test_stale_ugv_telemetry_in_search_stops_the_chase_then_aborts_with_the_reason():
    p = preset("default")
    silent_from = 2.0
    loop = Loop(p, straight(0.4), visible=lambda t: False, ugv_silent=lambda t: t >= silent_from, seed=1)
    out = loop.run(30, until=lambda o: o.phase is Phase.ABORT)
    assert out.phase is Phase.ABORT
    abort = loop.core.transitions[-1]
    assert "UGV telemetry stale" in abort.reason
    stale_at = silent_from + p.ugv_stale_s
    assert abort.t_s == pytest.approx(stale_at + p.ugv_stale_timeout_s, abs=0.05)  # bounded, not 120 s
    chasing = [o for o in loop.log if o.t_s < silent_from]
    assert min(math.hypot(*o.vel_ned_m_s[:2]) for o in chasing) > 1.0  # it was approaching
    held = [o for o in loop.log if stale_at + 0.02 < o.t_s]
    assert all(math.hypot(*o.vel_ned_m_s[:2]) < 1e-6 for o in held)  # no chase of the last report
    assert all(abs(o.height_m - p.search_altitude_m) < 0.1 for o in held)  # at the search altitude
    (t_note, note), *more = _notes(loop)
    assert not more and t_note == pytest.approx(stale_at, abs=0.02) and "stale" in note and "hovering" in note


def test_ugv_telemetry_fresh_again_within_the_timeout_resumes_the_approach_and_lands():
    p = preset("default")
    loop = Loop(p, straight(0.4), ugv_silent=lambda t: 1.0 <= t < 3.0, seed=1)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1
    stopped = [o for o in loop.log if 1.0 + p.ugv_stale_s + 0.02 < o.t_s < 3.0]
    assert all(math.hypot(*o.vel_ned_m_s[:2]) < 1e-6 for o in stopped)
    assert math.hypot(*next(o for o in loop.log if o.t_s > 3.0).vel_ned_m_s[:2]) > 1.0  # the approach again
    notes = _notes(loop)
    assert [n for _, n in notes][1].endswith("resuming the approach") and len(notes) == 2


def test_stale_ugv_telemetry_after_the_tag_is_tracked_goes_on_by_vision_and_says_so_once():
    silent = [math.inf, math.inf]
    loop = Loop(preset("default"), straight(0.4), ugv_silent=lambda t: silent[0] <= t < silent[1], seed=1)
    start = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW)
    silent[:] = [start.t_s + 0.5, start.t_s + 4.0]  # most of the follow and descent without it
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1 and loop.core.retries == 0
    (t0, went), (t1, back) = _notes(loop)  # once when it goes stale, once when it is fresh again
    assert t0 == pytest.approx(silent[0] + 0.5, abs=0.02) and "going on by vision" in went
    assert t1 == pytest.approx(silent[1], abs=0.02) and "fresh again" in back


def test_a_stale_ugv_reports_velocity_is_not_fused():
    """The UGV stands still (its tag says so) while a report 0.6 s old claims 3 m/s: not folded in."""
    core = LandingCore(preset("default"))
    worst = 0.0
    for k in range(300):
        t = k * 0.01
        uav = UavState(t, (0.0, 0.0, -7.39), (0.0, 0.0, 0.0))
        ugv = UgvReport(t - 0.6, (0.0, 0.0, -0.39), (3.0, 0.0, 0.0))
        tags = (TagObservation(t, 16, (0.0, 0.0, 7.0), (0.0, 0.0, -0.39), 0.1, 60.0),) if k % 3 == 0 else ()
        out = core.step(LandingInputs(uav, ugv, tags), t)
        if t > 1.0 and out.estimate is not None:
            worst = max(worst, abs(out.estimate.vel_ne_m_s[0]))
    assert worst < 0.05


def _hold_still(p, down_m: float, seconds: float, vz: float = 0.0, landed: bool = False):
    """A core in TOUCHDOWN that has seen the deck (its tag) at -0.39 m down, the UAV still at down_m."""
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, -0.39 - down_m), (0.0, 0.0, -0.39), 0.1, 400.0)
    outs = []
    for k in range(round(seconds / 0.01) + 1):
        t = k * 0.01
        uav = UavState(t, (0.0, 0.0, down_m), (0.0, 0.0, vz), 0.0, landed)
        outs.append(core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t))
        if outs[-1].phase is not Phase.TOUCHDOWN:
            break
    return outs


def test_blind_on_the_deck_contact_survives_the_ekfs_vertical_errors():
    """On a car's roof at 10 m/s, blind (the camera at the roof sees no whole tag), PX4's EKF read
    0.08-0.13 m/s of sinking while the UAV stood and its height rose 0.13 m in 1.3 s: a threshold
    of 0.1 m/s and the clearance under contact_height_m by the EKF's height left two UAVs of 20
    in TOUCHDOWN till they slid off the roof. Half the commanded descent, and, the descent read
    then stopped, a clearance under touchdown_height_m + BLIND_CONTACT_MARGIN_M, find the contact."""
    p = preset("default")
    assert p.contact_speed_m_s == pytest.approx(p.touchdown_speed_m_s / 2)
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, 0.05), (0.0, 0.0, -0.39), 0.1, 400.0)  # 5 cm over the deck
    outs = []
    for k in range(300):
        t = k * 0.01
        down = -0.39 - 0.05 + min(0.3 * t, 0.05) - 0.1 * max(t - 0.17, 0.0)  # down, then the EKF rises
        vz = 0.3 if t < 0.17 else (0.16 if t < 1.2 else 0.12)  # standing: its vz reads a sinking
        uav = UavState(t, (0.0, 0.0, down), (0.0, 0.0, vz))
        outs.append(core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t))
        if outs[-1].phase is not Phase.TOUCHDOWN:
            break
    assert outs[-1].phase is Phase.DONE, [tr.reason for tr in core.transitions]
    assert 1.2 + p.contact_hold_s - 0.02 <= outs[-1].t_s < 1.2 + p.contact_hold_s + 0.05
    assert core._clearance(uav) > p.contact_height_m  # the EKF's height: over the deck by more
    assert "its descent read, then stopped" in core.transitions[-1].reason


def test_blind_a_hover_is_no_contact_even_with_px4s_landed_or_a_descent_read():
    """0.3 m up and blind, the EKF's vz reading 5 cm/s of sinking, for as long as TOUCHDOWN lasts:
    no contact, begun still, nor with PX4's land detector falsely saying landed, nor after the
    descent was read (the clearance by the EKF's height is over touchdown_height_m + margin)."""
    p = preset("default")
    seconds = p.done_timeout_s - 0.1
    assert all(o.phase is Phase.TOUCHDOWN for o in _hold_still(p, -0.69, seconds, vz=0.05))
    assert all(o.phase is Phase.TOUCHDOWN for o in _hold_still(p, -0.69, seconds, vz=0.05, landed=True))
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, 0.3), (0.0, 0.0, -0.39), 0.1, 400.0)
    for k in range(round(seconds / 0.01)):
        t = k * 0.01
        uav = UavState(t, (0.0, 0.0, -0.69), (0.0, 0.0, 0.3 if t < 0.5 else 0.05))  # read, then held
        out = core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t)
        assert out.phase is Phase.TOUCHDOWN, (t, [tr.reason for tr in core.transitions])


def test_blind_a_descent_stopped_on_the_ground_beside_the_deck_is_no_contact_with_it():
    """A UAV that slid off a slow UGV's edge and, blind, came down to the ground beside it (0.39 m
    under the deck by the EKF's height): no contact with the deck; PX4's Land ends it."""
    p = preset("default")
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, 0.05), (0.0, 0.0, -0.39), 0.1, 400.0)
    for k in range(round((p.done_timeout_s - 0.1) / 0.01)):
        t = k * 0.01
        uav = UavState(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.3 if t < 0.5 else 0.02))
        out = core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t)
        assert out.phase is Phase.TOUCHDOWN, (t, [tr.reason for tr in core.transitions])


def test_blind_a_descent_read_then_stopped_is_contact_at_once():
    """The EKF read the descent (in the phase or just before it), then it stopped: contact after
    contact_hold_s, not CONTACT_SETTLE_S."""
    p = preset("default")
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, 0.05), (0.0, 0.0, -0.39), 0.1, 400.0)
    for k in range(100):
        t = k * 0.01
        uav = UavState(t, (0.0, 0.0, -0.44 + min(0.3 * t, 0.05)), (0.0, 0.0, 0.3 if t < 0.17 else 0.05))
        out = core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t)
        if out.phase is not Phase.TOUCHDOWN:
            break
    assert out.phase is Phase.DONE and out.t_s <= 0.17 + p.contact_hold_s + 0.03, out.t_s
    assert out.t_s < CONTACT_SETTLE_S


def test_blind_a_touchdown_begun_slowly_is_no_contact_till_the_descent_had_time():
    """TOUCHDOWN begun from a hold, the tag lost: a slow velocity loop (time constant 1 s) is under
    half the commanded descent for 0.7 s, in the air. Not contact till CONTACT_SETTLE_S."""
    p = preset("default")
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    tag = TagObservation(0.0, 16, (0.0, 0.0, 0.06), (0.0, 0.0, -0.39), 0.1, 400.0)  # 6 cm up
    for k in range(200):  # a descent that never reads 0.8 of the touchdown's, then stands
        t = k * 0.01
        vz = 0.3 * (1 - math.exp(-t / 1.0)) if t < 0.7 else 0.02
        uav = UavState(t, (0.0, 0.0, -0.45 + 0.1 * min(t, 0.7) ** 2), (0.0, 0.0, vz))
        out = core.step(LandingInputs(uav, None, (tag,) if k == 0 else ()), t)
        if out.phase is not Phase.TOUCHDOWN:
            break
    assert out.phase is Phase.DONE, [tr.reason for tr in core.transitions]
    assert out.t_s == pytest.approx(CONTACT_SETTLE_S + p.contact_hold_s, abs=0.02)  # not at 0.7 + 0.3 s


def test_a_contact_speed_as_fast_as_the_touchdown_is_refused():
    with pytest.raises(ValueError, match=r"contact_speed_m_s .* must be at most half touchdown_speed_m_s"):
        preset("default", contact_speed_m_s=0.16)


def test_a_hover_above_the_deck_is_not_contact_but_sitting_on_it_is():
    p = preset("default")
    hovering = _hold_still(p, -0.39 - 0.3, 3.0)  # 0.3 m above the deck, vz = 0
    assert all(o.phase is Phase.TOUCHDOWN and o.request is Request.NONE for o in hovering)
    assert all(o.vel_ned_m_s[2] == p.touchdown_speed_m_s for o in hovering)  # it keeps pressing down
    sitting = _hold_still(p, -0.39 + 0.005, 3.0, vz=0.02)  # on the deck, the EKF's noise
    assert sitting[-1].phase is Phase.DONE and sitting[-1].vel_ned_m_s[2] == p.press_speed_m_s
    # begun still, blind: the stillness counts from CONTACT_SETTLE_S (its descent never seen)
    assert sitting[-1].t_s == pytest.approx(CONTACT_SETTLE_S + p.contact_hold_s, abs=0.02)
    assert "above it" in sitting[-1].transition.reason


def _on_deck(
    p, seconds: float, down=lambda t: -0.39, tilt_deg=0.0, landed=False, deck_vel=(2.0, 0.5, 0.0),
    vz=lambda t: 0.0, seen=lambda t: True,
):  # fmt: skip
    """A core in TOUCHDOWN over a deck driving at ``deck_vel`` (its top at -0.39 m), the UAV riding
    with it at down(t), its EKF reading vz(t), a fresh tag under it every tick while seen(t)."""
    core = LandingCore(p)
    core.phase = Phase.TOUCHDOWN
    outs = []
    for k in range(round(seconds / 0.01) + 1):
        t = k * 0.01
        n, e, d = deck_vel[0] * t, deck_vel[1] * t, down(t)
        tags = (TagObservation(t, 16, (0.0, 0.0, -0.39 - d), (n, e, -0.39), 0.1, 400.0),) if seen(t) else ()
        uav = UavState(t, (n, e, d), (*deck_vel[:2], vz(t)), 0.0, landed, tilt_deg)
        outs.append(core.step(LandingInputs(uav, UgvReport(t, (n, e, -0.39), deck_vel), tags), t))
    outs_with_core = _Outputs(outs)
    outs_with_core.core = core
    return outs_with_core


class _Outputs(list):
    core: LandingCore


def test_with_the_tag_in_view_contact_is_stillness_by_the_camera_not_by_the_ekf():
    p = preset("default")
    # standing on the deck, the EKF reading a sinking (PX4 SITL's, standing: 0.1-0.4 m/s)
    sinking = _on_deck(p, 1.0, vz=lambda t: 0.3)
    assert sinking[-1].phase is Phase.DONE and "by the tag" in sinking.core.transitions[0].reason
    # still descending through the last centimetres at 0.1 m/s, the EKF reading it still
    moving = _on_deck(p, 0.75, down=lambda t: -0.39 - 0.075 + 0.1 * t)
    assert all(o.phase is Phase.TOUCHDOWN for o in moving)


def test_on_the_deck_it_rides_with_it_pressing_down_and_disarms_once_px4_says_landed():
    p = preset("default")
    done = [o for o in _on_deck(p, 2.0) if o.phase is Phase.DONE]
    assert done and all(o.vel_ned_m_s == pytest.approx((2.0, 0.5, p.press_speed_m_s), abs=1e-3) for o in done)
    assert all(o.request is Request.NONE for o in done)  # PX4 not sure yet: no disarm asked of it
    landed = [o for o in _on_deck(p, 2.0, landed=True) if o.phase is Phase.DONE]
    assert landed and all(o.request is Request.DISARM for o in landed)  # every tick it holds


def test_a_forced_disarm_only_after_unbroken_contact_level_with_the_deck_and_never_when_off():
    p = preset("default")
    forced = [o.t_s for o in _on_deck(p, p.force_disarm_after_s + 1.0) if o.request is Request.FORCE_DISARM]
    assert forced and forced[0] == pytest.approx(p.force_disarm_after_s, abs=0.02)  # contact from t = 0
    tilted = _on_deck(p, p.force_disarm_after_s + 1.0, tilt_deg=15.0)
    assert not any(o.request is Request.FORCE_DISARM for o in tilted)
    never = _on_deck(preset("default", force_disarm_after_s=None), p.force_disarm_after_s + 1.0)
    assert not any(o.request is Request.FORCE_DISARM for o in never)

    def hops(t):  # on the deck, 0.1 m over it (no contact: over contact_height_m) from 2 to 2.5 s
        return -0.39 - (0.1 if 2.0 <= t < 2.5 else 0.0)

    outs = _on_deck(p, p.force_disarm_after_s + 3.5, down=hops)
    first = next(o.t_s for o in outs if o.request is Request.FORCE_DISARM)
    assert first == pytest.approx(2.5 + p.force_disarm_after_s, abs=0.02)  # counted from the new contact
    assert all(o.vel_ned_m_s[2] == p.touchdown_speed_m_s for o in outs if 2.05 <= o.t_s < 2.5)  # no press


def test_off_the_deck_again_it_is_touchdown_again_and_off_its_edge_an_abort_straight_up():
    p = preset("default")
    bounce = _on_deck(p, 1.0, down=lambda t: -0.39 - (0.2 if t > 0.5 else 0.0), landed=True)
    assert bounce[-1].phase is Phase.TOUCHDOWN and bounce[-1].request is Request.NONE  # PX4's landed or not
    assert bounce[-1].vel_ned_m_s[2] == p.touchdown_speed_m_s  # no press
    assert any("off the deck again" in tr.reason for tr in bounce.core.transitions)

    # over its edge: falling, the tag out of view, PX4 still saying landed
    def falls(t):
        return 1.2 if t > 0.5 else 0.6  # its EKF reading a sinking before it: no fall

    slid = _on_deck(p, 1.0, down=lambda t: -0.39 + max(t - 0.5, 0.0) * 1.2, vz=falls, landed=True,
                    seen=lambda t: t <= 0.5)  # fmt: skip
    off = next(tr for tr in slid.core.transitions if "edge" in tr.reason)
    assert (off.old, off.new) == (Phase.DONE, Phase.ABORT)
    after = [o for o in slid if o.t_s >= off.t_s]
    assert all(math.hypot(*o.vel_ned_m_s[:2]) < 1e-6 and o.vel_ned_m_s[2] < 0 for o in after)  # straight up
    assert not any(o.request in (Request.DISARM, Request.FORCE_DISARM) for o in after)


def test_the_press_only_at_the_deck_and_no_forced_disarm_on_a_stale_tag():
    p = preset("default")
    # in contact by the tag (0.06 m: under contact_height_m, over PRESS_CLEARANCE_M): no press
    near = [o for o in _on_deck(p, 1.0, down=lambda t: -0.39 - 0.06) if o.phase is Phase.DONE]
    assert near and all(o.vel_ned_m_s[2] == p.touchdown_speed_m_s for o in near)
    # at the deck, the tag seen for the first second only: pressed, never forced
    blind = _on_deck(p, p.force_disarm_after_s + 2.0, seen=lambda t: t < 1.0)
    assert blind[-1].phase is Phase.DONE and blind[-1].vel_ned_m_s[2] == p.press_speed_m_s
    assert not any(o.request is Request.FORCE_DISARM for o in blind)


def test_px4s_landed_is_contact_unless_the_tag_puts_the_uav_in_the_air():
    p = preset("default")
    on_deck = _hold_still(p, -0.39, 1.0, landed=True)
    assert on_deck[0].phase is Phase.DONE and "PX4 reports it landed" in on_deck[0].transition.reason
    # PX4's land detector says landed in a hover (its conditions: MulticopterLandDetector.cpp)
    false_landed = _hold_still(p, -0.39 - 0.3, 3.0, vz=0.0, landed=True)
    assert all(o.phase is Phase.TOUCHDOWN for o in false_landed)


def test_the_rest_height_of_the_reference_point_is_not_height_above_the_deck():
    p = preset("default", rest_height_m=0.15)  # an airframe whose local position is 0.15 m above its feet
    assert _hold_still(p, -0.39 - 0.15, 2.0, vz=0.01)[-1].phase is Phase.DONE
    assert _hold_still(p, -0.39 - 0.45, 3.0)[-1].phase is Phase.TOUCHDOWN


def _drifting_yaw(loop: Loop, yaw0_rad: float, drift_rad_s: float) -> None:
    """The UAV's measured yaw drifts (the loop's kinematic UAV has none of its own)."""
    step = loop.core.step

    def drifting(inputs: LandingInputs, t_s: float):
        uav = dataclasses.replace(inputs.uav, yaw_rad=yaw0_rad + drift_rad_s * t_s)
        return step(dataclasses.replace(inputs, uav=uav), t_s)

    loop.core.step = drifting


def test_the_yaw_at_the_land_command_is_held_while_the_measured_yaw_drifts():
    loop = Loop(preset("default"), straight(0.4), seed=3)
    _drifting_yaw(loop, 0.4, 0.05)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and out.t_s > 10.0  # the measured yaw drifted by more than 0.5 rad
    assert {o.yaw_rad for o in loop.log} == {0.4}


@pytest.mark.parametrize("speed", [0.0, 1.0])
def test_ugv_heading_mode_turns_to_the_ugvs_course_at_a_bounded_rate(speed):
    p = preset("default", yaw_mode="ugv_heading")
    course = 1.2
    loop = Loop(p, straight(speed, course), seed=3)
    _drifting_yaw(loop, -0.3, 0.05)
    out = loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert out.phase is Phase.DONE and loop.touchdown_error_m < 0.1
    yaws = [o.yaw_rad for o in loop.log]
    assert max(abs(b - a) for a, b in itertools.pairwise(yaws)) <= p.yaw_rate_max_rad_s * 0.01 + 1e-9
    if speed == 0.0:  # a UGV standing still has no course: the yaw of the land command, held
        assert set(yaws) == {-0.3}
    else:
        turn_s = (course + 0.3) / p.yaw_rate_max_rad_s
        assert all(o.yaw_rad == pytest.approx(course, abs=0.05) for o in loop.log if o.t_s > turn_s + 1.0)


def test_the_live_status_prints_a_note_as_it_happens():
    lines: list[str] = []
    status = LiveStatus(lines.append)
    loop = Loop(preset("default"), straight(0.4), visible=lambda t: False, ugv_silent=lambda t: t >= 1.0)
    loop.run(3.0)
    for out in loop.log:
        status(out, None)
    noted = [line for line in lines if "UGV telemetry stale" in line]
    assert len(noted) == 1 and noted[0].startswith("[    1.") and "] search: UGV telemetry stale" in noted[0]


@pytest.mark.parametrize("stall", ["none", "spanning", "from"])
@pytest.mark.parametrize("along_m", [0.6, -0.6])
def test_a_frame_jump_along_the_flight_at_2_5_m_s_is_followed(along_m, stall):
    """An EKF reset purely along the direction of flight looks like a late (or early) state at first:
    a candidate, flown by where the states before it put the UAV, and followed once the states after
    it keep it (a late state comes back). Before: never detected within |v| x 0.25 s = 0.62 m, the
    command stepped 1.25-1.5 m/s in one tick."""
    loop = Loop(preset("default"), straight(2.5), seed=1, uav_stalls=_stalls(1, 0.0, 60.0))
    t_jump = loop.run(60, until=lambda o: o.phase is Phase.FOLLOW).t_s + 0.5
    loop.uav_stalls = [s for s in loop.uav_stalls if not t_jump - 0.4 < s[0] < t_jump + 0.5]
    if stall != "none":
        loop.uav_stalls.append((round(t_jump - (0.1 if stall == "spanning" else 0.0), 2), 0.15))
    loop.frame_jumps.append((t_jump - 0.005, (along_m, 0.0, 0.0)))
    _landing(loop)
    (t_noted, noted), *_ = _jump_notes(loop)
    seen_at = {"none": t_jump, "spanning": t_jump + 0.06, "from": t_jump + 0.15}[stall]
    assert seen_at - 0.011 < t_noted < seen_at + 0.031 and "jumped" in noted  # at most 2 states later
    ((_, *jump),) = loop.core._jumps
    assert jump == pytest.approx((along_m, 0.0, 0.0), abs=0.02)
    step = _max_command_step(loop, t_jump - 0.05, t_jump + 0.45, horizontal=True)
    # from the jump: its first state, 0.15 s late, is not told from a late state (nor its pose in the
    # tags' local positions; +0.6: 0.6 - 0.37 m off, under frame_jump_m): 0.50-0.67 m/s; otherwise as
    # with no jump (0.06 m/s)
    assert step < (0.7 if stall == "from" else 0.1)


def _blind_brake(**overrides) -> Loop:
    """The tag out of sight in the last centimetres while the UGV brakes hard (1 m/s to 0 at 3 m/s^2):
    the blind segment flies on an estimate that no longer holds."""
    ugv = Braking(1.0, 3.0)
    loop = Loop(preset("default", **overrides), ugv, seed=1)
    loop.run(90, until=descending_below(0.3))
    ugv.t_brake_s = loop.t
    loop.visible = lambda t: t > ugv.t_brake_s + 1.5  # hidden for 1.5 s from the brake
    loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    return loop


OFF = {"blind_velocity_mismatch_m_s": 1e9, "ugv_manoeuvre_accel_m_s2": 1e9}  # both checks off


@pytest.mark.parametrize(
    "check, said",
    [("blind_velocity_mismatch_m_s", "off the estimate"), ("ugv_manoeuvre_accel_m_s2", "the UGV manoeuvres")],
)
def test_blind_in_the_last_centimetres_a_braking_ugv_is_not_landed_on_blind(check, said):
    """The UGV's own velocity reports contradict the estimate flown blind (a velocity off it, or a
    manoeuvre: either check alone): go around, instead of landing where the estimate says."""
    blind = _blind_brake(**OFF)  # both off: lands on the stale estimate
    assert blind.touchdown_error_m > 0.15, blind.touchdown_error_m
    loop = _blind_brake(**{k: v for k, v in OFF.items() if k != check})
    reasons = [tr.reason for tr in loop.core.transitions]
    assert any(said in r for r in reasons), reasons
    assert loop.core.phase is Phase.DONE and loop.touchdown_error_m < 0.1, (loop.touchdown_error_m, reasons)


def test_a_ugv_that_brakes_under_the_last_centimetres_is_gone_around_even_with_the_tag_in_view():
    """Vision lags a brake by a second and the touchdown is flown blind: a manoeuvre the UGV reports
    below blind_height_m sends the UAV around while the tag is still seen."""
    ugv = Braking(1.0, 1.0)
    loop = Loop(preset("default"), ugv, seed=1)
    loop.run(90, until=descending_below(0.6))
    ugv.t_brake_s = loop.t
    loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    (go_around,) = [tr for tr in loop.core.transitions if "the UGV manoeuvres" in tr.reason]
    assert go_around.t_s < ugv.t_brake_s + 0.45, (go_around.t_s, ugv.t_brake_s)  # the slope over 0.6 s
    assert go_around.new is Phase.REACQUIRE
    assert loop.core.phase is Phase.DONE and loop.touchdown_error_m < 0.1, loop.touchdown_error_m


def _touchdown_brake(stale_ugv: bool = False) -> tuple[Loop, Braking]:
    ugv = Braking(1.0, 3.0)
    loop = Loop(preset("default", touchdown_speed_m_s=0.1, contact_speed_m_s=0.05), ugv, seed=1)
    loop.run(90, until=lambda o: o.phase is Phase.TOUCHDOWN)
    ugv.t_brake_s = loop.t
    loop.visible = lambda t: False
    if stale_ugv:
        loop.ugv_silent = lambda t: True  # its last report repeats, going stale
    loop.run(2.0)
    return loop, ugv


def test_in_the_touchdown_the_deck_is_followed_on_the_ugvs_own_velocity_while_it_is_fresh():
    """The last centimetres, blind: the estimate lags a brake, the UGV's own report does not. With
    the report stale the estimate is all there is."""
    for stale, off in ((False, False), (True, True)):
        loop, ugv = _touchdown_brake(stale)
        late = [o for o in loop.log if o.phase is Phase.TOUCHDOWN and o.t_s > ugv.t_brake_s + 0.3]
        assert late, "the touchdown ended too soon for the test"
        o = late[-1]
        true_vn = ugv(o.t_s)[1][0]
        assert bool(abs(o.vel_ned_m_s[0] - true_vn) > 0.3) == off, (stale, o.vel_ned_m_s, true_vn)


def test_a_uav_that_drifts_off_its_setpoints_in_a_fast_descent_is_centred_before_the_last_metre():
    """PX4 SITL's quadrotor drifts 0.2-0.5 m/s off its horizontal setpoints in a 1.5 m/s descent: the
    error then stands at drift / kp (0.2 m at 0.5 m/s) into the last metre, and it lands 15 cm off.
    The cone (the error allowed shrinks with the height) pauses the descent till the PID has centred
    it."""

    def land(cone):
        loop = Loop(
            preset("default", descent_cone_per_m=cone), straight(0.4), seed=1, descent_drift_m_s=(0.0, -0.5)
        )
        loop.run(90, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
        return loop

    without, with_cone = land(0.0), land(0.1)
    assert without.core.phase is Phase.DONE and without.touchdown_error_m > 0.12, without.touchdown_error_m
    assert with_cone.core.phase is Phase.DONE and with_cone.touchdown_error_m < 0.05, (
        with_cone.touchdown_error_m
    )


def test_a_contradiction_that_persists_ends_in_an_abort_and_a_hold_never_a_loop_of_go_arounds():
    """The UGV's reports keep contradicting the estimate (0.5 m/s apart): each go-around climbs till
    the contradiction has cleared, which it never does; then ABORT, a hover at the search altitude
    and Hold, not a landing on an estimate its own UGV says is wrong."""
    ugv = straight(0.4)

    def liar(t):
        pos, (vn, ve) = ugv(t)
        return pos, (vn + 0.5, ve)

    loop = Loop(preset("default", ugv_velocity_sigma_m_s=100.0), ugv, seed=1)
    loop.run(90, until=descending_below(0.3))
    loop.ugv = liar  # the reports only: the tag still shows the truth
    out = loop.run(120, until=lambda o: o.request is Request.HOLD)
    said = [tr.reason for tr in loop.core.transitions]
    assert out.request is Request.HOLD and loop.core.phase is Phase.ABORT, said
    assert not loop.landed
    assert sum("re-acquiring" in r for r in said) == 1, said  # one go-around, climbing on


def test_one_noisy_ugv_report_is_no_contradiction_but_its_window_is():
    """In the blind segment a single report 0.4 m/s off (GPS velocity noise: at 100 Hz, 5 cm/s
    reports reach 0.3 m/s off every few seconds) is no reason to go around: the line fitted to the
    window is what is held against the estimate. Its reports staying 0.4 m/s off are."""

    def land(spike_s: float):
        ugv = straight(0.4)
        loop = Loop(preset("default", ugv_velocity_sigma_m_s=100.0), ugv, seed=1)
        loop.run(90, until=descending_below(0.3))
        t0 = loop.t

        def noisy(t):
            pos, (vn, ve) = ugv(t)
            return pos, (vn + (0.4 if t0 <= t < t0 + spike_s else 0.0), ve)

        loop.ugv = noisy
        loop.run(30, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT, Phase.REACQUIRE))
        return loop

    once = land(0.005)  # one report
    assert once.core.phase is Phase.DONE, [tr.reason for tr in once.core.transitions]
    assert not any("off the estimate" in tr.reason for tr in once.core.transitions)
    held = land(30.0)
    assert held.core.phase is Phase.REACQUIRE, [tr.reason for tr in held.core.transitions]


def test_in_the_blind_segment_reports_drifting_off_the_estimate_are_caught_as_they_cross():
    """The UGV's reports drift off the estimate at 0.3 m/s^2, under the manoeuvre threshold: the
    line fitted to the window is held against the estimate, so the go-around comes as the drift
    crosses blind_velocity_mismatch_m_s (the window's mean would lag it by 0.3 s, 9 cm/s)."""
    ugv = straight(0.4)
    p = preset("default", ugv_velocity_sigma_m_s=100.0)
    clean = Loop(p, ugv, seed=1)
    clean.run(90, until=descending_below(0.3))
    t0 = clean.t - 0.9  # when that flight reaches 0.3 m, the drift began 0.9 s before (0.27 m/s)

    def drifting(t):
        pos, (vn, ve) = ugv(t)
        return pos, (vn + 0.3 * max(t - t0, 0.0), ve)

    loop = Loop(p, drifting, seed=1)
    loop.run(90, until=lambda o: o.phase is Phase.REACQUIRE or o.phase is Phase.TOUCHDOWN)
    go = loop.core.transitions[-1]
    assert go.new is Phase.REACQUIRE and "off the estimate" in go.reason, go
    crossed = t0 + p.blind_velocity_mismatch_m_s / 0.3
    assert crossed - 0.05 < go.t_s < crossed + 0.2, (go.t_s, crossed)


def test_noisy_ugv_reports_at_5_hz_are_no_contradiction_of_the_estimate():
    """A 5 Hz GPS whose velocity is 0.15 m/s noisy: the line fitted at the end of a window of three
    or four reports is nearly as noisy as one report, so a contradiction must last two reports
    (without that, 6 of these 20 landings went around on it). The manoeuvre detector's own
    thresholds are not scaled for such reports: 12 of the 20 went around on a "manoeuvre"."""
    rng = np.random.default_rng(7)
    went_around = 0
    for seed in range(1, 21):
        ugv = straight(0.4)
        noise = {}

        def noisy(t, ugv=ugv, noise=noise):
            k = round(t * 5)  # one report per 0.2 s, its noise drawn once
            if k not in noise:
                noise[k] = rng.normal(0.0, 0.15, 2)
            pos, (vn, ve) = ugv(t)
            return pos, (vn + noise[k][0], ve + noise[k][1])

        loop = Loop(preset("default", ugv_velocity_sigma_m_s=100.0), noisy, seed=seed)
        loop.ugv_silent = lambda t: round(t * 100) % 20 != 0  # a new report every 0.2 s
        loop.run(90, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
        went_around += any("off the estimate" in tr.reason for tr in loop.core.transitions)
    assert went_around == 0


def test_a_paused_descent_holds_its_height_against_a_drifting_uav():
    """PX4 SITL's EKF drifts 0.1-0.2 m/s vertically near the ground: a pause that only asked for
    vz = 0 climbed from 0.3 m to 1.9 m in 10 s there. The pause holds the height it paused at."""
    loop = Loop(
        preset("default", descent_pause_error_m=0.001), straight(0.4), seed=1, vertical_drift_m_s=-0.15
    )
    loop.run(90, until=lambda o: o.phase is Phase.DESCEND)
    paused = loop.run(1.0).height_m
    heights = [loop.run(0.5).height_m for _ in range(10)]  # 5 s more: 0.75 m of drift unheld
    assert loop.core.phase is Phase.DESCEND
    # held by a P law: 0.15 m/s of drift stands it 0.1-0.25 m off; unheld it drifts 0.75 m
    assert max(abs(h - paused) for h in heights) < 0.3, (paused, heights)


def _deck_slides_away(monkeypatch, cap_m_s: float) -> float:
    """The largest horizontal command off the deck's velocity once the deck has slid 2 m aside
    mid-touchdown, the marker still in view (a wide lens) and re-tracked there."""
    monkeypatch.setattr("offboard_lander.landing.core.TOUCHDOWN_CORRECTION_MAX_M_S", cap_m_s)
    monkeypatch.setattr("landing_loop.VIEW_HALF_ANGLE_RAD", math.radians(89.0))
    ugv = straight(0.4)
    p = preset("default", touchdown_speed_m_s=0.05, contact_speed_m_s=0.025, done_timeout_s=30.0)
    loop = Loop(p, ugv, seed=1)
    loop.run(90, until=lambda o: o.phase is Phase.TOUCHDOWN)
    t_slide = loop.t

    def slid(t):
        (n, e), v = ugv(t)
        return (n, e + 2.0), v

    loop.ugv = slid
    loop.run(1.5)
    outs = [o for o in loop.log if o.t_s > t_slide and o.phase is Phase.TOUCHDOWN]
    assert outs, "the touchdown ended too soon for the test"
    return max(math.hypot(o.vel_ned_m_s[0] - 0.4, o.vel_ned_m_s[1]) for o in outs)


def test_a_touchdown_never_dashes_after_a_deck_that_slid_away(monkeypatch):
    assert _deck_slides_away(monkeypatch, 100.0) > 2.0  # uncapped: kp x 2 m, up to the 5 m/s clamp
    assert _deck_slides_away(monkeypatch, 1.0) <= 1.0 + 1e-6


def _paused_low_then_blind(params):
    """Descending through 0.5 m, the deck darts aside (0.5 m/s east, its own reports gone quiet): the
    error leaves the cone and the descent pauses; the UAV sinks on below the blind height before
    the pause holds it, and there the tag is lost."""
    ugv = straight(0.4)
    loop = Loop(params, ugv, seed=1)
    loop.run(90, until=descending_below(0.5))
    t0 = loop.t

    def darting(t):
        (n, e), (vn, ve) = ugv(t)
        return (n, e + 0.5 * max(t - t0, 0.0)), (vn, ve + 0.5)

    loop.ugv, loop.ugv_silent = darting, (lambda t: True)

    def paused_low(o):
        return o.phase is Phase.DESCEND and o.vel_ned_m_s[2] < 0.2 and o.height_m < params.blind_height_m

    out = loop.run(1.0, until=paused_low)
    assert paused_low(out), f"not paused below the blind height: {out.phase} {out.height_m} {out.vel_ned_m_s}"
    loop.visible = lambda t: False
    start = len(loop.log)
    loop.run(4.0, until=lambda o: o.phase is not Phase.DESCEND)
    return loop, loop.log[start:]


def test_a_descent_paused_outside_the_cone_does_not_go_down_blind_when_the_tag_goes():
    """Below blind_height_m the last centimetres may go on without the tag, but not from a pause: the
    error that paused it was outside the cone. It holds, and goes around once blind too long."""
    # (its velocity-mismatch check off: the rule under test alone)
    loop, after = _paused_low_then_blind(preset("default", blind_velocity_mismatch_m_s=100.0))
    blind = [o for o in after if o.phase is Phase.DESCEND]
    assert blind and max(o.vel_ned_m_s[2] for o in blind) <= 0.0, max(o.vel_ned_m_s[2] for o in blind)
    assert not loop.landed and Phase.TOUCHDOWN not in loop.phases()
    assert after[-1].phase is Phase.REACQUIRE, [tr.reason for tr in loop.core.transitions]


def test_a_descent_that_stays_out_of_the_cone_goes_around_not_hovers_to_the_timeout():
    """Held outside the cone (a UAV that cannot be centred: here, any error is too much) the descent
    goes around after descent_pause_max_s instead of hovering over the deck till the descend
    timeout aborts it."""
    loop = Loop(
        preset("default", descent_pause_error_m=0.001, descent_pause_max_s=3.0), straight(0.4), seed=1
    )
    loop.run(90, until=lambda o: o.phase is Phase.DESCEND)
    loop.run(10, until=lambda o: o.phase is not Phase.DESCEND)
    trs = loop.core.transitions
    around = next((tr for tr in trs if tr.new is Phase.REACQUIRE), None)
    assert around is not None and "cone" in around.reason, [tr.reason for tr in trs]
    entered = next(tr.t_s for tr in trs if tr.new is Phase.DESCEND)
    assert 3.0 <= around.t_s - entered < 4.0


def test_the_paper_preset_descends_regardless_of_the_error():
    p = preset("paper")
    assert p.descent_cone_per_m == 0.0 and p.descent_pause_error_m >= 100.0


def test_a_fix_that_may_not_start_a_track_joins_one_but_never_starts_or_restarts_it():
    kf = KalmanTracker(0.25, 0.02, 0.1, 5, 1.0, 13.82, 5, 0.2, 0.5)
    assert kf.update(0.0, 5.0, 5.0, may_start=False).value == "rejected" and kf.t is None
    for i in range(10):
        kf.update(0.1 * i, 0.04 * i, 0.0)  # a track at 0.4 m/s north
    assert kf.update(1.0, 0.4, 0.0, may_start=False).value == "fused"
    for i in range(10):  # off it, far: rejected every time, never a new track from them
        assert kf.update(1.1 + 0.1 * i, 6.0, 6.0, may_start=False).value == "rejected"
    assert abs(kf.pn) < 1.0
    results = [kf.update(2.2 + 0.1 * i, 6.0, 6.0).value for i in range(5)]  # as may-start: the 5th restarts
    assert results[-1] == "reinit" and kf.pn == pytest.approx(6.0, abs=0.1)


@pytest.mark.parametrize("where", [(-8.0, 17.0), (4.0, 3.0)])
def test_a_second_marker_with_the_tags_id_on_the_ground_is_never_chased(where):
    """One under the UAV's start (seen before the deck) and one beside the UGV's track: fixes far from
    the UGV's reported deck start no track; the landing ends on the deck. With the gate off, the
    marker seen first is chased."""
    loop = Loop(preset("default"), straight(0.4), seed=1, false_markers=[where])
    loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert loop.core.estimator.stats["rejected"] > 0
    assert [o for o in loop.log if o.note and "no new track from it" in o.note]
    if where == (-8.0, 17.0):
        chased = Loop(preset("default", acquire_gate_m=1e6), straight(0.4), seed=1, false_markers=[where])
        chased.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
        assert not (chased.log[-1].phase is Phase.DONE and getattr(chased, "touchdown_error_m", 9) < 0.1)


def test_a_marker_lying_still_near_a_moving_ugv_is_dropped_once_its_velocity_disagrees():
    """Within the acquisition gate of the UGV's GPS and seen first (on the UAV's way in): its track
    starts, converges at about 0 m/s while the UGV reports 0.4, and is dropped; the landing ends on
    the deck. With the check off, the landing chases it (and aborts)."""
    where = [(2.0, 3.0)]
    loop = Loop(preset("default"), straight(0.4), seed=1, false_markers=where)
    loop.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1
    assert any("not its deck" in tr.reason for tr in loop.core.transitions)
    off = preset("default", track_velocity_mismatch_m_s=1e6)
    chased = Loop(off, straight(0.4), seed=1, false_markers=where)
    chased.run(150, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert not (chased.log[-1].phase is Phase.DONE and getattr(chased, "touchdown_error_m", 9) < 0.1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_it_never_descends_without_a_fresh_tag_fix_above_the_blind_segment(seed):
    """The tag comes and goes (dropouts of 0.1-1.5 s): every command to go down above
    blind_height_m is given with a fresh fix; below it, for at most blind_max_s."""
    rng = np.random.default_rng(seed)
    gaps = [(t, t + rng.uniform(0.1, 1.5)) for t in np.cumsum(rng.uniform(0.5, 3.0, 60))]
    loop = Loop(
        preset("default"), straight(0.4), seed=seed, visible=lambda t: not any(a <= t < b for a, b in gaps)
    )
    loop.run(200, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    p = loop.core.p
    down = [o for o in loop.log if o.vel_ned_m_s[2] > 0.02 and o.phase is not Phase.DONE]
    assert down, "it never descended"
    high = [o for o in down if o.height_m is None or o.height_m > p.blind_height_m]
    assert all(o.tag_fresh for o in high), [(o.t_s, o.phase, o.height_m) for o in high if not o.tag_fresh][:5]
    blind = [
        o.t_s for o in down if not o.tag_fresh and o.height_m is not None and o.height_m <= p.blind_height_m
    ]
    runs = np.split(np.array(blind), np.where(np.diff(blind) > 0.015)[0] + 1) if blind else []
    assert all(r[-1] - r[0] <= p.blind_max_s + 0.02 for r in runs)


def test_a_ugv_gps_jump_in_search_is_a_bounded_detour_and_once_tracked_changes_nothing():
    jump = (5.0, 0.0)

    def fly(loop: Loop) -> list[np.ndarray]:
        path = []

        def watch(o):
            path.append(loop.uav_pos[:2].copy())
            return o.phase in (Phase.DONE, Phase.ABORT)

        loop.run(150, until=watch)
        return path

    search = Loop(preset("default"), straight(0.4), seed=1, gps_jumps=[(1.0, 4.0, jump)])
    plain = Loop(preset("default"), straight(0.4), seed=1)
    detour = [np.hypot(*(a - b)) for a, b in zip(fly(search), fly(plain), strict=False)]
    assert search.log[-1].phase is Phase.DONE and search.touchdown_error_m < 0.1
    assert (
        search.core.transitions[0].new is Phase.ESTIMATE and search.core.transitions[0].t_s > 4.0
    )  # in SEARCH
    assert 0.5 < max(detour) < math.hypot(*jump) + 0.5  # towards the jumped report, no farther than it

    def jumped(loop: Loop, t_s: float) -> None:
        loop.gps_jumps.append((t_s, t_s + 3.0, jump))

    tracked, t_jump = _follow_then(preset("default"), jumped)
    assert tracked.log[-1].phase is Phase.DONE and tracked.touchdown_error_m < 0.1
    assert _max_command_step(tracked, t_jump - 0.05, t_jump + 3.0, horizontal=True) < 0.15  # no dash


def test_pushed_out_of_the_descent_cone_it_stops_going_down_at_once_and_climbs_if_it_stays_out():
    """A push 0.75 m off the deck at 1.5 m: while the error it sees is out of the cone no command goes
    down, and it climbs till it is back inside; held out longer than descent_pause_max_s
    (a wind it cannot beat), the descent is given up upward: it climbs back to the follow altitude
    before it follows again."""
    loop = Loop(preset("default"), straight(0.4), seed=1)
    loop.run(90, until=descending_below(1.5))
    loop.vel[1] += 2.5  # a gust's kick: 2.5 m/s east, decaying in tau (0.3 s): 0.75 m
    t_push, h_push = loop.t, loop.log[-1].height_m
    out = loop.run(20, until=lambda o: o.t_s > t_push + 0.1 and math.hypot(*o.error_ne_m) < 0.1)
    p = loop.core.p

    def cone_m(h: float) -> float:
        return min(p.descent_pause_error_m, max(p.descent_cone_floor_m, p.descent_cone_per_m * h))

    after = [o for o in loop.log if t_push <= o.t_s < out.t_s]
    outside = [o for o in after if math.hypot(*o.error_ne_m) > cone_m(o.height_m) + 0.01]
    assert outside and all(o.vel_ned_m_s[2] <= 0.05 for o in outside)  # not down while it sees itself out
    # it sinks on only for the fix's latency and the vertical lag (0.1 s + tau at its descent speed)
    assert min(o.height_m for o in after) > h_push - 0.6
    loop.run(90, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1

    held = Loop(preset("default"), straight(0.4), seed=1)
    held.run(90, until=descending_below(1.5))

    def windy(o):  # from here a 1.6 m/s wind it cannot beat (its velocity loop loses 1.6 m/s east)
        held.vel[1] += 1.6 * DT / held.tau_s
        return o.phase is Phase.REACQUIRE

    h_out = held.log[-1].height_m
    out = held.run(30, until=windy)
    said = [tr.reason for tr in held.core.transitions]
    assert out.phase is Phase.REACQUIRE and "not back in the descent's cone" in said[-1], said
    assert out.height_m > h_out + 0.5  # out of the cone it climbed, not held its height
    back = held.run(30, until=lambda o: o.phase is not Phase.REACQUIRE)
    assert back.height_m > held.core.p.follow_altitude_m - 0.25  # up, then FOLLOW


@pytest.mark.parametrize("max_retries", [3, 0])
def test_a_descent_not_down_within_its_timeout_goes_around_once_then_aborts(max_retries):
    """In and out of the cone (a wind the PID holds at the cone's edge), each return inside long
    enough to restart the pause clock (here: a pause time it never reaches): the descent is not down
    within descend_timeout_s. It goes around, up to the follow altitude, with one of max_retries,
    once; the second such descent aborts (with no retries left, the first)."""
    p = preset("default", descent_pause_max_s=1000.0, descend_timeout_s=12.0, max_retries=max_retries)
    loop = Loop(p, straight(0.4), seed=1)

    def windy(o):
        if o.phase is Phase.DESCEND:
            loop.vel[1] += 1.0 * DT / loop.tau_s  # the 1 m/s wind of the test below, while descending
        return o.phase in (Phase.ABORT, Phase.TOUCHDOWN)

    loop.run(150, until=windy)
    ends = [tr for tr in loop.core.transitions if tr.old is Phase.DESCEND]
    starts = [tr for tr in loop.core.transitions if tr.new is Phase.DESCEND]
    assert all("not down within the descend timeout" in tr.reason for tr in ends), ends
    for start, end in zip(starts, ends, strict=True):  # each descent its own timeout, not sooner
        assert p.descend_timeout_s <= end.t_s - start.t_s < p.descend_timeout_s + p.blind_max_s + 0.1
        downs = [o for o in loop.log if start.t_s < o.t_s < end.t_s and o.vel_ned_m_s[2] > 0.1]
        ups = [o for o in loop.log if start.t_s < o.t_s < end.t_s and o.vel_ned_m_s[2] < -0.1]
        assert len(downs) > 10 and len(ups) > 10, (len(downs), len(ups))  # it rode the cone's edge
    if max_retries:
        assert [tr.new for tr in ends] == [Phase.REACQUIRE, Phase.ABORT], ends
        assert "the second time" in ends[-1].reason and loop.core.retries == 1
        between = [tr.new for tr in loop.core.transitions if ends[0].t_s <= tr.t_s <= starts[1].t_s]
        assert between == [Phase.REACQUIRE, Phase.FOLLOW, Phase.DESCEND], between
        climbed = max(o.height_m for o in loop.log if ends[0].t_s <= o.t_s <= starts[1].t_s)
        assert climbed > p.follow_altitude_m - 0.25  # up to the follow altitude before it followed
    else:
        assert [tr.new for tr in ends] == [Phase.ABORT] and "re-acquisitions used up" in ends[0].reason


def test_a_descent_riding_the_cones_edge_goes_around_within_the_pause_time():
    """A 1 m/s wind the PID holds 0.2 m off (P 0.5 m/s at 0.2 m, the I term at its 0.5 m/s limit):
    the cone holds 0.2 m at 1.33 m, so the UAV climbs out of it there and sinks back in, again and
    again. Brief returns inside the cone do not restart the clock: it goes around once it has been
    out (or only just in) for descent_pause_max_s, not at the descend timeout."""
    loop = Loop(preset("default"), straight(0.4), seed=1)
    loop.run(90, until=descending_below(2.5))
    t0 = loop.t

    def windy(o):
        loop.vel[1] += 1.0 * DT / loop.tau_s
        return o.phase is not Phase.DESCEND

    out = loop.run(40, until=windy)
    said = [tr.reason for tr in loop.core.transitions]
    p = loop.core.p
    assert out.phase is Phase.REACQUIRE and "not back in the descent's cone" in said[-1], said
    assert out.t_s - t0 < p.descent_pause_max_s + 4.0, out.t_s - t0  # not the 30 s descend timeout
    descend = [o for o in loop.log if o.t_s >= t0 and o.phase is Phase.DESCEND]
    first_out = next(i for i, o in enumerate(descend) if o.vel_ned_m_s[2] < 0.0)
    downs = sum(o.vel_ned_m_s[2] > 0.1 for o in descend[first_out:])
    assert downs > 10, downs  # it rode the edge: back inside (down again) after it first left the cone


def test_out_of_the_cone_low_over_the_deck_the_descent_climbs_till_the_cone_holds_the_error():
    """Kicked 0.28 m off at 0.6 m (the cone holds 0.09 m there): no command goes down while it is out,
    the command climbs (towards 1.9 m, where the cone holds 0.28 m) and the UAV rises till it is
    back inside; then it lands."""
    loop = Loop(preset("default"), straight(0.4), seed=1)
    loop.run(90, until=descending_below(0.6))
    loop.vel[1] += 2.0  # 2 m/s east, decaying in tau (0.3 s)
    t_push = loop.t
    loop.run(20, until=lambda o: o.t_s > t_push + 0.3 and math.hypot(*o.error_ne_m) < 0.05)
    p = loop.core.p
    after = [o for o in loop.log if o.t_s >= t_push]
    cone = [max(p.descent_cone_floor_m, p.descent_cone_per_m * o.height_m) for o in after]
    outside = [o for o, c in zip(after, cone, strict=True) if math.hypot(*o.error_ne_m) > c + 0.02]
    assert outside and all(o.vel_ned_m_s[2] <= 0.0 for o in outside)
    assert min(o.vel_ned_m_s[2] for o in outside) < -0.1  # upward, not a hold
    lowest = min(o.height_m for o in outside)
    assert outside[-1].height_m > lowest + 0.02  # the UAV rose while it was out
    loop.run(30, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < 0.1


def test_out_of_the_cone_just_above_the_deck_it_does_not_touch_down_but_climbs_till_it_is_back_inside():
    """Kicked 0.2 m off at 0.25 m, its vertical lag carrying it on down (PX4 SITL: out of the cone at
    0.35 m, under touchdown_height_m 0.4 s later): between contact_height_m and touchdown_height_m,
    with the tag in view and the error out of the cone, there is no TOUCHDOWN; it climbs, and never
    reaches the deck before it is back inside; TOUCHDOWN begins inside the cone; it lands near the
    marker."""
    loop = Loop(preset("default"), straight(0.4), seed=1)
    p = loop.core.p
    loop.run(90, until=descending_below(0.25))
    loop.vel[1] += 0.7  # 0.7 m/s east, decaying in tau (0.3 s): 0.2 m
    t_push = loop.t
    true_h: list[tuple[float, float]] = []  # the UAV's true height above the deck, each DESCEND tick

    def watch(o) -> bool:
        if o.phase is Phase.DESCEND:
            true_h.append((o.t_s, DECK_DOWN_M - loop.uav_pos[2]))
        return o.phase in (Phase.DONE, Phase.ABORT)

    loop.run(30, until=watch)

    def out_of_cone(o) -> bool:
        return o.tag_fresh and math.hypot(*o.error_ne_m) > loop.core._allowed_error_m(o.height_m) + 0.005

    band = [
        o
        for o in loop.log
        if o.t_s >= t_push and out_of_cone(o) and p.contact_height_m <= o.height_m < p.touchdown_height_m
    ]
    assert len(band) > 5  # the kick put it there: out of the cone, under the touchdown height
    assert all(o.phase is Phase.DESCEND for o in band)  # no touchdown while seen out of the cone there
    assert all(o.vel_ned_m_s[2] < 0.0 for o in band)  # upward ...
    after = [h for t, h in true_h if t >= band[0].t_s]
    assert max(after) > min(after) + 0.01  # ... and it rose
    assert min(h for _, h in true_h) > 0.02  # never down on the deck while descending
    first = next(o for o in loop.log if o.phase is Phase.TOUCHDOWN)
    assert not out_of_cone(first)  # its touchdown began back inside the cone
    assert first.t_s - t_push < p.descent_pause_max_s  # not a go-around
    assert loop.log[-1].phase is Phase.DONE and loop.touchdown_error_m < p.descent_cone_floor_m + 0.03


def test_without_a_cone_an_error_over_the_pause_error_just_above_the_deck_touches_down_not_hovers():
    """With no cone (descent_cone_per_m 0) DESCEND holds its height while the error is over
    descent_pause_error_m: climbing would not help. Kicked 0.35 m off at 0.25 m, under
    touchdown_height_m it touches down, not hovers centimetres over the deck."""
    loop = Loop(preset("default", descent_cone_per_m=0.0), straight(0.4), seed=1)
    p = loop.core.p
    loop.run(90, until=descending_below(0.25))
    loop.vel[1] += 2.5  # 2.5 m/s east, decaying in tau (0.3 s)
    t_push = loop.t
    loop.run(30, until=lambda o: o.phase in (Phase.DONE, Phase.ABORT))
    band = [
        o
        for o in loop.log
        if o.t_s >= t_push
        and o.tag_fresh
        and math.hypot(*o.error_ne_m) > p.descent_pause_error_m
        and p.contact_height_m <= o.height_m < p.touchdown_height_m
    ]
    assert band and all(o.phase is Phase.TOUCHDOWN for o in band)
    assert loop.log[-1].phase is Phase.DONE


def test_a_descent_flown_on_for_px4s_offboard_timeout_never_hits_the_deck_faster_than_it_takes():
    """If the link dies PX4 flies the last setpoint for COM_OF_LOSS_T (setpoint_loss_s), then its
    failsafe brakes: from any height, that setpoint either stops setpoint_loss_margin_m short of the
    deck or is no faster than safe_contact_speed_m_s."""
    p = preset("default")
    core = LandingCore(p)
    for h in np.linspace(0.05, 6.0, 600):
        v = core._descent_speed(float(h))
        flown_on_m = v * p.setpoint_loss_s + v * v / (2 * p.setpoint_loss_brake_m_s2)  # then braked
        assert v <= p.safe_contact_speed_m_s + 1e-9 or flown_on_m <= h - p.setpoint_loss_margin_m + 1e-9, h
    assert core._descent_speed(5.0) == p.descent_speed_m_s  # high up: as fast as ever


def test_the_touchdown_flies_the_estimates_velocity_not_a_biased_report_of_the_deck():
    """The UGV's GPS velocity 0.2 m/s too fast (its position true): the touchdown's feedforward is the
    estimate's (the tag's), held within blind_velocity_mismatch_m_s of the report. On the report it
    landed 3 cm ahead of the marker, on the estimate 3-4 mm off."""
    for seed in (1, 2, 3):
        deck = straight(0.4)

        def reported_too_fast(t, deck=deck):
            (n, e), (vn, ve) = deck(t)
            return (n, e), (vn + 0.2, ve)

        loop = Loop(preset("default"), reported_too_fast, seed=seed)
        loop.run(90, until=lambda o: o.phase is Phase.DONE)
        assert loop.landed and loop.touchdown_error_m < 0.015, (seed, loop.touchdown_error_m)


def test_the_touchdowns_feedforward_is_the_estimate_held_near_the_report_and_the_report_after_a_manoeuvre():
    core, deck = LandingCore(preset("default")), (0.4, 0.0)
    mismatch = core.p.blind_velocity_mismatch_m_s

    def est(vn):
        return SimpleNamespace(vel_ne_m_s=(vn, 0.0))

    assert core._touchdown_feedforward(10.0, deck, est(0.5)) == pytest.approx((0.5, 0.0))
    assert core._touchdown_feedforward(10.0, deck, est(1.2)) == pytest.approx((0.4 + mismatch, 0.0))
    assert core._touchdown_feedforward(10.0, deck, None) == deck
    core._manoeuvre_t = 10.0 - core.p.go_around_settle_s / 2  # a brake just seen: the estimate lags it
    assert core._touchdown_feedforward(10.0, deck, est(0.5)) == deck
    settled_s = 10.0 + core.p.go_around_settle_s
    assert core._touchdown_feedforward(settled_s, deck, est(0.5)) == pytest.approx((0.5, 0.0))
    paper = LandingCore(preset("paper"))  # least squares, no manoeuvre detector: the report
    assert paper._touchdown_feedforward(10.0, deck, est(0.5)) == deck
