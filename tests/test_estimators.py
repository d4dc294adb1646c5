"""The UGV tracker: out-of-sequence fixes, the innovation gate and its re-initialisation, frame shifts."""

import math

import numpy as np
import pytest

from offboard_lander.landing.estimators import (
    FixResult,
    KalmanTracker,
    ManoeuvreDetector,
    PaperLeastSquares,
    VelocityBias,
)

LATENCY_S = 0.035  # a frame's capture to its fix reaching the tracker (tests/landing_loop.py)


def _stream(seconds: float = 4.0, seed: int = 0):
    """What the landing core feeds the tracker, in arrival order: 30 Hz tag fixes of a UGV at 0.4 m/s
    north, each arriving LATENCY_S to 2 ticks late, and its telemetry velocity every 0.2 s at the
    100 Hz tick (so many fixes arrive after a velocity newer than them)."""
    rng = np.random.default_rng(seed)
    pending, out = [], []
    for k in range(round(seconds * 100)):
        t = k * 0.01
        if k % 3 == 0:
            arrives = t + LATENCY_S + rng.integers(0, 3) * 0.01
            pending.append((arrives, ("fix", t, 0.4 * t + rng.normal(0, 0.01), rng.normal(0, 0.01), 0.02)))
        out += [m for a, m in sorted(pending) if a <= t + 1e-9]
        pending = [(a, m) for a, m in pending if a > t + 1e-9]
        if k % 20 == 0:
            out.append(("vel", t, 0.4 + rng.normal(0, 0.1), rng.normal(0, 0.1), 0.2))
    return out


def _feed(kf: KalmanTracker, measurements) -> None:
    for kind, t, a, b, sigma in measurements:
        if kind == "fix":
            kf.update(t, a, b, sigma)
        else:
            kf.fuse_velocity(t, a, b, sigma)


def _close(a, b, tol: float = 1e-9) -> bool:
    def values(e):
        return (*e.pos_ne_m, *e.vel_ne_m_s, e.vel_sigma_m_s)

    return all(math.isclose(x, y, abs_tol=tol) for x, y in zip(values(a), values(b), strict=True))


def test_fixes_arriving_after_a_newer_velocity_are_all_fused_as_if_in_time_order():
    stream = _stream()
    fixes = sum(1 for m in stream if m[0] == "fix")
    arrival, ordered = KalmanTracker(0.25, 0.01), KalmanTracker(0.25, 0.01)
    _feed(arrival, stream)
    _feed(ordered, sorted(stream, key=lambda m: m[1]))
    assert arrival.stats["out_of_sequence"] > fixes / 10  # the case is common, not contrived
    assert arrival.stats["fused"] == arrival.n == fixes  # none dropped
    assert _close(arrival.estimate(4.0), ordered.estimate(4.0))  # the exact filter on the time order


def test_a_fix_older_than_the_history_is_dropped_and_counted():
    kf = KalmanTracker(history_s=0.5)
    for k in range(40):
        kf.update(k / 30, 0.4 * k / 30, 0.0)
    before = kf.estimate(1.3)
    assert kf.update(1.3 - 0.6, 9.0, 9.0) is FixResult.DROPPED
    assert kf.update(1.3 - 0.4, 0.4 * 0.9, 0.0) is FixResult.FUSED  # within the history: fused
    assert kf.stats["dropped"] == 1 and kf.stats["out_of_sequence"] == 1
    assert kf.estimate(1.3).pos_ne_m[0] == pytest.approx(before.pos_ne_m[0], abs=0.01)


def _tracking(gate_nis: float = 13.82, reinit: int = 5) -> KalmanTracker:
    """3 s of a UGV at 0.4 m/s north seen at 30 Hz with 1 cm noise."""
    kf = KalmanTracker(0.25, 0.01, gate_nis=gate_nis, gate_reinit_fixes=reinit)
    rng = np.random.default_rng(1)
    for k in range(90):
        kf.update(k / 30, 0.4 * k / 30 + rng.normal(0, 0.01), rng.normal(0, 0.01))
    return kf


