"""The landing phase machine: SEARCH -> ESTIMATE -> FOLLOW -> DESCEND -> TOUCHDOWN -> DONE.

Pure and synchronous: ``LandingCore.step(inputs, t_s)`` returns the velocity setpoint (local NED)
and what to ask of the vehicle; nothing here reads a clock or does I/O. Every phase has a
timeout, and every transition (or refusal to make one) carries its reason.

A lost tag: coast on the estimate for ``coast_s``; below ``blind_height_m`` the descent goes on
blind for at most ``blind_max_s`` (the nested marker keeps that segment short); otherwise
REACQUIRE (climb towards the search altitude over the estimated UGV position) up to
``max_retries`` times, then ABORT to a hover at the search altitude. It never descends blind
from high up, and it never climbs unless the tag is lost or the landing is aborted.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from ..vision.transform import TagObservation
from .controller import HorizontalPid, vertical_velocity
from .estimators import KalmanTracker, PaperLeastSquares, UgvEstimate
from .params import ErrorSource, EstimatorKind, LandingParams

CLIMB_MAX_M_S = 1.5
SEARCH_VERTICAL_MAX_M_S = 1.5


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
    LAND = "land"  # in contact with the deck: let PX4 finish (land detector, disarm)
    HOLD = "hold"  # aborted: hover here


@dataclass(frozen=True, slots=True)
class UavState:
    """What the UAV reports (its local NED frame)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float = 0.0
    landed: bool = False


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


def make_estimator(p: LandingParams):
    if p.estimator is EstimatorKind.PAPER:
        return PaperLeastSquares(p.converge_m_s, p.min_estimate_samples)
    return KalmanTracker(
        p.kalman_accel_sigma_m_s2, p.kalman_meas_sigma_m, p.converge_m_s, p.min_estimate_samples
    )


