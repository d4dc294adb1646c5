"""The landing phase machine: SEARCH -> ESTIMATE -> FOLLOW -> DESCEND -> TOUCHDOWN -> DONE.

Pure and synchronous: ``LandingCore.step(inputs, t_s)`` returns the velocity setpoint (local NED)
and what to ask of the vehicle; nothing here reads a clock or does I/O. Every phase has a
timeout, and every transition (or refusal to make one) carries its reason.

A lost tag: coast on the estimate for ``coast_s``; below ``blind_height_m`` the descent goes on
blind for at most ``blind_max_s`` (the nested marker keeps that segment short); otherwise
REACQUIRE (climb towards the search altitude over the estimated UGV position) up to
``max_retries`` times, then ABORT to a hover at the search altitude. It never descends blind
from high up. A descent out of its cone climbs back into it; out too long (``descent_pause_max_s``),
or not down within ``descend_timeout_s`` (once; the second time ABORT), it goes around.

Stale inputs: a UGV report older than ``ugv_stale_s`` stops the search where it is (hovering at
the search altitude) for at most ``ugv_stale_timeout_s``, then ABORT; once the tag is tracked the
landing goes on by vision, without the report's velocity. ``LandingOutput.note`` says so when the
report goes stale and when it is fresh again. Contact takes evidence that a paused hover cannot
give (``_contact``). The yaw setpoint is held from the first step, the land command (``yaw_mode``).

Rejected tag fixes (the tracker's innovation gate) are said when they start, then at most once every
REJECTIONS_SAID_EVERY_S with how many more there were: a wrong marker in every frame is not a note a frame.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import deque
from dataclasses import dataclass

from ..vision.transform import TagObservation
from .controller import HorizontalPid, clamp_norm, vertical_velocity
from .estimators import (
    FixResult,
    FrameJumpDetector,
    JumpKind,
    KalmanTracker,
    ManoeuvreDetector,
    PaperLeastSquares,
    UgvEstimate,
    VelocityBias,
)
from .params import ErrorSource, EstimatorKind, LandingParams, YawMode

CLIMB_MAX_M_S = 1.5
CLIMBED_TOLERANCE_M = 0.2  # a go-around that climbs to a height is there this close under it
STALE_SPREAD_M_S = 1.0  # a stale UGV report's acquisition gate widens by its speed plus this, a second
TRACK_MISMATCH_S = 0.5  # the track off the UGV's reported velocity this long: not the deck's
FRAME_JUMPS_KEPT = 8  # the last frame jumps, for the tag fixes still in flight from before them
REFINED_SAID_M = 0.05  # a frame jump's size corrected by more than this is said
REJECTIONS_SAID_EVERY_S = 1.0
SEARCH_VERTICAL_MAX_M_S = 1.5
INTEGRAL_FADE_S = 0.5  # the PID's integral fades this fast while the UGV manoeuvres
PAUSE_HOLD_MAX_M_S = 0.3  # a paused descent holds its height no harder than this
CONE_CLIMB_MAX_M_S = 0.2  # out of the descent's cone, it climbs back into it no faster than this
# TOUCHDOWN corrects the error at most this fast on top of the deck's velocity: a UAV at its feet is
# not sent dashing after a marker suddenly far (a slide off the deck; on PX4 SITL's static ground,
# the pad driving on after the touchdown)
TOUCHDOWN_CORRECTION_MAX_M_S = 1.0
# a forced disarm only standing level on the deck, moving with it, the tag under the UAV
FORCE_DISARM_TILT_MAX_DEG = 10.0
FORCE_DISARM_REL_SPEED_MAX_M_S = 0.3
FORCE_DISARM_ERROR_MAX_M = 0.25
PRESS_CLEARANCE_M = 0.03  # the tag puts the UAV this close to the deck: pressed down, at it
CONTACT_STILL_M = 0.02  # the tag's clearance moving less than this over contact_hold_s: still
CONTACT_SETTLE_S = 1.0  # blind, a TOUCHDOWN's stillness counts from this long in (or its descent read)
DESCENT_READ_FRACTION = 0.8  # x touchdown_speed_m_s: the EKF's vz reads TOUCHDOWN's descent
BLIND_CONTACT_MARGIN_M = 0.1  # blind, the descent read then stopped: over touchdown_height_m by this
# the UGV's reports off the estimate for two reports and this long to count (at 10 Hz, with jitter)
CONTRADICTION_PERSIST_S = 0.05
FALLING_M_S = 1.0  # on the deck, a descent this fast is a fall (PX4 SITL's EKF, standing, reads up to 0.6)


class Phase(enum.StrEnum):
    SEARCH = "search"
    ESTIMATE = "estimate"
    FOLLOW = "follow"
    DESCEND = "descend"
    REACQUIRE = "reacquire"
    TOUCHDOWN = "touchdown"
    DONE = "done"
    ABORT = "abort"


class Request(enum.StrEnum):
    NONE = "none"
    # on every tick they hold (not asked once): on the deck, PX4 says it landed: disarm; on it long,
    # level and with the deck, PX4 not sure: stop the motors
    DISARM = "disarm"
    FORCE_DISARM = "force_disarm"
    LAND = "land"  # no contact seen in time: PX4's Land finishes (land detector, disarm)
    HOLD = "hold"  # aborted: hover here


STANDING = (Request.DISARM, Request.FORCE_DISARM)  # requests that hold tick by tick, never asked once


@dataclass(frozen=True, slots=True)
class UavState:
    """What the UAV reports (its local NED frame)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float = 0.0
    landed: bool = False
    tilt_deg: float = 0.0  # of its body z from the vertical


@dataclass(frozen=True, slots=True)
class UgvReport:
    """What the UGV reports, in the UAV's local NED frame: the top of its deck, and its velocity."""

    t_s: float
    deck_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class LandingInputs:
    uav: UavState
    ugv: UgvReport | None = None
    tags: tuple[TagObservation, ...] = ()


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    old: Phase
    new: Phase
    reason: str


@dataclass(frozen=True, slots=True)
class LandingOutput:
    t_s: float
    phase: Phase
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    request: Request
    error_ne_m: tuple[float, float] | None  # tag minus UAV, horizontal
    height_m: float | None  # UAV reference point above the deck
    estimate: UgvEstimate | None
    transition: Transition | None
    tag_fresh: bool
    note: str | None = None  # news that is not a transition (the UGV's telemetry stale, fresh again)
    track_dropped: bool = False  # the track was not the deck's: whatever the camera tracks is not either


def make_estimator(p: LandingParams):
    if p.estimator is EstimatorKind.PAPER:
        return PaperLeastSquares(p.converge_m_s, p.min_estimate_samples)
    return KalmanTracker(
        p.kalman_accel_sigma_m_s2, p.kalman_meas_sigma_m, p.converge_m_s, p.min_estimate_samples,
        p.kalman_history_s, p.kalman_gate_nis, p.kalman_gate_reinit_fixes, p.kalman_gate_sigma_floor_m,
        p.kalman_reinit_vel_sigma_m_s,
    )  # fmt: skip