def test_a_single_wild_fix_is_rejected_and_the_estimate_barely_moves():
    gated, twin = _tracking(), _tracking()
    t = 90 / 30
    assert gated.update(t, 0.4 * t + 3.0, 0.0) is FixResult.REJECTED  # 3 m off the track
    for kf in (gated, twin):
        kf.update(t + 1 / 30, 0.4 * (t + 1 / 30), 0.0)  # the next fix is sound: the track goes on
    a, b = gated.estimate(t + 0.1), twin.estimate(t + 0.1)
    assert math.dist(a.pos_ne_m, b.pos_ne_m) < 0.005 and math.dist(a.vel_ne_m_s, b.vel_ne_m_s) < 0.01
    assert gated.stats["rejected"] == 1 and gated.stats["reinit"] == 0
    ungated = _tracking(gate_nis=math.inf)  # what the wild fix does to a filter without the gate
    ungated.update(t, 0.4 * t + 3.0, 0.0)
    assert math.dist(ungated.estimate(t).pos_ne_m, b.pos_ne_m) > 0.3


@pytest.mark.parametrize("off_m", [0.3, 0.5, 0.7])
def test_a_single_fix_just_inside_the_gates_floor_barely_moves_the_track(off_m):
    """Within the floor (13.82 on 0.2 m: 0.74 m) a fix is not rejected, but one off the filter's own
    gate is fused down-weighted (its NIS held at the gate): it moves the track 0.5-1.2 mm and 2-4 mm/s;
    before, fused as it was (below)."""
    hit, twin = _tracking(), _tracking()
    t = 90 / 30
    assert hit.update(t, 0.4 * t + off_m, 0.0) is FixResult.FUSED and hit.stats["downweighted"] == 1
    a, b = hit.estimate(t), twin.estimate(t)
    assert math.dist(a.pos_ne_m, b.pos_ne_m) < 0.005 and math.dist(a.vel_ne_m_s, b.vel_ne_m_s) < 0.01
    full = _tracking()
    full.gate_floor_var, full.gate_nis = 0.0, math.inf  # fused at full weight
    full.update(t, 0.4 * t + off_m, 0.0)
    moved = full.estimate(t)  # 0.3-0.7 m off: 0.06-0.15 m and 0.22-0.52 m/s
    assert math.dist(moved.pos_ne_m, b.pos_ne_m) > 0.2 * off_m
    assert math.dist(moved.vel_ne_m_s, b.vel_ne_m_s) > 0.7 * off_m


def test_a_persistent_step_is_followed_after_k_rejected_fixes():
    kf = _tracking(reinit=5)
    t0 = 90 / 30
    results = [kf.update(t0 + k / 30, 0.4 * (t0 + k / 30) + 1.0, 0.5) for k in range(8)]  # 1.1 m away
    assert results[:4] == [FixResult.REJECTED] * 4 and results[4] is FixResult.REINIT
    assert results[5:] == [FixResult.FUSED] * 3
    t = t0 + 7 / 30
    assert math.dist(kf.estimate(t).pos_ne_m, (0.4 * t + 1.0, 0.5)) < 0.03  # on the new positions
    assert kf.stats["reinit"] == 1
    locked = _tracking(reinit=10**6)  # never re-initialised: locked out of the real track for good
    for k in range(30):
        locked.update(t0 + k / 30, 0.4 * (t0 + k / 30) + 1.0, 0.5)
    assert math.dist(locked.estimate(t0 + 1.0).pos_ne_m, (0.4 * (t0 + 1.0) + 1.0, 0.5)) > 1.0