class LandingCore:
    def __init__(self, params: LandingParams):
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
        self._blind_since: float | None = None
        self._prev_err: tuple[float, tuple[float, float]] | None = None
        self._err_rate = (0.0, 0.0)
        self._requested = Request.NONE
        self._fused_t = -math.inf
        self._pending: Transition | None = None

    # -- bookkeeping ------------------------------------------------------------------------------
    def _go(self, t: float, new: Phase, reason: str) -> None:
        tr = Transition(t, self.phase, new, reason)
        self.transitions.append(tr)
        self._pending = tr
        self.phase = new
        self._phase_t0 = t
        self._centered_since = None
        self._contact_since = None
        self._blind_since = None
        if new in (Phase.FOLLOW, Phase.ESTIMATE):
            self.pid.reset()
        if new is Phase.ESTIMATE:
            self._href = None  # lowered from wherever the tag was found

    def _elapsed(self, t: float) -> float:
        return t - (self._phase_t0 if self._phase_t0 is not None else t)

    def _ingest(self, tag: TagObservation, t: float) -> None:
        stamp = tag.capture_time_s if self.p.error_source is ErrorSource.PREDICTED else t
        if isinstance(self.estimator, KalmanTracker):
            p = self.p
            sigma = (
                p.kalman_meas_sigma_m
                + p.kalman_meas_sigma_per_m * max(tag.rel_ned_m[2], 0.0)
                + p.kalman_meas_sigma_off_axis * tag.horizontal_distance_m
            )
            self.estimator.update(stamp, tag.local_ned_m[0], tag.local_ned_m[1], sigma)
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
        for tag in sorted(inputs.tags, key=lambda o: o.capture_time_s):
            self._ingest(tag, t_s)
        if inputs.ugv is not None and self._deck_down_m is None:
            self._deck_down_m = inputs.ugv.deck_ned_m[2]
        ugv = inputs.ugv
        if (
            self.p.fuse_ugv_velocity
            and isinstance(self.estimator, KalmanTracker)
            and ugv is not None
            and ugv.vel_ned_m_s is not None
            and ugv.t_s >= self._fused_t + self.p.ugv_velocity_period_s
        ):  # its errors are correlated in time: fused at a low rate, as independent samples
            self._fused_t = ugv.t_s
            v = ugv.vel_ned_m_s
            self.estimator.fuse_velocity(t_s, v[0], v[1], self.p.ugv_velocity_sigma_m_s)
        uav = inputs.uav
        est = self.estimator.estimate(t_s)
        handler = getattr(self, f"_on_{self.phase.value}")
        vel, request = handler(t_s, inputs, est)
        self._t_prev = t_s
        if request is not Request.NONE and request is self._requested:
            request = Request.NONE  # ask once
        elif request is not Request.NONE:
            self._requested = request
        tr, self._pending = self._pending, None
        err = self._error(uav, est)
        return LandingOutput(
            t_s, self.phase, vel, uav.yaw_rad, request, err, self._height(uav), est, tr, self._fresh(t_s)
        )

    def _track(self, t: float, uav: UavState, est: UgvEstimate | None, feedforward: bool = True):
        err = self._error(uav, est) or (0.0, 0.0)
        ff = est.vel_ne_m_s if (est is not None and feedforward) else (0.0, 0.0)
        return self.pid.step(t, err, self._error_rate(uav, est), ff), err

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
            why = f"UGV velocity ({v[0]:+.2f}, {v[1]:+.2f}) m/s converged (+-{est.vel_sigma_m_s:.3f})"
            self._go(t, Phase.FOLLOW, f"{why} after {est.samples} samples")
            self._href = self._height(uav)
            return self._on_follow(t, inputs, est)
        if self._lost(t):
            self._go(t, Phase.SEARCH, "tag lost while estimating")
            return self._on_search(t, inputs, est)
        if self._elapsed(t) > p.estimate_timeout_s:
            self._go(t, Phase.ABORT, f"velocity estimate not converged within {p.estimate_timeout_s:.0f} s")
            return self._on_abort(t, inputs, est)
        if p.hold_still_while_estimating:
            return (0.0, 0.0, self._vertical_to(uav, p.search_altitude_m)), Request.NONE
        (vn, ve), _ = self._track(t, uav, est)
        if not self._fresh(t):  # coasting: hold the height, never go down blind
            return (vn, ve, 0.0), Request.NONE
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
        if self._lost(t):
            self._retry(t, "tag lost while following")
            return self._on_reacquire(t, inputs, est)
        if self._elapsed(t) > p.follow_timeout_s:
            self._go(t, Phase.ABORT, f"not centred within the follow timeout ({p.follow_timeout_s:.0f} s)")
            return self._on_abort(t, inputs, est)
        (vn, ve), err = self._track(t, uav, est)
        if not self._fresh(t):  # coasting: hold the height, never go down blind
            return (vn, ve, 0.0), Request.NONE
        vz = self._vertical_to(uav, self._lower_href(t, uav, math.hypot(*err)))
        if math.hypot(*err) < p.center_threshold_m:
            self._centered_since = t if self._centered_since is None else self._centered_since
            if t - self._centered_since >= p.center_hold_s:
                self._go(t, Phase.DESCEND, f"centred within {p.center_threshold_m} m for {p.center_hold_s} s")
                return self._on_descend(t, inputs, est)
        else:
            self._centered_since = None
        return (vn, ve, vz), Request.NONE

    def _on_descend(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        h = self._height(uav)
        if h is not None and h < p.touchdown_height_m:
            self._go(t, Phase.TOUCHDOWN, f"{h:.2f} m above the deck")
            return self._on_touchdown(t, inputs, est)
        (vn, ve), err = self._track(t, uav, est)
        if not self._fresh(t):
            if h is not None and h < p.blind_height_m:
                self._blind_since = t if self._blind_since is None else self._blind_since
                if t - self._blind_since > p.blind_max_s:
                    self._retry(t, f"blind for {p.blind_max_s} s below {p.blind_height_m} m")
                    return self._on_reacquire(t, inputs, est)
                return (
                    vn,
                    ve,
                    p.final_descent_speed_m_s,
                ), Request.NONE  # the last centimetres: on the estimate
            if self._lost(t):
                self._retry(t, f"tag lost at {h:.1f} m while descending" if h is not None else "tag lost")
                return self._on_reacquire(t, inputs, est)
            return (vn, ve, 0.0), Request.NONE  # coasting: hold the height, do not descend blind
        self._blind_since = None
        vz = self._descent_speed(h) if math.hypot(*err) <= p.descent_pause_error_m else 0.0
        return (vn, ve, vz), Request.NONE

    def _descent_speed(self, h: float | None) -> float:
        """descent_speed_m_s, slowing in proportion to the height (descent_gain_per_s) near the deck,
        and final_descent_speed_m_s below final_height_m. The paper's: constant."""
        p = self.p
        if h is None or h < p.final_height_m:
            return p.final_descent_speed_m_s
        return min(p.descent_speed_m_s, max(p.final_descent_speed_m_s, p.descent_gain_per_s * h))

    def _on_reacquire(self, t: float, inputs: LandingInputs, est):
        p, uav = self.p, inputs.uav
        if self._fresh(t):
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
        ff, _ = self._track(t, uav, est)  # keep correcting to the last centimetre
        pressing = abs(uav.vel_ned_m_s[2]) < p.contact_speed_m_s
        if uav.landed or pressing:
            self._contact_since = t if self._contact_since is None else self._contact_since
            if uav.landed or t - self._contact_since >= p.contact_hold_s:
                self._go(t, Phase.DONE, "on the deck: landing (PX4 finishes and disarms)")
                return (ff[0], ff[1], p.touchdown_speed_m_s), Request.LAND
        else:
            self._contact_since = None
        if self._elapsed(t) > p.done_timeout_s:
            self._go(t, Phase.DONE, "no contact detected in time: landing anyway")
            return (ff[0], ff[1], p.touchdown_speed_m_s), Request.LAND
        return (ff[0], ff[1], p.touchdown_speed_m_s), Request.NONE

    def _on_done(self, t: float, inputs: LandingInputs, est):
        ff = est.vel_ne_m_s if est is not None else (0.0, 0.0)
        return (ff[0], ff[1], self.p.touchdown_speed_m_s), Request.LAND

    def _on_abort(self, t: float, inputs: LandingInputs, est):
        vz = self._vertical_to(inputs.uav, self.p.search_altitude_m, CLIMB_MAX_M_S)
        h = self._height(inputs.uav)
        at_altitude = h is None or abs(h - self.p.search_altitude_m) < 0.5
        return (0.0, 0.0, min(vz, 0.0)), (Request.HOLD if at_altitude else Request.NONE)
