"""Every parameter of the landing, in one typed, documented structure, with two named presets.

``paper`` reproduces the paper faithfully: hold still while estimating, least squares over all
samples, its gains and thresholds, the last detection as the error (no latency compensation).
``default`` is the best this project makes. A mission file names a preset and overrides fields.

Units of the paper's gains (P = 0.45, I = 0.05, D = 0.5). Eq. 4 is written per sample (I sums
the errors, D differences successive ones). Read literally at its 30 Hz tracker rate, that is
kp = 0.45 1/s, ki = I x 30 = 1.5 1/s^2, kd = D / 30 = 0.017 s: a loop with a damping ratio of
about 0.18 which, flown in tests/landing_loop.py, circles the tag at +-0.8 m and never centres,
unlike the paper's landings. Read as a standard PID on dt (what ROS PID code does), the same
numbers, kp = 0.45 1/s, ki = 0.05 1/s^2, kd = 0.5 s, give the smooth, slow centring the paper
reports. The ``paper`` preset uses that reading; tests/test_landing_core.py holds both facts.
"""

from __future__ import annotations

import enum
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
PAPER_TRACKER_HZ = 30.0


class EstimatorKind(enum.StrEnum):
    PAPER = "paper_least_squares"
    KALMAN = "kalman"


class ErrorSource(enum.StrEnum):
    LAST_DETECTION = "last_detection"  # the paper: the latest tag position as detected
    PREDICTED = "predicted"  # the estimate predicted to now (latency compensated)


class YawMode(enum.StrEnum):
    HOLD = "hold"  # the yaw at the land command, held to the end (the paper's controller)
    UGV_HEADING = "ugv_heading"  # the UGV's course over the ground while it moves, rate limited


