"""The goto's control law (offboard_lander/actions/flight.py), pure: against a vehicle that holds its
*estimated* velocity at the setpoint while the estimate is biased, as PX4 SITL's EKF was (0.3 m/s
for seconds at a time), and against an unbiased one that lags its setpoint."""

from __future__ import annotations

import math

from offboard_lander.actions.flight import GotoControl, GotoParams

TARGET = (-10.0, 20.0, -7.0)


def fly(params: GotoParams, bias_ne_m_s=(0.0, 0.0), lag_s: float = 0.4, duration_s: float = 40.0):
    """Arrival time (None: never) and the largest overshoot past the target along the leg (m)."""
    control = GotoControl(TARGET, params)
    pos, vel = [0.0, 0.0, -7.0], [0.0, 0.0, 0.0]
    leg = [t - p for t, p in zip(TARGET, pos, strict=True)]
    unit = [x / math.sqrt(sum(y * y for y in leg)) for x in leg]
    overshoot, dt = 0.0, 0.01
    for k in range(int(duration_s / dt)):
        t = k * dt
        if control.arrived(t, tuple(pos)):
            return t, overshoot
        reported = (vel[0] + bias_ne_m_s[0], vel[1] + bias_ne_m_s[1], vel[2])  # a biased EKF
        sp = control.velocity(t, tuple(pos), reported)
        truth_sp = [sp[0] - bias_ne_m_s[0], sp[1] - bias_ne_m_s[1], sp[2]]  # PX4 holds the estimate
        vel = [v + (s - v) * dt / lag_s for v, s in zip(vel, truth_sp, strict=True)]
        pos = [p + v * dt for p, v in zip(pos, vel, strict=True)]
        past = sum((p - t) * u for p, t, u in zip(pos, TARGET, unit, strict=True))
        overshoot = max(overshoot, past)
    return None, overshoot


P_ONLY = GotoParams(integral_per_s2=1e-9, velocity_bias_window_s=0.0)


def test_a_biased_estimate_stalls_a_proportional_goto_short_and_the_corrections_bring_it_in():
    assert fly(P_ONLY, bias_ne_m_s=(0.0, 0.3))[0] is None  # 0.3 / 0.8 = 0.37 m short, for ever
    for p in (GotoParams(velocity_bias_window_s=0.0), GotoParams(integral_per_s2=1e-9), GotoParams()):
        t_s, overshoot = fly(p, bias_ne_m_s=(0.0, 0.3))  # the integral, the bias, both
        assert t_s is not None and t_s < 20.0 and overshoot < 0.3, p


def test_without_a_bias_the_corrections_stay_out_of_the_way():
    t_p, over_p = fly(P_ONLY)
    t_pi, over_pi = fly(GotoParams())
    assert t_p is not None and t_pi is not None
    assert t_pi <= t_p + 0.5 and over_pi <= over_p + 0.02  # no overshoot of its own


def test_it_is_not_done_while_still_moving_through_the_target():
    control = GotoControl(TARGET, GotoParams())
    for k in range(100):  # crossing the target at 1 m/s
        t = k * 0.01
        pos = (TARGET[0], TARGET[1] - 0.5 + t, TARGET[2])
        assert not control.arrived(t, pos)


def test_a_step_of_the_reported_position_is_not_read_as_a_velocity_bias():
    """An EKF reset moves the reported position a metre at once: the bias correction holds (it
    starts its window over) instead of reading a metre per state as a speed."""
    control = GotoControl((0.0, 0.0, -7.0), GotoParams(integral_per_s2=1e-9))
    steps = []
    for k in range(400):  # hovering on the target; at 2 s the reported frame jumps 1 m north
        t = k * 0.01
        pos = (1.0 if t >= 2.0 else 0.0, 0.0, -7.0)
        control.arrived(t, pos)
        v = control.velocity(t, pos, (0.0, 0.0, 0.0))
        correction = math.hypot(v[0] + 0.8 * pos[0], v[1])  # all but the proportional term
        steps.append(correction)
    assert max(steps) < 0.01