def test_a_shift_moves_the_track_and_its_history_with_the_frame():
    """Shifted mid-stream, then fed the later fixes in the new frame (the first of them from before
    the latest velocity, out of sequence), the tracker is the one that saw every fix in the new frame."""
    stream = _stream(2.0, seed=3)
    shift = (1.0, -2.0)
    moved = [(k, t, a + shift[0], b + shift[1], s) if k == "fix" else (k, t, a, b, s)
             for k, t, a, b, s in stream]  # fmt: skip
    cut = next(i for i in range(len(stream) // 2, len(stream)) if stream[i][1] < stream[i - 1][1])
    kf, reference = KalmanTracker(0.25, 0.01), KalmanTracker(0.25, 0.01)
    _feed(kf, stream[:cut])
    kf.shift(*shift)
    _feed(kf, moved[cut:])
    _feed(reference, moved)
    assert kf.stats["out_of_sequence"] == reference.stats["out_of_sequence"] > 0
    assert _close(kf.estimate(2.0), reference.estimate(2.0))
    paper, paper_reference = PaperLeastSquares(), PaperLeastSquares()
    fixes = [m for m in stream if m[0] == "fix"]
    for _, t, a, b, _ in fixes[:30]:
        paper.update(t, a, b)
    paper.shift(*shift)
    for _, t, a, b, _ in fixes[30:]:
        paper.update(t, a + shift[0], b + shift[1])
    for _, t, a, b, _ in fixes:
        paper_reference.update(t, a + shift[0], b + shift[1])
    assert paper.estimate(2.0).pos_ne_m == pytest.approx(paper_reference.estimate(2.0).pos_ne_m, abs=1e-9)


def test_a_ugv_braking_near_the_deck_passes_the_gate_and_a_wild_fix_still_does_not():
    """The tracker as the landing makes it 1 m above the deck (0.25 m/s^2, a 9 mm fix sigma): a UGV
    braking from 1 m/s at 4 m/s^2 is 2-3 cm off the constant-velocity prediction, 10-20 sigma of
    the filter's own; the gate's 0.2 m floor keeps it in, and a fix 3 m off out."""
    kf = KalmanTracker(0.25, 0.009)
    rng = np.random.default_rng(2)

    def north(t: float) -> float:  # braking from t = 3 s to a stop at 3.25 s
        s = min(max(t - 3.0, 0.0), 0.25)
        return t if t < 3.0 else 3.0 + s - 2.0 * s * s

    noise = rng.normal(0, 0.003, (150, 2))
    results = [kf.update(k / 30, north(k / 30) + noise[k, 0], noise[k, 1]) for k in range(150)]
    assert results.count(FixResult.FUSED) == 150  # before the floor: 4 rejected, then a restart
    assert abs(kf.estimate(5.0).vel_ne_m_s[0]) < 0.05  # it follows the UGV to its stop
    assert kf.update(5.0, north(5.0) + 3.0, 0.0) is FixResult.REJECTED


def test_a_restarted_track_keeps_its_velocity():
    """Restarted on a few noisy fixes (3 cm: 7 m up), the velocity is the track's, less sure, not
    learnt again from those fixes alone (0 +- 2 m/s before them: 0.64 m/s of noise from three)."""
    errors = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        kf = KalmanTracker(0.25, 0.03, gate_reinit_fixes=3)
        for k in range(90):
            kf.update(k / 30, 0.4 * k / 30 + rng.normal(0, 0.03), rng.normal(0, 0.03))
        t = [k / 30 for k in range(90, 93)]
        results = [kf.update(tk, 0.4 * tk + 1.5 + rng.normal(0, 0.03), rng.normal(0, 0.03)) for tk in t]
        assert results[-1] is FixResult.REINIT
        v = kf.estimate(t[-1]).vel_ne_m_s
        errors.append(math.hypot(v[0] - 0.4, v[1]))
    assert math.sqrt(np.mean(np.square(errors))) < 0.45  # before: 0.83 m/s RMS


def test_a_manoeuvre_is_a_fast_change_of_the_reported_velocity_not_its_bias_noise_nor_a_turn():
    def run(vel, t_end=6.0, dt=0.1, noise=0.0, seed=0):
        rng = np.random.default_rng(seed)
        det = ManoeuvreDetector(accel_m_s2=0.4, window_s=0.6)
        out = []
        for t in np.arange(0.0, t_end, dt):
            vn, ve = vel(t)
            out.append((t, det.update(t, vn + rng.normal(0, noise), ve + rng.normal(0, noise))))
        return out

    biased = run(lambda t: (1.0 + 0.05 + 0.01 * t, 0.0))  # a constant speed, a drifting bias
    assert not any(a for _, a in biased)
    turn = run(lambda t: (math.cos(0.1 * t), math.sin(0.1 * t)))  # 1 m/s on a 10 m radius: 0.1 m/s^2
    assert not any(a for _, a in turn)
    for dt, noise in ((0.1, 0.05), (0.01, 0.03), (0.01, 0.05)):  # GPS velocity noise at 10 and 100 Hz
        noisy = run(lambda t: (1.0, 0.0), t_end=120.0, dt=dt, noise=noise, seed=7)
        share = sum(a for _, a in noisy) / len(noisy)
        assert share < 0.002, (dt, noise, share)
    braking = run(lambda t: (max(0.0, 1.0 - 1.0 * max(t - 2.0, 0.0)), 0.0))  # 1 m/s^2 from t = 2 s
    active = [t for t, a in braking if a]
    assert active and 2.0 < active[0] <= 2.5 and active[-1] < 3.8, active
    noisy_brake = run(lambda t: (max(0.0, 1.0 - max(t - 2.0, 0.0)), 0.0), dt=0.01, noise=0.05, seed=3)
    assert any(a for t, a in noisy_brake if 2.2 < t < 2.6)
    det = ManoeuvreDetector(accel_m_s2=0.4, window_s=0.6)
    for k in range(8):
        det.update(k * 0.1, 1.0 - 0.2 * k, 0.0)  # 2 m/s^2
    assert det.active and det.update(0.7, 9.0, 0.0)  # the same report again: unchanged
    assert not det.update(2.0, 0.0, 0.0)  # a gap: starts over


def test_velocity_bias_is_the_reported_velocity_off_the_rate_of_the_reported_position():
    honest, biased, capped = (
        VelocityBias(1.0, 0.6, 0.5),
        VelocityBias(1.0, 0.6, 0.5),
        VelocityBias(1.0, 0.2, 0.5),
    )
    for k in range(300):  # 3 s at 100 Hz of a UAV flying 1 m/s north, 0.5 m/s east
        t = k * 0.01
        pos = (1.0 * t, 0.5 * t)
        honest.update(t, pos, (1.0, 0.5))
        biased.update(t, pos, (1.0 + 0.3, 0.5 - 0.1))  # PX4 SITL's EKF: 0.3 m/s off, for seconds
        capped.update(t, pos, (1.0 + 0.3, 0.5 - 0.1))
        if k == 50:
            assert biased.bias_m_s == (0.0, 0.0)  # not two-thirds of the window yet
        if k == 80:
            assert 0.0 < math.hypot(*biased.bias_m_s) <= 0.5 * (t - 0.65) + 1e-9  # slewing in
    assert max(abs(b) for b in honest.bias_m_s) < 1e-9
    assert biased.bias_m_s == pytest.approx((0.3, -0.1), abs=1e-6)
    assert math.hypot(*capped.bias_m_s) == pytest.approx(0.2)
    assert biased.update(1.0, (0.0, 0.0), (0.0, 0.0)) == pytest.approx((0.3, -0.1), abs=1e-6)  # old: ignored


def test_velocity_bias_holds_through_a_reset_and_a_position_step_moves_it_little():
    bias = VelocityBias(1.0, 0.6, 0.5)
    pos = [0.0, 0.0]
    for k in range(300):  # flying 1 m/s north, reporting 1.3: a bias of 0.3
        pos[0] += 0.01
        bias.update(k * 0.01, tuple(pos), (1.3, 0.0))
    held = bias.bias_m_s
    pos[0] += 1.0  # the position steps a metre (a frame jump): two states before it is confirmed
    for k in range(300, 302):
        pos[0] += 0.01
        bias.update(k * 0.01, tuple(pos), (1.3, 0.0))
    assert math.dist(bias.bias_m_s, held) <= 0.5 * 0.02 + 1e-9  # the slew limit, not the metre
    bias.reset()  # confirmed: the window starts over, the bias holds while it fills
    for k in range(302, 340):
        pos[0] += 0.01
        assert bias.update(k * 0.01, tuple(pos), (1.3, 0.0)) == pytest.approx(held, abs=0.02)


def _car_turn(t: float, speed: float = 5.0, radius_m: float = 30.0):
    """A car at ``speed`` on a circle of ``radius_m``: position, velocity, acceleration (north, east)."""
    w = speed / radius_m
    pos = (radius_m * math.sin(w * t), radius_m * (1 - math.cos(w * t)))
    vel = (speed * math.cos(w * t), speed * math.sin(w * t))
    return pos, vel, (-speed * w * math.sin(w * t), speed * w * math.cos(w * t))


def test_the_ugvs_turn_drives_the_trackers_prediction_as_the_core_feeds_it():
    """5 m/s on a 30 m radius (0.83 m/s^2): the constant-velocity filter alone lags the turn by
    0.4-0.6 m/s. Driven by the turn the detector finds in 10 Hz GPS velocity reports (5 cm/s of
    noise), stamped at the window's mean time as the core stamps it, it does not. Measured after
    5 s, at the 30 Hz fixes of a tag 7 m below."""

    def worst_lag(driven: bool) -> float:
        rng = np.random.default_rng(4)
        kf, det, worst = KalmanTracker(0.25, 0.033), ManoeuvreDetector(0.4, 0.6, 3.0), 0.0
        for k in range(30 * 20):
            t = k / 30
            (n, e), vel, _ = _car_turn(t)
            if driven and k % 3 == 0:
                assert not det.update(t, vel[0] + rng.normal(0, 0.05), vel[1] + rng.normal(0, 0.05))
                if det.accel_t_s is not None:
                    kf.set_accel(det.accel_t_s, *det.turn_accel_ne_m_s2)
            kf.update(t, n + rng.normal(0, 0.03), e + rng.normal(0, 0.03))
            if t > 5.0:
                est = kf.estimate(t)
                worst = max(worst, math.hypot(est.vel_ne_m_s[0] - vel[0], est.vel_ne_m_s[1] - vel[1]))
        return worst

    assert worst_lag(driven=False) > 0.35
    assert worst_lag(driven=True) < 0.15


def test_the_input_acceleration_is_replayed_with_a_late_fix_as_it_was_given():
    """A fix arriving after an acceleration given later than its capture is fused in time order,
    the input switched at its own time: the same state as every measurement in order."""
    fixes = [(k / 30, *_car_turn(k / 30)[0]) for k in range(40)]
    inputs = [(k / 10, *_car_turn(k / 10)[2]) for k in range(14)]
    in_order = sorted([("fix", *f) for f in fixes] + [("acc", *a) for a in inputs], key=lambda m: m[1])
    late = [m for m in in_order if m != ("fix", *fixes[30])]
    late.insert(late.index(("acc", *inputs[11])) + 1, ("fix", *fixes[30]))  # after a newer input
    states = []
    for stream in (in_order, late):
        kf = KalmanTracker(0.25, 0.03)
        for kind, t, a, b in stream:
            kf.update(t, a, b) if kind == "fix" else kf.set_accel(t, a, b)
        e = kf.estimate(1.4)
        states.append((*e.pos_ne_m, *e.vel_ne_m_s, e.vel_sigma_m_s))
    assert states[1] == pytest.approx(states[0], abs=1e-9)
    undriven = KalmanTracker(0.25, 0.03)
    undriven.set_accel(0.0, 1.0, 0.0)  # no track yet: dropped, and the track started next is not driven
    for k in range(10):
        undriven.update(0.1 + k / 30, 0.0, 0.0)
    assert undriven.estimate(3.0).vel_ne_m_s == pytest.approx((0.0, 0.0), abs=1e-9)


def test_a_restarted_track_keeps_its_input():
    kf = KalmanTracker(0.25, 0.03, gate_reinit_fixes=3)
    for k in range(60):
        kf.update(k / 30, *_car_turn(k / 30)[0])
    kf.set_accel(2.0, 0.5, -0.2)
    for k in range(3):  # the marker 2 m on: the track restarts there
        t = 2.0 + (k + 1) / 30
        n, e = _car_turn(t)[0]
        assert kf.update(t, n + 2.0, e) is (FixResult.REINIT if k == 2 else FixResult.REJECTED)
    assert (kf.an, kf.ae) == (0.5, -0.2)


def test_a_steady_turn_is_no_manoeuvre_and_its_acceleration_is_the_turns_a_change_of_speed_is_one():
    det = ManoeuvreDetector(accel_m_s2=0.4, window_s=0.6, max_accel_m_s2=3.0)
    assert det.accel_t_s is None and det.turn_accel_ne_m_s2 == (0.0, 0.0)
    rng = np.random.default_rng(2)
    for k in range(100):  # 10 s at 10 Hz of GPS velocity with 5 cm/s of noise
        t = k * 0.1
        _, (vn, ve), _ = _car_turn(t)
        assert not det.update(t, vn + rng.normal(0, 0.05), ve + rng.normal(0, 0.05)), t
    assert det.accel_t_s == pytest.approx(9.6)  # the window's mean report time
    _, _, (an, ae) = _car_turn(det.accel_t_s)
    assert math.hypot(det.turn_accel_ne_m_s2[0] - an, det.turn_accel_ne_m_s2[1] - ae) < 0.2

    def run(vel, det):
        return [(k * 0.1, det.update(k * 0.1, *vel(k * 0.1))) for k in range(40)]

    braking = run(lambda t: (10.0 - 3.0 * min(max(t - 1.0, 0.0), 3.0), 0.0), ManoeuvreDetector(0.4, 0.6, 3.5))
    assert any(a for t, a in braking if 1.2 < t < 1.6)  # a car braking from 10 m/s at 3 m/s^2 is one
    turning_brake = ManoeuvreDetector(0.4, 0.6, 3.0)
    w = 5.0 / 30.0  # braking at 1 m/s^2 from 5 m/s through the turn of 30 m radius

    def slowing_turn(t):
        v = 5.0 - max(t - 1.0, 0.0)
        return v * math.cos(w * t), v * math.sin(w * t)

    assert any(a for t, a in run(slowing_turn, turning_brake) if 1.2 < t < 1.8)
    glitch = ManoeuvreDetector(0.4, 0.6, 3.0)  # 5 m/s north, one report 4 m/s east: no turn, a manoeuvre
    seen = []
    for k in range(30):
        t = k * 0.1
        active = glitch.update(t, 5.0, 4.0 if k == 20 else 0.0)
        seen.append((t, active, math.hypot(*glitch.turn_accel_ne_m_s2)))
    assert all(turn == 0.0 for _, _, turn in seen) and any(a for t, a, _ in seen if 2.0 < t < 2.3)


def test_a_swerve_is_a_manoeuvre_a_steady_fast_turn_is_not():
    """A lane change at a steady 10 m/s (3.5 m across in 3 s, at most 2.4 m/s^2 across: the turn
    changing at up to 5 m/s^3) is one: the input, half a window late, would be wrong. 10 m/s on a
    33 m radius (3 m/s^2, its direction turning at 0.9 m/s^3) is not. Reports at 100 Hz, 5 cm/s
    of noise."""
    rng = np.random.default_rng(5)

    def flags(vel):
        det = ManoeuvreDetector(0.4, 0.6, 3.5)
        return [(k * 0.01, det.update(k * 0.01, *(np.array(vel(k * 0.01)) + rng.normal(0, 0.05, 2))))
                for k in range(800)]  # fmt: skip

    w = 10.0 / 33.0
    steady = flags(lambda t: (10.0 * math.cos(w * t), 10.0 * math.sin(w * t)))
    assert not any(a for t, a in steady if t > 1.0)

    def lane_change(t):  # the course a raised-cosine pulse from 3 to 6 s, at a steady 10 m/s
        u = min(max((t - 3.0) / 3.0, 0.0), 1.0)
        course = 0.233 / 2 * (1 - math.cos(2 * math.pi * u))  # rad: 3.5 m across
        return 10.0 * math.cos(course), 10.0 * math.sin(course)

    swerve = flags(lane_change)
    assert not any(a for t, a in swerve if t < 2.8) and any(a for t, a in swerve if 3.0 < t < 6.5)


def test_the_manoeuvre_detectors_line_is_the_reports_velocity_now_not_a_window_ago():
    """A speed-up under the manoeuvre threshold (0.3 m/s^2), noisy reports at 100 Hz: the fitted
    line at the newest report is the velocity now (the window's mean is 0.09 m/s behind it)."""
    rng = np.random.default_rng(1)
    m = ManoeuvreDetector(0.4, 0.6)
    for k in range(200):
        t = k * 0.01
        m.update(t, 1.0 + 0.3 * t + rng.normal(0.0, 0.05), rng.normal(0.0, 0.05))
    assert not m.active
    assert m.fit_ne_m_s[0] == pytest.approx(1.0 + 0.3 * 1.99, abs=0.03)
    assert abs(m.fit_ne_m_s[1]) < 0.03