class PidGains(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    kp_per_s: NonNeg = 0.45
    ki_per_s2: NonNeg = 0.05
    kd_s: NonNeg = 0.5
    integral_limit_m_s: NonNeg = 1.0  # anti-windup: the I term never exceeds this (per axis)


# the literal per-sample reading of the paper's gains at its 30 Hz tracker (it oscillates; see above)
PAPER_PER_SAMPLE_AT_30_HZ = PidGains(
    kp_per_s=0.45, ki_per_s2=0.05 * PAPER_TRACKER_HZ, kd_s=0.5 / PAPER_TRACKER_HZ
)


class LandingParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    preset: str = "default"
    # SEARCH: fly to the UGV's reported (GPS) position, at the search altitude above its deck
    search_altitude_m: Pos = 7.0
    search_speed_m_s: Pos = 8.0
    search_position_gain_per_s: Pos = 1.0
    search_decel_m_s2: Pos = 2.0  # approach no faster than it can stop at this deceleration
    search_ugv_feedforward: bool = True  # add the UGV's reported velocity while approaching
    search_timeout_s: Pos = 120.0
    # without a track, the camera searches only within this distance of the UGV's reported position
    # (GPS error plus the marker's half-size; a frame a second is searched whole anyway)
    tag_search_radius_m: Pos = 3.0
    # ESTIMATE: the UGV's velocity from tag positions in local NED
    estimator: EstimatorKind = EstimatorKind.KALMAN
    hold_still_while_estimating: bool = False
    # converged: successive estimates closer than this (the paper's), the velocity's 1-sigma under it (Kalman)
    converge_m_s: Pos = 0.05
    min_estimate_samples: Annotated[int, Field(ge=2)] = 8
    estimate_timeout_s: Pos = 30.0
    kalman_accel_sigma_m_s2: Pos = 0.25
    kalman_meas_sigma_m: Pos = 0.005  # a tag's horizontal noise: this plus the next, times the height
    kalman_meas_sigma_per_m: NonNeg = 0.004  # (vision figures: ~3 cm at 7 m, < 1 cm below 2 m)
    kalman_meas_sigma_off_axis: NonNeg = 0.03  # ... plus this per m of horizontal offset (range error)
    # outlier and frame-jump protection
    kalman_history_s: Pos = 1.0  # a fix older than the latest fusion is fused within this (history re-run)
    kalman_gate_nis: Pos = 13.82  # reject a fix whose innovation (NIS, 2 dof) exceeds this: chi-square 99.9 %
    # ... on the innovation's sigma with this floor in quadrature: the filter's own is a few cm near the
    # deck, less than real manoeuvres need (tests/landing_loop.py, the gate off: a 4 m/s^2 brake from
    # 2.5 m/s needs 0.14 m, from 1 m/s 0.04; a 1 m/s turn on 10 m, 0); 0.2 keeps them in, and a wrong
    # fix 3 m off out (13.82 on 0.2 m: beyond 0.75 m); one inside only on the floor, the first in a row,
    # is fused down-weighted (a Huber weight: a single fix 0.3-0.7 m off barely moves the track)
    kalman_gate_sigma_floor_m: NonNeg = 0.2
    kalman_gate_reinit_fixes: Annotated[int, Field(ge=1)] = 5  # this many rejected in a row: a new track
    kalman_reinit_vel_sigma_m_s: Pos = 0.5  # ... keeping the velocity, with this added to its 1-sigma
    # a fix farther than this from where the UGV says its deck is (a fresh report) may join the
    # track, never start one: a second marker with the tag's id elsewhere is never chased (the
    # GPS of both vehicles: 1-3 m apart; a UGV GPS jump once the tag is tracked changes nothing)
    acquire_gate_m: Pos = 4.0
    # ... and a converged track whose velocity is this far from the UGV's fresh reported one is not
    # the deck's (a marker lying still beside a moving UGV): dropped, the search goes on
    track_velocity_mismatch_m_s: Pos = 0.25
    frame_jump_m: Pos = 0.25  # the UAV's position off its velocity by this in one sample: its frame jumped
    # (an EKF reset) ... judged only across samples this close in time: a state 0.2 s late comes 0.21 s
    # after the one before it (dead reckoning over 0.3 s at 3 m/s^2: 3 cm off)
    frame_jump_max_gap_s: Pos = 0.3
    # ... and kept by the 2 states after it (a late state comes back: states are stamped on arrival,
    # and a stall of the link or the event loop makes one arrive 0.1-0.2 s late); a late state is put
    # where it is at its stamp (its velocity x how late, at most this) for the vision's poses
    frame_jump_jitter_s: NonNeg = 0.25
    min_estimate_s: NonNeg = 1.0  # and at least this long a record before calling it converged
    # the UAV's reported velocity minus the rate of its reported position over this window (its
    # EKF's bias: PX4 flies the biased velocity) corrects the horizontal setpoint, by at most
    # velocity_bias_max_m_s, changing at most velocity_bias_rate_m_s2
    # (estimators.VelocityBias; 0: off). On PX4 SITL, whose EKF is off by 0.15-0.34 m/s rms
    velocity_bias_window_s: NonNeg = 1.0
    velocity_bias_max_m_s: NonNeg = 0.6
    velocity_bias_rate_m_s2: Pos = 0.5
    fuse_ugv_velocity: bool = True  # fold in the UGV's own telemetry velocity ...
    ugv_velocity_sigma_m_s: Pos = 0.2  # ... as a measurement this noisy ...
    ugv_velocity_period_s: Pos = 0.2  # ... at most this often
    # the UGV manoeuvres (its reported velocity's slope over the window is over this: a brake, a
    # start) while the UAV is below blind_height_m: the estimate the last centimetres fly on is
    # wrong (vision alone lags a brake by a second): go around; in TOUCHDOWN, fly its velocity
    ugv_manoeuvre_accel_m_s2: Pos = 0.4
    ugv_manoeuvre_window_s: Pos = 0.6  # (the slope over it: 5 cm/s noise at 10 Hz gives 0.12 m/s^2)
    # the slope of the UGV's reported velocity across its course (a turn) drives the tracker's
    # prediction once it is this large (a car turning at 5 m/s on a 30 m radius: 0.83 m/s^2, which a
    # constant-velocity filter lags by 0.4-0.6 m/s); under it, noise (None: never) ...
    ugv_accel_input_min_m_s2: NonNeg | None = 0.3
    # ... and a slope over this, in any direction, is no turn but a manoeuvre (a glitch in the reports,
    # or more than the prediction is trusted with: a car at 10 m/s on a 33 m radius)
    ugv_accel_input_max_m_s2: Pos = 3.0
    # FOLLOW and DESCEND: feedforward + PID on the horizontal error
    # chosen by lockstep sweeps on seeds 1-4 (0, 0.4, 1 m/s): kp 0.9 -> 2.5 took the worst touchdown
    # error from 0.16 to 0.06 m; the benchmark measures it on held-out seeds. ki 0.5 -> 1.5: SIH's
    # airframe (strong drag, PX4's slow velocity integrator) lagged a moving pad by ~0.1 m to the
    # touchdown (lockstep, sih-quadx with PX4 SITL's EKF, 8 seeds per pad speed 0 / 0.4 / 1 m/s:
    # median 0.11 -> 0.03-0.08 m). The I term held to 0.5 m/s (with the descent cone below; lockstep,
    # seeds 101-108 on five benchmark rows): every row as close or closer than at 1 m/s, 0.3-0.7 s
    # sooner. A velocity loop slower than PX4's usual (time constant 1 s) leaves this loop ~20 deg of
    # phase margin (~35 deg at 0.5 s): tune the gains for such a vehicle (`offboard-lander tune`)
    pid: PidGains = PidGains(kp_per_s=2.5, ki_per_s2=1.5, kd_s=0.4, integral_limit_m_s=0.5)
    error_source: ErrorSource = ErrorSource.PREDICTED
    max_horizontal_speed_m_s: Pos = 5.0  # the horizontal command's magnitude (the paper: 3)
    vertical_gain_per_s: Pos = 1.0  # eq. 5
    # the reference height is lowered this fast while estimating (unless holding still) and following
    follow_descent_rate_m_s: Pos = 0.8
    follow_altitude_m: Pos = 3.0  # ... down to this height above the deck
    # DESCEND starts inside its own cone (0.3 m above 2 m; lower, a re-acquisition, the cone's): a centring to
    # 0.1 m for 0.5 s first cost 0.5-0.7 s a landing and no accuracy (lockstep, seeds 101-106 on
    # four benchmark rows: 0.2 m for 0.3 s, 0.4 m/s 13.5 s against 14.0, median error 0.010 m against 0.018)
    center_threshold_m: Pos = 0.2
    center_hold_s: NonNeg = 0.3
    follow_timeout_s: Pos = 60.0
    descent_speed_m_s: Pos = 1.5
    descend_timeout_s: Pos = 30.0  # DESCEND (its pauses in the cone included) longer: a go-around, once
    descent_gain_per_s: Pos = 1.0  # ... slower in proportion to the height (a constant time to contact)
    final_descent_speed_m_s: Pos = 0.4  # below final_height_m
    # if the app's link dies, PX4 flies its last setpoint for COM_OF_LOSS_T (1 s, the preflight holds
    # it there) before its failsafe: faster than the contact speed the deck takes (the outcome's bound
    # is 1 m/s), the descent never goes so fast that, flown on that long and then braked, it would
    # come within the margin of the deck
    setpoint_loss_s: NonNeg = 1.0
    setpoint_loss_margin_m: NonNeg = 0.3
    setpoint_loss_brake_m_s2: Pos = 2.0  # ... and then PX4's failsafe brakes the descent at least this hard
    safe_contact_speed_m_s: Pos = 0.8
    final_height_m: NonNeg = 0.4
    descent_pause_error_m: Pos = 0.3  # stop descending while the error is larger than this ...
    # ... or, nearer the deck, than this per m of height (a cone: a UAV that lags its setpoints in a
    # fast descent is centred before the last metre; 0: no cone), but never under descent_cone_floor_m.
    # On PX4 SITL the UAV drifts 0.1-0.2 m off during a fast descent (its EKF's velocity error changes):
    # the cone stops it (PX4 SITL at 0.4 / 1 m/s, 3 landings each at d97da31: 0.03-0.05 and 0.05-0.11 m
    # off with it, 0.02-0.06 and 0.13-0.15 m without). Out of the cone it climbs towards the height
    # whose cone holds the error (core.CONE_CLIMB_MAX_M_S), and above contact_height_m, a fresh tag
    # putting it out, it does not begin its touchdown; out when the tag goes below blind_height_m it
    # does not descend blind; out longer than descent_pause_max_s it goes around. The floor is about
    # how far off a UAV lands whose velocity loop barely follows small setpoints: 0.1 -> 0.07 took
    # lockstep sih-quadx with PX4 SITL's EKF on a pad at 0.4 / 1 m/s (8 seeds each, 0312bff) from
    # 0.080 / 0.079 m median to 0.049 / 0.048 m, 0.7 / 2.7 s slower (0.08: 0.055 / 0.065 m); the
    # landing benchmark's SIH row from p95 0.100 to 0.078 m, its gusty row from 0.152 to 0.122 m
    # (+0.8 s, +2.1 s; 188503a and 25761b6 against 0312bff). A floor under the error the PID can hold
    # near the deck stalls the descent till it goes around; resuming only well inside the cone
    # (hysteresis, 0.8 x) landed the gusty row 0.087 m off against 0.067 (lockstep, 16 seeds), so it
    # resumes as soon as it is inside
    descent_cone_per_m: NonNeg = 0.15
    descent_cone_floor_m: Pos = 0.07
    descent_pause_max_s: Pos = 8.0
    # the end: contact, then PX4's land
    touchdown_height_m: Pos = 0.12  # below this height above the deck: TOUCHDOWN
    touchdown_speed_m_s: Pos = 0.3
    # |vertical speed| under this while pressing down, blind: in contact (half touchdown_speed_m_s;
    # at 0.1 the EKF's own error, 0.08-0.13 m/s standing, kept two UAVs of 20 from it at 10 m/s)
    contact_speed_m_s: Pos = 0.15
    contact_hold_s: NonNeg = 0.3
    done_timeout_s: Pos = 15.0
    # on the deck (DONE): pressing down this fast in OFFBOARD winds PX4's thrust down to its land
    # detector's low-thrust threshold at once (on PX4 SITL a descent at 0.3 m/s onto the ground took
    # 10.4 s to "landed", at 0.6 m/s 1.3 s: scripts/px4_offboard_touchdown.py); PX4's disarm is asked
    # for once it says landed; forced after this long at the deck by the tag without a break (None:
    # never), where its detector cannot fire (a deck faster than LNDMC_XY_VEL_MAX; core._on_done)
    press_speed_m_s: Pos = 1.0
    force_disarm_after_s: Pos | None = 4.0
    # a lost tag
    tag_timeout_s: Pos = 0.25  # an observation older than this is not fresh
    coast_s: NonNeg = 1.0  # fly on the estimate this long before calling the tag lost
    blind_height_m: NonNeg = 0.35  # below this the descent goes on blind ...
    blind_max_s: NonNeg = 2.0  # ... for at most this long,
    # ... and while the UGV's own velocity is this close to the estimate; TOUCHDOWN flies the estimate's
    # velocity held this close to the UGV's fresh report (core._touchdown_feedforward)
    blind_velocity_mismatch_m_s: Pos = 0.3
    reacquire_climb_m_s: Pos = 1.0
    go_around_settle_s: NonNeg = 1.0  # a go-around for a contradicted estimate climbs till it holds this long
    reacquire_timeout_s: Pos = 20.0
    max_retries: Annotated[int, Field(ge=0)] = 3
    # stale or inconsistent inputs: the UGV's telemetry, the contact, the yaw
    ugv_stale_s: Pos = 0.5  # a UGV report older than this is stale (as the UAV's: actions/common.py)
    ugv_stale_timeout_s: Pos = 5.0  # SEARCH waits (hovering) this long for it, then ABORT
    # in contact: PX4 says landed, or the height above the deck (from the tag) under this and
    # still while commanding the descent, for contact_hold_s (core._contact)
    contact_height_m: Pos = 0.08
    # the UAV's reference point (its local position) above the deck when it stands on it: what height_m
    # reads there (0 in sim_autopilot and tests/landing_loop.py); touchdown and contact heights are above it
    rest_height_m: NonNeg = 0.0
    yaw_mode: YawMode = YawMode.HOLD
    ugv_heading_min_speed_m_s: Pos = 0.3  # ugv_heading: slower than this its course is noise: hold
    yaw_rate_max_rad_s: Pos = 0.5  # ugv_heading: the yaw setpoint turns no faster than this

    @model_validator(mode="after")
    def _contact_half_the_touchdown(self) -> LandingParams:
        if self.contact_speed_m_s > self.touchdown_speed_m_s / 2:  # else PX4's descent in the air is "still"
            raise ValueError(
                f"contact_speed_m_s ({self.contact_speed_m_s}) must be at most half touchdown_speed_m_s "
                f"({self.touchdown_speed_m_s})"
            )
        return self


PRESETS: dict[str, LandingParams] = {
    "default": LandingParams(),
    "paper": LandingParams(
        preset="paper",
        search_speed_m_s=3.0,
        search_position_gain_per_s=0.8,
        search_ugv_feedforward=False,
        estimator=EstimatorKind.PAPER,
        hold_still_while_estimating=True,
        min_estimate_samples=5,
        min_estimate_s=0.0,
        pid=PidGains(),  # P = 0.45, I = 0.05, D = 0.5
        max_horizontal_speed_m_s=3.0,
        follow_descent_rate_m_s=0.2,
        center_threshold_m=0.1,
        center_hold_s=1.0,
        error_source=ErrorSource.LAST_DETECTION,
        search_decel_m_s2=100.0,  # the paper: P control only
        descent_speed_m_s=0.3,  # the paper: constant
        final_descent_speed_m_s=0.3,
        final_height_m=1.0,
        kalman_meas_sigma_per_m=0.0,
        descent_pause_error_m=100.0,  # the paper descends regardless ...
        descent_cone_per_m=0.0,  # ... at every height
        coast_s=0.5,
        fuse_ugv_velocity=False,  # the paper: vision only
        velocity_bias_window_s=0.0,  # the paper flies the reported velocity as it is
    ),
}


def preset(name: str, **overrides) -> LandingParams:
    """A named preset with field overrides, validated (pydantic ValidationError on bad values)."""
    if name not in PRESETS:
        raise KeyError(f"unknown landing preset {name!r}; known: {', '.join(PRESETS)}")
    base = PRESETS[name].model_dump()
    for key, value in overrides.items():
        base[key] = (
            {**base[key], **value} if isinstance(value, dict) and isinstance(base.get(key), dict) else value
        )
    return LandingParams.model_validate(base)
