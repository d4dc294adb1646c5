"""The simulated SIH airframe against real PX4 SITL (SIH): the step and sine responses.

The simulator flies the very setpoints the reference flights sent (lockstep), and both go through
the same metric code. The reference value is the mean of the two recorded runs, since PX4's
run-to-run scatter is large for some figures (tests/data/px4_sih/summary.md, Table 4).
"""

from pathlib import Path

import pytest

from sim_autopilot.reference_replay import compare_all

DATA = Path(__file__).parent / "data" / "px4_sih"
TOLERANCE = 0.25
# what the issue asks to hold within 25 %: peak tilt and peak horizontal acceleration of every
# horizontal step, the sine's gain and phase lag, and the vertical steps' rise time
REQUIRED = {"peak_tilt_deg", "peak_horizontal_accel_m_s2", "gain", "phase_lag_deg", "rise_of_final_s"}


@pytest.fixture(scope="module")
def comparisons():
    return compare_all(DATA)


def test_every_required_metric_is_compared(comparisons):
    seen = {(c.trace, c.metric) for c in comparisons}
    assert {m for _, m in seen} >= REQUIRED
    assert len([1 for t, m in seen if m == "peak_tilt_deg"]) == 5  # north 1/2/3, east 1, over-limit
    assert {("vel_step_down_1", "rise_of_final_s"), ("vel_step_up_1", "rise_of_final_s")} <= seen


def test_dynamics_within_25_percent_of_px4(comparisons):
    bad = [
        f"{c.trace} {c.metric}: PX4 {c.reference:.3f} (runs {c.run1:.3f}, {c.run2:.3f}), sim {c.sim:.3f}"
        for c in comparisons
        if c.metric in REQUIRED and abs(c.relative_error) > TOLERANCE
    ]
    assert not bad, "\n".join(bad)


def test_over_limit_command_is_clamped_and_tilt_limited(comparisons):
    by = {(c.trace, c.metric): c for c in comparisons}
    speed = by[("vel_step_north_15_overlimit", "final_speed_m_s")]
    assert speed.sim < 12.0  # MPC_XY_VEL_MAX clamps the 15 m/s request, drag keeps it near 10
    assert abs(speed.relative_error) < TOLERANCE
    assert by[("vel_step_north_15_overlimit", "peak_tilt_deg")].sim < 52.0  # MPC_TILTMAX_AIR 45 + overshoot