class LandingCore:
    def __init__(self, params: LandingParams):
        self._handlers = {  # each phase's step: (t, inputs, estimate) -> (velocity setpoint, request)
            Phase.SEARCH: self._on_search,
            Phase.ESTIMATE: self._on_estimate,
            Phase.FOLLOW: self._on_follow,
            Phase.DESCEND: self._on_descend,
            Phase.REACQUIRE: self._on_reacquire,
            Phase.TOUCHDOWN: self._on_touchdown,
            Phase.DONE: self._on_done,
            Phase.ABORT: self._on_abort,
        }
        self.p = params
        self.phase = Phase.SEARCH
        self.transitions: list[Transition] = []
        self.retries = 0
        self.estimator = make_estimator(params)
        self.pid = HorizontalPid(params.pid, params.max_horizontal_speed_m_s)
        self._phase_t0: float | None = None
        self._t_prev: float | None = None
        self._last_tag: TagObservation | None = None
        self._tag_t: float = -math.inf  # when the last tag was seen (capture time)
        self._deck_down_m: float | None = None
        self._href: float | None = None
        self._centered_since: float | None = None
        self._contact_since: float | None = None
        self._contact_c0: float | None = None  # the clearance where the contact's hold began
        self._descending_t = -math.inf  # when the EKF's vz last read the touchdown's descent
        self._off_since: float | None = None  # the UGV's reports off the estimate since (report time) ...
        self._off_reports = 0  # ... so many of them
        self._off_last_t = -math.inf  # the last report the check judged
        self._off_checked = False  # this step judged the UGV's reports against the estimate
        self._land_anyway = False  # DONE without a contact seen: PX4's Land finishes
        self._blind_since: float | None = None
        self._pause_h: float | None = None  # DESCEND paused (the error outside the cone) at this height ...
        self._paused_since: float | None = None  # ... since then (kept while the tag flickers)
        self._inside_since: float | None = None  # ... and back inside it since then
        self._settle = False  # REACQUIRE waits for the UGV's reports to stop contradicting the estimate
        self._descend_timed_out = False  # a descent has gone around at descend_timeout_s (once only)
        self._climb_to_m: float | None = None  # ... or climbs to this height above the deck first
        self._mismatch_since: float | None = None  # the track off the UGV's reported velocity since
        self._mismatch_said: tuple = ((0.0, 0.0), (0.0, 0.0))  # (the track's, the UGV's) when dropped
        self._track_dropped = False  # this step dropped the track: its output has no estimate
        self._mismatch_checked = False  # this step judged the track's velocity
        self._prev_err: tuple[float, tuple[float, float]] | None = None
        self._err_rate = (0.0, 0.0)
        self._requested = Request.NONE
        self._fused_t = -math.inf
        self._manoeuvre = ManoeuvreDetector(
            params.ugv_manoeuvre_accel_m_s2, params.ugv_manoeuvre_window_s, params.ugv_accel_input_max_m_s2
        )
        self._contradicted_t = -math.inf  # when the UGV's reports last contradicted the estimate
        self._manoeuvre_t = -math.inf  # when the UGV was last seen manoeuvring
        self._pending: Transition | None = None
        self._notes: list[str] = []  # for this tick's output
        self._ugv_stale_since: float | None = None
        self._ugv_report: UgvReport | None = None  # this step's
        self._yaw_sp_rad: float | None = None  # the yaw setpoint, from the first step's yaw
        self._yaw_t: float | None = None
        p = params
        self._frame = FrameJumpDetector(p.frame_jump_m, p.frame_jump_max_gap_s, p.frame_jump_jitter_s)
        self._bias = VelocityBias(
            p.velocity_bias_window_s, p.velocity_bias_max_m_s, p.velocity_bias_rate_m_s2
        )
        self._jumps: deque[tuple[float, float, float, float]] = deque(maxlen=FRAME_JUMPS_KEPT)  # t, n, e, d
        self._rejections_unsaid = 0  # rejected tag fixes not said yet ...
        self._rejections_said_t = -math.inf  # ... since this tick

    # -- bookkeeping ------------------------------------------------------------------------------
    def _go(self, t: float, new: Phase, reason: str) -> None:
        tr = Transition(t, self.phase, new, reason)
        self.transitions.append(tr)
        self._pending = tr
        self.phase = new
        self._phase_t0 = t
        self._centered_since = None
        self._contact_since = self._contact_c0 = None
        self._blind_since = None
        self._pause_h = self._paused_since = self._inside_since = None
        self._settle = False
        self._climb_to_m = None
        if new in (Phase.FOLLOW, Phase.ESTIMATE):
            self.pid.reset()
        if new is Phase.ESTIMATE:
            self._href = None  # lowered from wherever the tag was found

    def _elapsed(self, t: float) -> float:
        return t - (self._phase_t0 if self._phase_t0 is not None else t)

    def _ingest(self, tag: TagObservation, t: float) -> None:
        tag = self._in_current_frame(tag)
        stamp = tag.capture_time_s if self.p.error_source is ErrorSource.PREDICTED else t
        if isinstance(self.estimator, KalmanTracker):
            p = self.p
            sigma = (
                p.kalman_meas_sigma_m
                + p.kalman_meas_sigma_per_m * max(tag.rel_ned_m[2], 0.0)
                + p.kalman_meas_sigma_off_axis * tag.horizontal_distance_m
            )
            far = self._far_from_ugv(tag, t)
            result = self.estimator.update(stamp, tag.local_ned_m[0], tag.local_ned_m[1], sigma, not far)
            if result is FixResult.REJECTED:  # an outlier: not a sighting at all (nor a deck height)
                if self._rejections_unsaid == 0 and t - self._rejections_said_t >= REJECTIONS_SAID_EVERY_S:
                    when = f"tag fix at {tag.capture_time_s:.2f} s"
                    why = (
                        "off the track (innovation gate)" if self.estimator.t is not None else "no track yet"
                    )
                    if far:
                        why += f", {far:.1f} m from the UGV's reported deck: no new track from it"
                    self._say(f"{when} rejected: {why}")
                    self._rejections_said_t = t
                else:  # said with the count, at most once every REJECTIONS_SAID_EVERY_S
                    self._rejections_unsaid += 1
                return
            if result is FixResult.REINIT:
                why = f"{p.kalman_gate_reinit_fixes} tag fixes in a row off the track"
                self._say(f"{why}: the UGV track restarted from them (its velocity kept)")
                self.pid.reset()  # the error steps with the track: nothing the integral should learn
        else:
            self.estimator.update(stamp, tag.local_ned_m[0], tag.local_ned_m[1])
        self._deck_down_m = tag.local_ned_m[2]
        if self._last_tag is None or tag.capture_time_s > self._last_tag.capture_time_s:
            if self.p.error_source is ErrorSource.LAST_DETECTION:  # the paper's per-sample D
                err = (tag.rel_ned_m[0], tag.rel_ned_m[1])
                if self._prev_err is not None and stamp > self._prev_err[0]:
                    dt = stamp - self._prev_err[0]
                    self._err_rate = (
                        (err[0] - self._prev_err[1][0]) / dt,
                        (err[1] - self._prev_err[1][1]) / dt,
                    )
                self._prev_err = (stamp, err)
            self._last_tag = tag
            self._tag_t = tag.capture_time_s

    def _far_from_ugv(self, tag: TagObservation, t: float) -> float:
        """How far the fix is from the UGV's reported deck, if beyond ``acquire_gate_m`` (else 0). A
        stale report widens the gate by how far the UGV may have gone since: its reported speed plus
        STALE_SPREAD_M_S, over the report's age (no report ever: no gate)."""
        ugv = self._ugv_report
        if ugv is None:
            return 0.0
        gate = self.p.acquire_gate_m
        if self._ugv_stale(t, ugv):
            speed = math.hypot(*ugv.vel_ned_m_s[:2]) if ugv.vel_ned_m_s is not None else 0.0
            gate += (t - ugv.t_s) * (speed + STALE_SPREAD_M_S)
        d = math.hypot(tag.local_ned_m[0] - ugv.deck_ned_m[0], tag.local_ned_m[1] - ugv.deck_ned_m[1])
        return d if d > gate else 0.0

    def _follow_frame(self, uav: UavState) -> UavState:
        """Follow a jump of the UAV's local frame: PX4 shifts its local position when its EKF resets
        (the position steps, the velocity does not: Ekf::resetHorizontalPositionTo, PX4's
        src/modules/ekf2/EKF/). Seen in consecutive states whose position change differs from their
        mean velocity x dt by more than frame_jump_m, and the two states after it keep the step (a
        late state comes back: FrameJumpDetector; the state's t_s is when it arrived); then the
        track, the deck and the last tag move with the frame, and so do the fixes still in flight from
        before it (_in_current_frame), so the error the PID sees does not step. It is followed two
        states after it (20 ms at 100 Hz), before any fix captured after it has arrived (a frame's
        latency is more).

        The state returned is the one to fly by: a state that arrived late (its position behind the
        states before it along its velocity) moved on by its velocity x how late (at most
        frame_jump_jitter_s), to where the UAV is at its stamp, the time the core steps on; while a
        candidate jump is being confirmed (any inconsistency over frame_jump_m, along the flight too:
        a late state, or a jump), where the states before it put the UAV, in the frame of the track."""
        jump = self._frame.update(uav.t_s, uav.pos_ned_m, uav.vel_ned_m_s)
        held = self._frame.held_ned_m
        if held != (0.0, 0.0, 0.0):
            uav = dataclasses.replace(
                uav, pos_ned_m=tuple(a + b for a, b in zip(uav.pos_ned_m, held, strict=True))
            )
        if jump is None:
            return uav
        self._bias.reset()  # a step of the position, not a speed
        by = jump.shift_ned_m
        self.estimator.shift(by[0], by[1])
        # a correction is for what is in the old frame: not a tag (nor its deck) seen since the jump
        old = jump.kind is JumpKind.NEW or self._last_tag is None or self._last_tag.capture_time_s < jump.t_s
        if old and self._deck_down_m is not None:
            self._deck_down_m += by[2]
        if old and self._last_tag is not None:
            self._last_tag = self._shifted(self._last_tag, by)
        dn, de, dd = jump.jump_ned_m
        kept = [j for j in self._jumps if j[0] != jump.t_s]
        if jump.kind is not JumpKind.UNDONE:
            kept.append((jump.t_s, dn, de, dd))
        self._jumps = deque(sorted(kept), maxlen=FRAME_JUMPS_KEPT)
        size = "({:+.2f}, {:+.2f}, {:+.2f}) m".format(*(round(x, 2) + 0.0 for x in (dn, de, dd)))  # no -0.00
        if jump.kind is JumpKind.NEW:
            self._say(f"the UAV's local frame jumped {size} (EKF reset): followed")
        elif jump.kind is JumpKind.UNDONE:
            self._say(f"the frame jump at {jump.t_s:.2f} s undone: the states after it did not keep it")
        elif math.hypot(*by) > REFINED_SAID_M:
            self._say(f"the frame jump refined to {size} (later states)")
        return uav

    def pose_ned_m(self, uav: UavState) -> tuple[float, float, float]:
        """Where the UAV is at ``uav``'s stamp in ``uav``'s own frame, as the next ``step`` on it will
        judge it: a late state moved on by its velocity x how late (at most frame_jump_jitter_s). For the
        vision's poses (a tag captured during a stall paired with the raw late state sits v x late
        behind). Pure: the frame-jump detector is asked on a copy; a state already stepped on: its own."""
        frame = self._frame.copy()
        frame.update(uav.t_s, uav.pos_ned_m, uav.vel_ned_m_s)
        return tuple(a + b for a, b in zip(uav.pos_ned_m, frame.behind_ned_m, strict=True))

    @staticmethod
    def _shifted(tag: TagObservation, by_ned_m: tuple[float, ...]) -> TagObservation:
        local = tuple(a + b for a, b in zip(tag.local_ned_m, by_ned_m, strict=True))
        return dataclasses.replace(tag, local_ned_m=local)

    def _in_current_frame(self, tag: TagObservation) -> TagObservation:
        """A fix captured before a frame jump was computed in the old frame: moved by every jump since."""
        if tag is self._last_tag:  # kept in the current frame already
            return tag
        shift = [0.0, 0.0, 0.0]
        for t_jump, *jump in self._jumps:
            if tag.capture_time_s < t_jump:
                shift = [a + b for a, b in zip(shift, jump, strict=True)]
        return self._shifted(tag, shift) if any(shift) else tag

    def _fresh(self, t: float) -> bool:
        return t - self._tag_t <= self.p.tag_timeout_s

    def _height(self, uav: UavState) -> float | None:
        if self._deck_down_m is None:
            return None
        return self._deck_down_m - uav.pos_ned_m[2]

    def _error(self, uav: UavState, est: UgvEstimate | None) -> tuple[float, float] | None:
        if self.p.error_source is ErrorSource.LAST_DETECTION:
            if self._last_tag is None:
                return None
            return self._last_tag.rel_ned_m[0], self._last_tag.rel_ned_m[1]
        if est is not None:
            return est.pos_ne_m[0] - uav.pos_ned_m[0], est.pos_ne_m[1] - uav.pos_ned_m[1]
        if self._last_tag is not None:
            return self._last_tag.local_ned_m[0] - uav.pos_ned_m[0], self._last_tag.local_ned_m[
                1
            ] - uav.pos_ned_m[1]
        return None

    def _error_rate(self, uav: UavState, est: UgvEstimate | None) -> tuple[float, float]:
        if self.p.error_source is ErrorSource.LAST_DETECTION:
            return self._err_rate
        if est is None:
            return 0.0, 0.0
        return est.vel_ne_m_s[0] - uav.vel_ned_m_s[0], est.vel_ne_m_s[1] - uav.vel_ned_m_s[1]

    # -- the step -------------------------------------------------------------------------------
    def step(self, inputs: LandingInputs, t_s: float) -> LandingOutput:
        if self._phase_t0 is None:
            self._phase_t0 = t_s
        uav = self._follow_frame(inputs.uav)
        bn, be = self._bias.update(uav.t_s, uav.pos_ned_m[:2], uav.vel_ned_m_s[:2])
        if bn or be:  # the phases judge the UAV by its true speed; PX4 flies the biased one
            vn, ve, vd = uav.vel_ned_m_s
            uav = dataclasses.replace(uav, vel_ned_m_s=(vn - bn, ve - be, vd))
        if uav is not inputs.uav:
            inputs = dataclasses.replace(inputs, uav=uav)
        self._ugv_report = inputs.ugv
        for tag in sorted(inputs.tags, key=lambda o: o.capture_time_s):
            self._ingest(tag, t_s)
        self._say_rejections(t_s)
        if inputs.ugv is not None and self._deck_down_m is None:
            self._deck_down_m = inputs.ugv.deck_ned_m[2]
        self._use_ugv_velocity(t_s, inputs.ugv)
        uav = inputs.uav
        if uav.vel_ned_m_s[2] >= DESCENT_READ_FRACTION * self.p.touchdown_speed_m_s:
            self._descending_t = t_s
        est = self.estimator.estimate(t_s)
        self._mismatch_checked = self._off_checked = False
        vel, request = self._handlers[self.phase](t_s, inputs, est)
        if not self._mismatch_checked:  # its persistence counts on consecutive ticks judged
            self._mismatch_since = None
        if not self._off_checked:  # and so does the blind segment's
            self._off_since, self._off_reports = None, 0
        dropped, self._track_dropped = self._track_dropped, False
        if dropped:
            est = None
        if vel is not None and (bn or be):
            vel = (vel[0] + bn, vel[1] + be, vel[2])
        self._t_prev = t_s
        if request is not Request.NONE and request not in STANDING:  # asked once
            request, self._requested = (Request.NONE if request is self._requested else request), request
        self._watch_ugv(t_s, inputs.ugv)
        tr, self._pending = self._pending, None
        note, self._notes = "; ".join(self._notes) or None, []
        err = self._error(uav, est)
        yaw = self._yaw_setpoint(t_s, uav, inputs.ugv, est)
        return LandingOutput(
            t_s,
            self.phase,
            vel,
            yaw,
            request,
            err,
            self._height(uav),
            est,
            tr,
            self._fresh(t_s),
            note,
            dropped,
        )

    def _use_ugv_velocity(self, t_s: float, ugv: UgvReport | None) -> None:
        """The UGV's own velocity report: into the tracker as a measurement (its errors are
        correlated in time: at a low rate, as independent samples), and to the manoeuvre detector,
        whose turn (its acceleration across the course) drives the tracker's prediction once it is
        ugv_accel_input_min_m_s2 (up to ugv_accel_input_max_m_s2: over it, a manoeuvre)."""
        p = self.p
        if not isinstance(self.estimator, KalmanTracker):
            return
        v = self._ugv_velocity_ne(t_s, ugv)
        if v is None:  # a stale report is not news
            self._manoeuvre.reset()
            self.estimator.set_accel(t_s, 0.0, 0.0)
            return
        if p.fuse_ugv_velocity and ugv.t_s >= self._fused_t + p.ugv_velocity_period_s:
            self._fused_t = ugv.t_s
            self.estimator.fuse_velocity(t_s, v[0], v[1], p.ugv_velocity_sigma_m_s)
        self._manoeuvre.update(ugv.t_s, v[0], v[1])
        if self._manoeuvre.active:
            self._manoeuvre_t = t_s
        m, least = self._manoeuvre, p.ugv_accel_input_min_m_s2
        turning = m.accel_t_s is not None and least is not None and math.hypot(*m.turn_accel_ne_m_s2) >= least
        # the turn's acceleration from the time it is the slope at (the window's mean report time)
        at = m.accel_t_s if m.accel_t_s is not None else t_s
        self.estimator.set_accel(at, *(m.turn_accel_ne_m_s2 if turning else (0.0, 0.0)))

    def _track(self, t: float, uav: UavState, est: UgvEstimate | None,
               feedforward_ne_m_s: tuple[float, float] | None = None):  # fmt: skip
        """PID on the error, plus the estimate's velocity as feedforward (or ``feedforward_ne_m_s``)."""
        err = self._error(uav, est) or (0.0, 0.0)
        ff = est.vel_ne_m_s if est is not None else (0.0, 0.0)
        rate = self._error_rate(uav, est)
        if feedforward_ne_m_s is not None:  # and the error's rate against it, not the estimate
            ff = feedforward_ne_m_s
            rate = (ff[0] - uav.vel_ned_m_s[0], ff[1] - uav.vel_ned_m_s[1])
        # a UGV that brakes or starts: the integral learnt the lag at its old speed; it fades
        fade = INTEGRAL_FADE_S if self._manoeuvre.active else None
        return self.pid.step(t, err, rate, ff, fade), err

    def _vertical_to(self, uav: UavState, height_ref: float, limit: float = SEARCH_VERTICAL_MAX_M_S) -> float:
        h = self._height(uav)
        return 0.0 if h is None else vertical_velocity(h, height_ref, self.p.vertical_gain_per_s, limit)

    def _lost(self, t: float) -> bool:
        """The tag has not been seen for longer than the coast time."""
        return t - self._tag_t > self.p.tag_timeout_s + self.p.coast_s

    def _retry(self, t: float, why: str) -> None:
        self.retries += 1
        if self.retries > self.p.max_retries:
            self._go(t, Phase.ABORT, f"{why}; {self.p.max_retries} re-acquisitions used up")
        else:
            self._go(
                t, Phase.REACQUIRE, f"{why}; re-acquiring (attempt {self.retries} of {self.p.max_retries})"
            )

    # -- stale inputs, contact, yaw ---------------------------------------------------------------
    def _say(self, note: str) -> None:
        self._notes.append(note)

    def _say_rejections(self, t: float) -> None:
        """Say the rejected tag fixes not said yet, REJECTIONS_SAID_EVERY_S after the last such note."""
        n, since = self._rejections_unsaid, self._rejections_said_t
        if n and t - since >= REJECTIONS_SAID_EVERY_S:
            fixes = "fix" if n == 1 else "fixes"
            self._say(f"{n} more tag {fixes} rejected in {t - since:.1f} s (off the track, or no track)")
            self._rejections_unsaid, self._rejections_said_t = 0, t

    def _ugv_stale(self, t: float, ugv: UgvReport | None) -> bool:
        """The UGV's report is older than ugv_stale_s (its t_s: when it was received, on the clock of
        the UAV's state; actions/land_on_ugv.py ugv_report)."""
        return ugv is not None and t - ugv.t_s > self.p.ugv_stale_s

    def _estimate_at_report(self, ugv: UgvReport, est: UgvEstimate) -> tuple[float, float]:
        """The estimate's velocity at the UGV report's own stamp, to hold against the report: in a
        turn, a report a period old is that much of the turn behind the estimate at now."""
        at = self.estimator.estimate(ugv.t_s) if isinstance(self.estimator, KalmanTracker) else None
        return (at or est).vel_ne_m_s

    def _ugv_velocity_ne(self, t: float, ugv: UgvReport | None) -> tuple[float, float] | None:
        """The UGV's own reported horizontal velocity, while its report is fresh; else None."""
        if ugv is None or ugv.vel_ned_m_s is None or self._ugv_stale(t, ugv):
            return None
        return ugv.vel_ned_m_s[0], ugv.vel_ned_m_s[1]

    def _watch_ugv(self, t: float, ugv: UgvReport | None) -> None:
        """Say once when the UGV's report goes stale, and once when it is fresh again."""
        if ugv is None:
            return
        p, stale = self.p, self._ugv_stale(t, ugv)
        fusing = p.fuse_ugv_velocity and isinstance(self.estimator, KalmanTracker)
        if stale and self._ugv_stale_since is None:
            self._ugv_stale_since = t
            what = f"UGV telemetry stale (its last report {t - ugv.t_s:.2f} s old)"
            if self.phase is Phase.SEARCH:
                self._say(f"{what}: hovering at the search altitude, at most {p.ugv_stale_timeout_s:.0f} s")
            elif self.phase in (Phase.DONE, Phase.ABORT):
                self._say(what)
            else:
                self._say(f"{what}: going on by vision" + (", its velocity not fused" if fusing else ""))
        elif not stale and self._ugv_stale_since is not None:
            what = f"UGV telemetry fresh again after {t - self._ugv_stale_since:.1f} s"
            self._ugv_stale_since = None
            if self.phase is Phase.SEARCH:
                self._say(f"{what}: resuming the approach")
            elif fusing and self.phase not in (Phase.DONE, Phase.ABORT):
                self._say(f"{what}: its velocity fused again")
            else:
                self._say(what)

    def _clearance(self, uav: UavState) -> float | None:
        """The UAV's feet above the deck: its height, the deck's from the tags, less rest_height_m (its
        reference point above the deck when it stands on it). None before any tag: the UGV's GPS
        altitude is no measure of centimetres."""
        h = self._height(uav)
        return None if h is None or self._last_tag is None else h - self.p.rest_height_m

    def _contact(self, t: float, uav: UavState) -> str | None:
        """Why the UAV is on the deck, or None: evidence that a hover cannot give.

        A small |vz| alone is also what a paused descent or a hover gives. PX4's landed state
        (ON_GROUND) is taken unless the clearance puts the UAV at touchdown_height_m or more (a false
        "landed" in the air: its low-thrust, no-motion conditions can hold in a hover,
        MulticopterLandDetector.cpp below). PX4 sends no more over MAVLink: EXTENDED_SYS_STATE's
        LANDING is an auto mode's land setpoint, never offboard, and ground_contact / maybe_landed
        stay inside PX4 (src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp, src/modules/
        land_detector/MulticopterLandDetector.cpp); MAVSDK's telemetry has no thrust. Short of
        landed: the clearance under contact_height_m and still for contact_hold_s while TOUCHDOWN
        commands the descent (touchdown_speed_m_s down, so a UAV in the air would move).

        With the tag fresh, still is its clearance within CONTACT_STILL_M of where the hold began
        (PX4 SITL's EKF, standing, reads a sinking of 0.1-0.4 m/s). Blind, it is the EKF's |vz|
        under contact_speed_m_s, at most half the descent commanded, once the EKF has read that
        descent (DESCENT_READ_FRACTION of it) in this phase: in the air PX4 holds its estimate's vz
        at the setpoint, so a descent read and then stopped is the deck stopping it (half of the
        ground contact of MulticopterLandDetector.cpp, |vz| under LNDMC_Z_VEL_MAX while told to
        descend faster; its low thrust MAVSDK cannot see). The EKF's height drifts from the last
        tag's (on a car's roof in lockstep it rose 0.13 m in 1.3 s while the UAV stood), so then
        the clearance need only be within touchdown_height_m + BLIND_CONTACT_MARGIN_M of the deck
        (further under it is beside it). Without the descent read (a TOUCHDOWN begun at the deck, or
        slowly), the stillness counts from CONTACT_SETTLE_S into the phase, the clearance within
        contact_height_m."""
        p = self.p
        c = self._clearance(uav)
        if uav.landed and (c is None or c < p.touchdown_height_m) and uav.vel_ned_m_s[2] <= FALLING_M_S:
            return "PX4 reports it landed"
        camera = self._fresh(t)
        descended = not camera and self._phase_t0 is not None and self._descending_t >= self._phase_t0
        near = p.touchdown_height_m + BLIND_CONTACT_MARGIN_M if descended else p.contact_height_m
        settling = not camera and not descended and self._elapsed(t) < CONTACT_SETTLE_S
        if c is None or abs(c) >= near or settling:  # far under the deck: beside it, on the ground
            self._contact_since = self._contact_c0 = None
            return None
        if self._contact_since is None or self._contact_c0 is None:
            self._contact_since, self._contact_c0 = t, c
        moved = (
            abs(c - self._contact_c0) > CONTACT_STILL_M
            if camera
            else abs(uav.vel_ned_m_s[2]) >= p.contact_speed_m_s
        )
        if moved:
            self._contact_since, self._contact_c0 = t, c  # the hold begins again here
            return None
        if t - self._contact_since < p.contact_hold_s:
            return None
        how = f"within {CONTACT_STILL_M} m by the tag" if camera else f"|vz| under {p.contact_speed_m_s} m/s"
        if descended:
            how += ", its descent read, then stopped"
        return f"{max(c, 0.0):.2f} m above it, still ({how}) for {p.contact_hold_s} s"

    def _yaw_setpoint(self, t: float, uav: UavState, ugv: UgvReport | None, est: UgvEstimate | None) -> float:
        """The yaw to fly (rad, NED): the measured yaw at the first step (the land command), held; in
        ugv_heading mode turned, no faster than yaw_rate_max_rad_s, towards the UGV's course while it
        moves faster than ugv_heading_min_speed_m_s (else held where it is)."""
        p = self.p
        if self._yaw_sp_rad is None:
            self._yaw_sp_rad = uav.yaw_rad
        elif p.yaw_mode is YawMode.UGV_HEADING:
            course = self._ugv_course(t, ugv, est)
            if course is not None:
                limit = p.yaw_rate_max_rad_s * max(t - self._yaw_t, 0.0)
                turn = min(max(math.remainder(course - self._yaw_sp_rad, math.tau), -limit), limit)
                self._yaw_sp_rad = math.remainder(self._yaw_sp_rad + turn, math.tau)
        self._yaw_t = t
        return self._yaw_sp_rad

    def _ugv_course(self, t: float, ugv: UgvReport | None, est: UgvEstimate | None) -> float | None:
        """The UGV's course over the ground (rad, NED): from the converged estimate, else from its fresh
        report; None while it is slower than ugv_heading_min_speed_m_s."""
        v = est.vel_ne_m_s if est is not None and est.converged else self._ugv_velocity_ne(t, ugv)
        if v is None:
            return None
        return math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > self.p.ugv_heading_min_speed_m_s else None

    # -- phases ---------------------------------------------------------------------------------
    def _on_search(self, t: float, inputs: LandingInputs, est):
        p, uav, ugv = self.p, inputs.uav, inputs.ugv
        if self._fresh(t):
            tag = self._last_tag
            h = self._height(uav)
            self._go(
                t,
                Phase.ESTIMATE,
                f"tag {tag.marker_id} seen, {tag.horizontal_distance_m:.1f} m away at {h:.1f} m",
            )
            self.estimator.reset()
            self._ingest(tag, t)
            return self._on_estimate(t, inputs, self.estimator.estimate(t))
        if self._elapsed(t) > p.search_timeout_s:
            self._go(t, Phase.ABORT, f"no tag within the search timeout ({p.search_timeout_s:.0f} s)")
            return self._on_abort(t, inputs, est)
        if ugv is None:
            return (0.0, 0.0, self._vertical_to(uav, p.search_altitude_m)), Request.NONE
        if self._ugv_stale(t, ugv):  # do not chase the last report: hover, for a bounded time
            age = t - ugv.t_s
            if min(age - p.ugv_stale_s, self._elapsed(t)) > p.ugv_stale_timeout_s:
                why = f"UGV telemetry stale (no report for {age:.1f} s): nothing to search at"
                self._go(t, Phase.ABORT, f"{why}, {p.ugv_stale_timeout_s:.0f} s waited")
                return self._on_abort(t, inputs, est)
            return (0.0, 0.0, self._vertical_to(uav, p.search_altitude_m)), Request.NONE
        dn, de = ugv.deck_ned_m[0] - uav.pos_ned_m[0], ugv.deck_ned_m[1] - uav.pos_ned_m[1]
        ff = ugv.vel_ned_m_s[:2] if (p.search_ugv_feedforward and ugv.vel_ned_m_s) else (0.0, 0.0)
        # towards the UGV: P on the distance, no faster than it can stop in (sqrt(2 a d)), plus its velocity
        d = math.hypot(dn, de)
        speed = min(
            p.search_speed_m_s, p.search_position_gain_per_s * d, math.sqrt(2 * p.search_decel_m_s2 * d)
        )
        scale = speed / d if d > 1e-6 else 0.0
        vn, ve = dn * scale + ff[0], de * scale + ff[1]
        n = math.hypot(vn, ve)
        if n > p.search_speed_m_s:
            vn, ve = vn * p.search_speed_m_s / n, ve * p.search_speed_m_s / n
        return (vn, ve, self._vertical_to(uav, p.search_altitude_m)), Request.NONE

    def _on_estimate(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        if est is not None and est.converged and self._elapsed(t) >= p.min_estimate_s:
            v = est.vel_ne_m_s
            agrees = self._track_agrees(t, inputs.ugv, est)
            if agrees is None:
                return self._drop_track(t, inputs)
            if not agrees:  # converged, but not (yet) moving as the UGV says it does: wait, no lower
                vn, ve = (0.0, 0.0) if p.hold_still_while_estimating else self._track(t, uav, est)[0]
                return (vn, ve, 0.0), Request.NONE
            why = f"UGV velocity ({v[0]:+.2f}, {v[1]:+.2f}) m/s converged (+-{est.vel_sigma_m_s:.3f})"
            self._go(t, Phase.FOLLOW, f"{why} after {est.samples} samples")
            self._href = self._height(uav)
            return self._on_follow(t, inputs, est)
        if self._lost(t):
            why = "tag lost while estimating"
            if self._ugv_stale(t, inputs.ugv):
                why += f"; the UGV telemetry is stale too: hovering at most {p.ugv_stale_timeout_s:.0f} s"
            self._go(t, Phase.SEARCH, why)
            return self._on_search(t, inputs, est)
        if self._elapsed(t) > p.estimate_timeout_s:
            self._go(t, Phase.ABORT, f"velocity estimate not converged within {p.estimate_timeout_s:.0f} s")
            return self._on_abort(t, inputs, est)
        if p.hold_still_while_estimating:
            return (0.0, 0.0, self._vertical_to(uav, p.search_altitude_m)), Request.NONE
        (vn, ve), err = self._track(t, uav, est)
        if not self._fresh(t):  # coasting: hold the height, never go down blind
            return (vn, ve, 0.0), Request.NONE
        return (vn, ve, self._vertical_to(uav, self._lower_href(t, uav, math.hypot(*err)))), Request.NONE

    def _lower_href(self, t: float, uav: UavState, error_m: float) -> float:
        """Lower the reference height at follow_descent_rate_m_s (eq. 5), down to follow_altitude_m,
        while the horizontal error is under descent_pause_error_m (the tag stays in view)."""
        p = self.p
        if self._href is None:
            h = self._height(uav)
            self._href = min(h, p.search_altitude_m) if h is not None else p.search_altitude_m
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        if error_m <= p.descent_pause_error_m:
            self._href = max(p.follow_altitude_m, self._href - p.follow_descent_rate_m_s * dt)
        return self._href

    def _on_follow(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        if self._track_agrees(t, inputs.ugv, est) is None:
            return self._drop_track(t, inputs)
        if self._lost(t):
            return self._go_around(t, inputs, est, "tag lost while following")
        if self._elapsed(t) > p.follow_timeout_s:
            self._go(t, Phase.ABORT, f"not centred within the follow timeout ({p.follow_timeout_s:.0f} s)")
            return self._on_abort(t, inputs, est)
        (vn, ve), err = self._track(t, uav, est)
        if not self._fresh(t):  # coasting: hold the height, never go down blind
            return (vn, ve, 0.0), Request.NONE
        vz = self._vertical_to(uav, self._lower_href(t, uav, math.hypot(*err)))
        # centred: within the threshold, and within the descent's cone (narrower, low: a re-acquisition)
        if math.hypot(*err) < min(p.center_threshold_m, self._cone_m(self._height(uav))):
            self._centered_since = t if self._centered_since is None else self._centered_since
            if t - self._centered_since >= p.center_hold_s:
                self._go(t, Phase.DESCEND, f"centred within {p.center_threshold_m} m for {p.center_hold_s} s")
                return self._on_descend(t, inputs, est)
        else:
            self._centered_since = None
        return (vn, ve, vz), Request.NONE

    def _on_descend(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        h, clearance = self._height(uav), self._clearance(uav)
        landed = uav.landed and (clearance is None or clearance < p.blind_height_m)  # not a false one high up
        low = clearance is not None and clearance < p.touchdown_height_m
        if low and clearance >= p.contact_height_m and self._climbs_out_of_cone(t, uav, est, h):
            low = False  # not on the deck yet (PX4's vertical lag carried it here): up, as out of the cone
        if landed or low:
            why = "PX4 reports it landed" if landed else f"{clearance:.2f} m above the deck"
            self._go(t, Phase.TOUCHDOWN, why)
            return self._on_touchdown(t, inputs, est)
        last_segment = h is not None and h < p.blind_height_m  # the blind segment's heights
        if not last_segment and self._track_agrees(t, inputs.ugv, est) is None:
            return self._drop_track(t, inputs)
        (vn, ve), err = self._track(t, uav, est)
        if last_segment:
            why = self._estimate_contradicted(t, inputs.ugv, est)
            if why is not None:  # the estimate the last centimetres fly on is wrong: go around
                return self._go_around(t, inputs, est, f"at {h:.2f} m {why}", settle=True)
        if self._elapsed(t) > p.descend_timeout_s + (p.blind_max_s if last_segment else 0.0):
            why = f"not down within the descend timeout ({p.descend_timeout_s:.0f} s)"
            if self._descend_timed_out:  # once: a second such descent would outlast the mission's timeout
                self._go(t, Phase.ABORT, f"{why}, the second time")
                return self._on_abort(t, inputs, est)
            self._descend_timed_out = True  # in and out of the cone (gusts): up, and once more
            return self._go_around(t, inputs, est, why, climb_to_m=max(p.follow_altitude_m, h or 0.0))
        if not self._fresh(t):
            self._inside_since = None  # unseen is not back inside the cone
            if last_segment:
                self._blind_since = t if self._blind_since is None else self._blind_since
                if t - self._blind_since > p.blind_max_s:
                    return self._go_around(
                        t, inputs, est, f"blind for {p.blind_max_s} s below {p.blind_height_m} m"
                    )
                if self._paused_since is not None:  # out of the cone (or just back) when the tag went:
                    hold_h = self._pause_h if self._pause_h is not None else h  # not down blind
                    return (vn, ve, self._vertical_to(uav, hold_h, PAUSE_HOLD_MAX_M_S)), Request.NONE
                return (
                    vn,
                    ve,
                    p.final_descent_speed_m_s,
                ), Request.NONE  # the last centimetres: on the estimate
            if self._lost(t):
                why = f"tag lost at {h:.1f} m while descending" if h is not None else "tag lost"
                return self._go_around(t, inputs, est, why)
            return (vn, ve, 0.0), Request.NONE  # coasting: hold the height, do not descend blind
        self._blind_since = None
        if math.hypot(*err) <= self._allowed_error_m(h):
            self._pause_h = None
            if self._paused_since is not None:  # the time out of the cone runs on till it is back in
                self._inside_since = t if self._inside_since is None else self._inside_since  # for
                if t - self._inside_since >= p.center_hold_s:  # center_hold_s: riding its edge is out
                    self._paused_since = self._inside_since = None
            return (vn, ve, self._descent_speed(h)), Request.NONE
        self._inside_since = None
        if self._paused_since is None:
            self._paused_since = t
        elif t - self._paused_since > p.descent_pause_max_s:
            return self._go_around(  # upward: back to the follow altitude, to centre and come down again
                t, inputs, est, f"not back in the descent's cone within {p.descent_pause_max_s:.0f} s",
                climb_to_m=max(p.follow_altitude_m, h or 0.0),
            )  # fmt: skip
        if h is None:
            return (vn, ve, 0.0), Request.NONE
        # out of the cone the descent stops (held on the tag's height: an EKF's vertical drift, 0.1-0.2
        # m/s near the ground), and climbs towards the height whose cone holds the error, the faster
        # the further below it; what it climbed it keeps while out (not back down, blind or not)
        if self._pause_h is None:
            self._pause_h = h
        up_to = self._cone_height_m(math.hypot(*err), h)
        if up_to > h:
            self._pause_h = max(self._pause_h, h)
            return (vn, ve, self._vertical_to(uav, up_to, CONE_CLIMB_MAX_M_S)), Request.NONE
        return (vn, ve, self._vertical_to(uav, self._pause_h, PAUSE_HOLD_MAX_M_S)), Request.NONE

    def _track_agrees(self, t: float, ugv: UgvReport | None, est) -> bool | None:
        """Whether the converged track moves as the UGV's fresh reports say it does: True; False while
        it has been off by more than track_velocity_mismatch_m_s for less than TRACK_MISMATCH_S; None
        once for longer (not the deck's: a marker lying still beside a moving UGV). Not judged (True)
        without a converged track or a fresh report, or while the UGV manoeuvres (the track lags a
        brake or a start)."""
        self._mismatch_checked = True
        said = self._ugv_velocity_ne(t, ugv)
        kalman = isinstance(self.estimator, KalmanTracker)  # the paper's has no gates (nor manoeuvres)
        if not kalman or said is None or est is None or not est.converged or self._manoeuvre.active:
            self._mismatch_since = None
            return True
        v = self._estimate_at_report(ugv, est)
        if math.hypot(v[0] - said[0], v[1] - said[1]) <= self.p.track_velocity_mismatch_m_s:
            self._mismatch_since = None
            return True
        if self._mismatch_since is None:
            self._mismatch_since = t
        if t - self._mismatch_since < TRACK_MISMATCH_S:
            return False
        self._mismatch_said = (v, said)
        return None

    def _drop_track(self, t: float, inputs: LandingInputs):
        """The track is not the deck's: forget it and its last tag, back to SEARCH (climbing to the
        search altitude); it uses one of max_retries (used up: ABORT)."""
        v, said = self._mismatch_said
        why = (
            f"the tag's track moves at ({v[0]:+.2f}, {v[1]:+.2f}) m/s, the UGV reports "
            f"({said[0]:+.2f}, {said[1]:+.2f}): not its deck, the track dropped"
        )
        self.estimator.reset()
        self._last_tag, self._tag_t, self._mismatch_since = None, -math.inf, None
        self._deck_down_m = inputs.ugv.deck_ned_m[2] if inputs.ugv is not None else None  # not the marker's
        self._prev_err = None
        self._err_rate = (0.0, 0.0)
        self._track_dropped = True
        self.retries += 1
        if self.retries > self.p.max_retries:
            self._go(t, Phase.ABORT, f"{why}; {self.p.max_retries} re-acquisitions used up")
            return self._on_abort(t, inputs, None)
        self._go(t, Phase.SEARCH, why)
        return self._on_search(t, inputs, None)

    def _go_around(self, t: float, inputs: LandingInputs, est, why: str, settle: bool = False,
                   climb_to_m: float | None = None):  # fmt: skip
        """REACQUIRE (climbing) for ``why``, or ABORT once the re-acquisitions are used up. ``settle``:
        the UGV's reports contradict the estimate; REACQUIRE climbs on till they have stopped.
        ``climb_to_m``: it climbs to this height above the deck before FOLLOW, tag in view or not."""
        self._retry(t, why)
        if self.phase is Phase.ABORT:
            return self._on_abort(t, inputs, est)
        self._settle, self._climb_to_m = settle, climb_to_m
        return self._on_reacquire(t, inputs, est)

    def _estimate_contradicted(self, t: float, ugv: UgvReport | None, est) -> str | None:
        """Why the UGV's own fresh velocity reports say the estimate is wrong, if they do: the UGV
        manoeuvres (a brake, a start: the estimate lags it), or its velocity is further than
        blind_velocity_mismatch_m_s off the estimate's. The last centimetres fly on the estimate.
        Its velocity: the manoeuvre detector's line fitted to its window of reports, at the newest
        one (a report's own noise is no contradiction: at 10 m/s on the car, single reports 0.32
        m/s off an estimate their line put 0.13 m/s off went around); the report itself while the
        window is short of reports or no line. Held against the estimate at the report's own
        stamp, and off on two reports in a row over CONTRADICTION_PERSIST_S, on consecutive ticks
        judged (at 5 Hz the line at its end is nearly as noisy as one report)."""
        v = self._ugv_velocity_ne(t, ugv)
        if est is None or v is None:
            return None
        why = None
        m = self._manoeuvre
        if m.active:
            why = "the UGV manoeuvres (its reported velocity changes fast: a brake or a start)"
        if m.fit_ne_m_s is not None:
            v = m.fit_ne_m_s
        at = self._estimate_at_report(ugv, est)
        off = math.hypot(at[0] - v[0], at[1] - v[1])
        self._off_checked = True
        if off <= self.p.blind_velocity_mismatch_m_s:
            self._off_since, self._off_reports = None, 0
        elif ugv.t_s > self._off_last_t:  # a new report, off
            if self._off_since is None:
                self._off_since = ugv.t_s
            self._off_reports += 1
        self._off_last_t = max(self._off_last_t, ugv.t_s)
        span = ugv.t_s - self._off_since if self._off_since is not None else -math.inf
        persists = self._off_reports >= 2 and span >= CONTRADICTION_PERSIST_S - 1e-9
        if why is None and persists:
            why = f"the UGV reports a velocity {off:.2f} m/s off the estimate"
        if why is not None or self._off_since is not None:  # agreement, for a settle, is every report's
            self._contradicted_t = t
        return why

    def _climbs_out_of_cone(self, t: float, uav: UavState, est, h: float) -> bool:
        """A fresh tag puts the horizontal error outside the descent's cone at height ``h``, and the
        cone's height for it is above ``h``: DESCEND would climb (without a cone it would hold)."""
        err = self._error(uav, est)
        if not self._fresh(t) or err is None:
            return False
        e = math.hypot(*err)
        return e > self._allowed_error_m(h) and self._cone_height_m(e, h) > h

    def _allowed_error_m(self, h: float | None) -> float:
        """The largest horizontal error the descent goes on with, at height ``h``."""
        return min(self.p.descent_pause_error_m, self._cone_m(h))

    def _cone_height_m(self, error_m: float, h: float) -> float:
        """Where out of the cone climbs to: the lowest height whose cone holds ``error_m``, at most the
        follow altitude (for an error over descent_pause_error_m, which no height's cone holds, that);
        ``h`` (a hold) without a cone or under its floor."""
        p = self.p
        if p.descent_cone_per_m <= 0 or error_m <= p.descent_cone_floor_m:
            return h
        if error_m > p.descent_pause_error_m:
            return p.follow_altitude_m
        return min(error_m / p.descent_cone_per_m, p.follow_altitude_m)

    def _cone_m(self, h: float | None) -> float:
        """The descent cone's radius at height ``h`` (inf: no cone)."""
        p = self.p
        if p.descent_cone_per_m <= 0 or h is None:
            return math.inf
        return max(p.descent_cone_floor_m, p.descent_cone_per_m * h)

    def _descent_speed(self, h: float | None) -> float:
        """descent_speed_m_s, slowing in proportion to the height (descent_gain_per_s) near the deck,
        and final_descent_speed_m_s below final_height_m. The paper's: constant. Faster than
        safe_contact_speed_m_s only while that speed, flown on for setpoint_loss_s (PX4 on the last
        setpoint when the link dies) and then braked at setpoint_loss_brake_m_s2 (its failsafe),
        stops setpoint_loss_margin_m short of the deck: v T + v^2 / 2a <= h - margin."""
        p = self.p
        if h is None or h < p.final_height_m:
            return p.final_descent_speed_m_s
        v = min(p.descent_speed_m_s, max(p.final_descent_speed_m_s, p.descent_gain_per_s * h))
        room, a, t = h - p.setpoint_loss_margin_m, p.setpoint_loss_brake_m_s2, p.setpoint_loss_s
        stoppable = a * (math.sqrt(t * t + 2.0 * max(room, 0.0) / a) - t)  # the v with v t + v^2/2a = room
        return min(v, max(p.safe_contact_speed_m_s, stoppable))

    def _on_reacquire(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        settled = True
        if self._settle:  # a go-around for a brake (or a UGV that contradicts the estimate) climbs on
            self._estimate_contradicted(t, inputs.ugv, est)
            settled = t - self._contradicted_t >= p.go_around_settle_s
        h = self._height(uav)
        if self._climb_to_m is not None and (h is None or h < self._climb_to_m - CLIMBED_TOLERANCE_M):
            settled = False
        if self._fresh(t) and settled:
            self._go(t, Phase.FOLLOW, f"tag {self._last_tag.marker_id} re-acquired")
            self._href = self._height(uav)
            return self._on_follow(t, inputs, est)
        if self._elapsed(t) > p.reacquire_timeout_s:
            self._go(t, Phase.ABORT, f"tag not re-acquired within {p.reacquire_timeout_s:.0f} s")
            return self._on_abort(t, inputs, est)
        (vn, ve), _ = self._track(t, uav, est)
        vz = self._vertical_to(uav, p.search_altitude_m, p.reacquire_climb_m_s)
        return (vn, ve, min(vz, 0.0)), Request.NONE  # climb (or hold), never descend while blind

    def _on_touchdown(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        deck = self._ugv_velocity_ne(t, inputs.ugv)  # the deck's own velocity, while its report is fresh
        ff = self._touchdown_feedforward(t, deck, est) if deck is not None else None  # None: the estimate's
        (vn, ve), _ = self._track(t, uav, est, feedforward_ne_m_s=ff)  # keep correcting to the last cm
        base = deck if deck is not None else (est.vel_ne_m_s if est is not None else (0.0, 0.0))
        dn, de = clamp_norm([vn - base[0], ve - base[1]], TOUCHDOWN_CORRECTION_MAX_M_S)
        vn, ve = base[0] + dn, base[1] + de  # at the feet: never a dash across the deck
        down = (vn, ve, p.touchdown_speed_m_s)  # always pressing down: no pause in this phase
        why = self._contact(t, uav)
        if why is not None:
            since = self._contact_since
            self._go(t, Phase.DONE, f"on the deck ({why}): pressing down till PX4 has landed, then disarm")
            self._contact_since = since  # the same contact goes on
            return self._on_done(t, inputs, est)
        if self._elapsed(t) > p.done_timeout_s:
            self._go(t, Phase.DONE, f"no contact detected within {p.done_timeout_s:.0f} s: landing anyway")
            self._land_anyway = True
            return down, Request.LAND
        return down, Request.NONE

    def _touchdown_feedforward(self, t: float, deck: tuple[float, float], est) -> tuple[float, float]:
        """Given the deck's fresh report: the estimate's velocity, held within
        blind_velocity_mismatch_m_s of it. Fitted to the tag in the UAV's own frame, the estimate
        carries the EKF's velocity error that PX4 flies (the landing benchmark's x500 on PX4's EKF
        landed 0.031 / 0.074 m off on it, median / p95, against 0.040 / 0.114 m on the report; 20
        seeds). The report alone with no estimate, with the paper's least squares (no manoeuvre
        detector: it would fly a brake on an estimate that never forgets), and while the UGV
        manoeuvres and go_around_settle_s after (the estimate lags a brake)."""
        p = self.p
        kalman = isinstance(self.estimator, KalmanTracker)
        if est is None or not kalman or t - self._manoeuvre_t < p.go_around_settle_s:
            return deck
        dn, de = clamp_norm(
            [est.vel_ne_m_s[0] - deck[0], est.vel_ne_m_s[1] - deck[1]], p.blind_velocity_mismatch_m_s
        )
        return deck[0] + dn, deck[1] + de

    def _on_done(self, t: float, inputs: LandingInputs, est):
        """On the deck, still in OFFBOARD: the deck's velocity, and a press down (press_speed_m_s)
        once the tag puts the UAV at the deck (PRESS_CLEARANCE_M) or PX4 says landed, which winds
        PX4's thrust down to its land detector's threshold (mc_pos_control then cuts it itself,
        MulticopterPositionControl.cpp); once PX4 says landed, a disarm (PX4 would do it itself after
        COM_DISARM_LAND). Forced only after force_disarm_after_s at the deck by a fresh tag without a
        break, level, with the deck's fresh report and the tag under the UAV: PX4's detector cannot
        fire on a deck faster than LNDMC_XY_VEL_MAX. A fresh tag over touchdown_height_m: TOUCHDOWN
        again (a bounce). Under the deck by the tag, or falling faster than FALLING_M_S: ABORT,
        straight up (a slide off its edge; no tracking while beside the UGV, below its deck)."""
        p, uav = self.p, inputs.uav
        if self._land_anyway:
            ff = est.vel_ne_m_s if est is not None else (0.0, 0.0)
            return (ff[0], ff[1], p.touchdown_speed_m_s), Request.LAND
        fresh = self._fresh(t)
        c = self._clearance(uav) if fresh else None
        deck = self._ugv_velocity_ne(t, inputs.ugv)  # fresh, else None
        if deck is not None:
            ff = self._touchdown_feedforward(t, deck, est)
        else:  # riding the deck, its own velocity is the deck's
            ff = uav.vel_ned_m_s[0], uav.vel_ned_m_s[1]
        if c is not None and c >= p.touchdown_height_m:  # PX4's landed or not: the tag says in the air
            self._go(t, Phase.TOUCHDOWN, f"off the deck again ({c:.2f} m above it)")
            return (ff[0], ff[1], p.touchdown_speed_m_s), Request.NONE
        falling = uav.vel_ned_m_s[2] > FALLING_M_S
        if falling or (c is not None and c < -p.contact_height_m):
            why = f"falling at {uav.vel_ned_m_s[2]:.1f} m/s" if falling else f"{-c:.2f} m under the deck"
            self._go(t, Phase.ABORT, f"{why}: off the deck's edge")
            return self._on_abort(t, inputs, est)
        at_deck = c is not None and c <= PRESS_CLEARANCE_M
        if not at_deck:  # the forced disarm's evidence is the camera's, without a break
            self._contact_since = None
        elif self._contact_since is None:
            self._contact_since = t
        pressing = at_deck or uav.landed or (c is None and not fresh)  # no tag: the contact stands
        vel = (ff[0], ff[1], p.press_speed_m_s if pressing else p.touchdown_speed_m_s)
        if at_deck and self._force_disarm_safe(t, uav, deck):
            return vel, Request.FORCE_DISARM
        return vel, (Request.DISARM if uav.landed else Request.NONE)

    def _force_disarm_safe(self, t: float, uav: UavState, deck: tuple[float, float] | None) -> bool:
        p, tag = self.p, self._last_tag
        if p.force_disarm_after_s is None or self._contact_since is None or deck is None or tag is None:
            return False
        rel = math.hypot(uav.vel_ned_m_s[0] - deck[0], uav.vel_ned_m_s[1] - deck[1])
        return (
            t - self._contact_since >= p.force_disarm_after_s
            and uav.tilt_deg <= FORCE_DISARM_TILT_MAX_DEG
            and rel <= FORCE_DISARM_REL_SPEED_MAX_M_S
            and math.hypot(tag.rel_ned_m[0], tag.rel_ned_m[1]) <= FORCE_DISARM_ERROR_MAX_M
        )

    def _on_abort(self, t: float, inputs: LandingInputs, est):
        vz = self._vertical_to(inputs.uav, self.p.search_altitude_m, CLIMB_MAX_M_S)
        h = self._height(inputs.uav)
        at_altitude = h is None or abs(h - self.p.search_altitude_m) < 0.5
        return (0.0, 0.0, min(vz, 0.0)), (Request.HOLD if at_altitude else Request.NONE)
