"""Estimating the UGV's velocity from tag positions in local NED (so the UAV may move meanwhile).

- ``PaperLeastSquares``: the paper's estimator (section 3.3, eq. 2): least squares over *all*
  samples kept as six running sums; converged when successive estimates differ by less than a
  threshold (0.05 m/s).
- ``KalmanTracker``: the default, a constant-velocity Kalman filter per axis with white
  acceleration noise, so it follows a UGV that accelerates or turns, driven by the acceleration
  of the UGV's own velocity reports (a car in a turn: the filter alone lags it); it uses each
  frame's capture time (latency), predicts to any instant, and gives the velocity's standard
  deviation, so the phase gate is a confidence, not a difference of two noisy numbers. It fuses
  fixes that arrive out of sequence (captured before a velocity already fused) by re-running a
  short history, gates each fix on its innovation, and restarts the track when the fixes keep
  failing the gate.
Both are pure: ``update(t, north, east)``, ``estimate(t)``, ``shift(north, east)`` (a frame jump).

``FrameJumpDetector`` finds those frame jumps in the UAV's own states (position against velocity),
without taking a late-stamped state for one.
"""

from __future__ import annotations

import bisect
import copy
import enum
import itertools
import math
import statistics
from collections import Counter, deque
from dataclasses import dataclass

from .controller import clamp_norm


@dataclass(frozen=True, slots=True)
class UgvEstimate:
    """The UGV's (tag's) state at time ``t_s`` in the UAV's local NED frame (horizontal)."""

    t_s: float
    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    vel_sigma_m_s: float  # 1-sigma of the velocity estimate (inf when unknown)
    samples: int
    converged: bool


class PaperLeastSquares:
    """Six running sums: sum t, sum t^2, sum x, sum x t, sum y, sum y t (time from the first sample)."""

    def __init__(self, converge_m_s: float = 0.05, min_samples: int = 5):
        self.converge_m_s = converge_m_s
        self.min_samples = min_samples
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.t0: float | None = None
        self.st = self.stt = self.sx = self.sxt = self.sy = self.syt = 0.0
        self._prev: tuple[float, float] | None = None
        self._last_change = math.inf
        self._last_t = -math.inf

    def update(self, t_s: float, north_m: float, east_m: float) -> None:
        if t_s <= self._last_t:
            return
        self._last_t = t_s
        if self.t0 is None:
            self.t0 = t_s
        t = t_s - self.t0
        self.n += 1
        self.st += t
        self.stt += t * t
        self.sx += north_m
        self.sxt += north_m * t
        self.sy += east_m
        self.syt += east_m * t
        v = self.slope()
        if v is not None and self._prev is not None:
            self._last_change = math.hypot(v[0] - self._prev[0], v[1] - self._prev[1])
        self._prev = v

    def slope(self) -> tuple[float, float] | None:
        """Equation (2): the least-squares slopes of north(t) and east(t)."""
        den = self.n * self.stt - self.st**2
        if self.n < 2 or den <= 1e-12:
            return None
        return (self.n * self.sxt - self.st * self.sx) / den, (self.n * self.syt - self.st * self.sy) / den

    def estimate(self, t_s: float) -> UgvEstimate | None:
        v = self.slope()
        if v is None:
            return None
        t_mean = self.st / self.n
        t = t_s - self.t0
        pos = (self.sx / self.n + v[0] * (t - t_mean), self.sy / self.n + v[1] * (t - t_mean))
        converged = self.n >= self.min_samples and self._last_change < self.converge_m_s
        return UgvEstimate(t_s, pos, v, self._last_change, self.n, converged)

    def shift(self, north_m: float, east_m: float) -> None:
        """The local frame moved by (north, east): every sample moves with it (the slopes do not)."""
        self.sx += self.n * north_m
        self.sxt += self.st * north_m
        self.sy += self.n * east_m
        self.syt += self.st * east_m


class FixResult(enum.StrEnum):
    """What ``KalmanTracker.update`` did with a position fix."""

    FUSED = "fused"
    REJECTED = "rejected"  # its innovation failed the gate: an outlier
    REINIT = "reinit"  # the last ``gate_reinit_fixes`` fixes all failed the gate: the track restarted on them
    DROPPED = "dropped"  # older than the history (or than the track): it cannot be fused


# chi-square, 2 degrees of freedom, 99.9 %: a correct fix fails the gate once in a thousand
GATE_NIS_2DOF_999 = 13.82
MAX_HISTORY = 256  # measurements kept whatever their times (the time horizon keeps far fewer)
_POS, _VEL, _ACC = 0, 1, 2
ACCEL_STEP_M_S2 = 0.02  # a change of the input acceleration smaller than this is not applied


class KalmanTracker:
    """Constant-velocity Kalman filter on north and east: independent axes, the same model.

    State per axis: (position, velocity); process noise: white acceleration of ``accel_sigma``;
    measurement noise: ``meas_sigma_m`` (or per update), the same on both axes, so both axes share
    one covariance (p00, p01, p11): plain floats, no arrays, cheap at 100 Hz. A known input: the
    UGV's acceleration (``set_accel``, from its own velocity reports) drives the prediction from
    the time it is given; a constant-velocity filter alone lags an acceleration by about half a
    second (its velocity 0.4-0.6 m/s behind a car turning at 5 m/s on a 30 m radius).

    Out of sequence: every measurement (position fix, velocity or input) is kept for ``history_s`` with
    the state just before it. One older than the latest is inserted in time order: the state
    before it is restored and it and every later measurement are applied again (the exact filter
    on the time-ordered sequence). One older than the history, or than the track, is dropped.

    Gate: a fix whose normalized innovation squared (both axes, 2 dof) exceeds ``gate_nis`` is
    rejected (counted). The innovation's variance there is the filter's plus ``gate_sigma_floor_m``
    squared: the filter's alone, with a small ``accel_sigma`` (smooth estimates) and sub-centimetre
    fixes near the deck, is a few centimetres, and a UGV braking at 4 m/s^2 is 0.1-0.2 m off the
    constant-velocity prediction within a few frames; the floor keeps such manoeuvres in, and a
    wrong detection metres away out. ``gate_reinit_fixes`` rejected in a row mean the target really
    moved (or the track was wrong): the track restarts from those fixes, its velocity kept (the
    UGV's velocity does not jump with its position) with ``reinit_vel_sigma_m_s`` added to its
    uncertainty. ``stats`` counts every outcome and survives ``reset``.
    """

    def __init__(self, accel_sigma_m_s2: float = 0.5, meas_sigma_m: float = 0.03, converge_m_s: float = 0.05,
                 min_samples: int = 5, history_s: float = 1.0, gate_nis: float = GATE_NIS_2DOF_999,
                 gate_reinit_fixes: int = 5, gate_sigma_floor_m: float = 0.2,
                 reinit_vel_sigma_m_s: float = 0.5):  # fmt: skip
        self.q = accel_sigma_m_s2**2
        self.r = meas_sigma_m**2
        self.converge_m_s = converge_m_s
        self.min_samples = min_samples
        self.history_s = history_s
        self.gate_nis = gate_nis
        self.gate_reinit_fixes = gate_reinit_fixes
        self.gate_floor_var = gate_sigma_floor_m**2
        self.reinit_vel_var = reinit_vel_sigma_m_s**2
        self.stats: Counter = Counter()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.pn = self.vn = self.pe = self.ve = 0.0
        self.an = self.ae = 0.0  # the input acceleration
        self.p00 = self.p01 = self.p11 = 0.0
        self.n = 0
        self._times: list[float] = []  # the history, in time order ...
        self._meas: list[tuple] = []  # ... (t, kind, a, b, variance) ...
        self._before: list[tuple | None] = []  # ... and the state before each (None: no track yet)
        self._rejected: list[tuple] = []  # the fixes rejected in a row
        self._start_vel: tuple[float, float, float] | None = None  # a restarted track's (vn, ve, p11) ...
        self._start_accel: tuple[float, float] = (0.0, 0.0)  # ... and its input
        self._off_gate = 0  # the fixes in a row that passed the gate only on its floor
        self._may_start = True  # the fix being fused may start a track

    # -- the filter on floats -------------------------------------------------------------------------
    def _state(self) -> tuple | None:
        if self.t is None:
            return None
        return (
            self.t,
            self.pn,
            self.vn,
            self.pe,
            self.ve,
            self.p00,
            self.p01,
            self.p11,
            self.n,
            self.an,
            self.ae,
        )

    def _restore(self, s: tuple | None) -> None:
        if s is None:
            self.t = None
            self.n = 0
            return
        self.t, self.pn, self.vn, self.pe, self.ve, self.p00, self.p01, self.p11, self.n, self.an, self.ae = s

    def _predict(self, t_s: float) -> None:
        dt = t_s - self.t
        if dt > 0.0:
            q, dt2 = self.q, dt * dt
            self.pn += self.vn * dt + 0.5 * self.an * dt2
            self.pe += self.ve * dt + 0.5 * self.ae * dt2
            self.vn += self.an * dt
            self.ve += self.ae * dt
            self.p00 += 2.0 * dt * self.p01 + dt2 * self.p11 + q * dt2 * dt2 / 4.0
            self.p01 += dt * self.p11 + q * dt2 * dt / 2.0
            self.p11 += q * dt2
            self.t = t_s

    def _apply(self, m: tuple) -> None:
        """One measurement, at or after the state's time (a position fix starts a track)."""
        t, kind, a, b, r = m
        if self.t is None:
            vn, ve, p11 = self._start_vel or (0.0, 0.0, 4.0)  # a new track's velocity unknown: +-2 m/s
            self.t, self.pn, self.vn, self.pe, self.ve = t, a, vn, b, ve
            self.an, self.ae = self._start_accel
            self.p00, self.p01, self.p11 = r, 0.0, p11
            self.n = 1
            return
        self._predict(t)
        if kind == _ACC:  # the input from now on
            self.an, self.ae = a, b
            return
        p00, p01, p11 = self.p00, self.p01, self.p11
        if kind == _POS:
            s = p00 + r
            k0, k1 = p00 / s, p01 / s
            yn, ye = a - self.pn, b - self.pe
            self.pn += k0 * yn
            self.vn += k1 * yn
            self.pe += k0 * ye
            self.ve += k1 * ye
            self.p00, self.p01, self.p11 = p00 * r / s, p01 * r / s, p11 - k1 * p01
            self.n += 1
        else:
            s = p11 + r
            k0, k1 = p01 / s, p11 / s
            yn, ye = a - self.vn, b - self.ve
            self.pn += k0 * yn
            self.vn += k1 * yn
            self.pe += k0 * ye
            self.ve += k1 * ye
            self.p00, self.p01, self.p11 = p00 - k0 * p01, p01 * r / s, p11 * r / s

    def _innovation(self, t: float, north_m: float, east_m: float) -> tuple[float, float]:
        """The fix's squared innovation against the state predicted to ``t``, and that state's p00."""
        dt = t - self.t
        pn, pe = (
            self.pn + self.vn * dt + 0.5 * self.an * dt * dt,
            self.pe + self.ve * dt + 0.5 * self.ae * dt * dt,
        )
        p00 = self.p00 + 2.0 * dt * self.p01 + dt * dt * self.p11 + self.q * dt**4 / 4.0
        return (north_m - pn) ** 2 + (east_m - pe) ** 2, p00

    def _gate(self, m: tuple) -> tuple | None:
        """The fix to fuse (its variance raised if it needs it), or None: an outlier. One that passes
        the gate only on the floor, the first in a row, is fused with its variance raised till its NIS
        is ``gate_nis`` (a Huber weight): a single fix 0.3-0.7 m off barely moves the track; the next
        ones off the gate as well are a manoeuvre (a braking UGV), fused as they are."""
        d2, p00 = self._innovation(m[0], m[2], m[3])
        r = m[4]
        if d2 > self.gate_nis * (p00 + r + self.gate_floor_var):
            return None
        if d2 <= self.gate_nis * (p00 + r):
            self._off_gate = 0
            return m
        self._off_gate += 1
        if self._off_gate > 1:  # the fix before it was off as well: a manoeuvre, fused as it is
            return m
        self.stats["downweighted"] += 1
        return (*m[:4], d2 / self.gate_nis - p00)

    # -- measurements in any order ----------------------------------------------------------------
    def _fuse(self, m: tuple) -> FixResult:
        """Insert ``m`` into the history in time order and bring the state up to the latest."""
        t, kind = m[0], m[1]
        i = bisect.bisect_right(self._times, t)
        if self._times and t < self._times[-1] - self.history_s:
            return FixResult.DROPPED
        before = self._before[i] if i < len(self._before) else self._state()
        if before is None and (kind != _POS or self._times):
            return FixResult.DROPPED  # no track to fold it into (a velocity, an input; a fix older than it)
        if before is not None and t < before[0]:
            return FixResult.DROPPED  # older than the oldest state kept
        latest = self._state()
        if i < len(self._times):
            self._restore(before)
        if kind == _POS and self.t is not None:
            gated = self._gate(m)
            if gated is None:
                self._restore(latest)
                return self._reject(m)
            m = gated
            self._rejected.clear()
        later = self._meas[i:]
        del self._times[i:], self._meas[i:], self._before[i:]
        for mm in (m, *later):
            self._times.append(mm[0])
            self._meas.append(mm)
            self._before.append(self._state())
            self._apply(mm)
        horizon = bisect.bisect_left(self._times, self._times[-1] - self.history_s)
        cut = max(horizon, len(self._times) - MAX_HISTORY)
        if cut > 0:
            del self._times[:cut], self._meas[:cut], self._before[:cut]
        if kind == _POS and later:
            self.stats["out_of_sequence"] += 1
        return FixResult.FUSED

    def _reject(self, m: tuple) -> FixResult:
        if not self._may_start:  # off the track, and it may not restart one either
            return FixResult.REJECTED
        self._rejected.append(m)
        if len(self._rejected) < self.gate_reinit_fixes:
            return FixResult.REJECTED
        fixes = sorted(self._rejected)
        dt = max(fixes[0][0] - self.t, 0.0)  # the velocity predicted to the first of them, kept
        start = (
            self.vn + self.an * dt,
            self.ve + self.ae * dt,
            self.p11 + self.q * dt * dt + self.reinit_vel_var,
        )
        accel = self.an, self.ae
        self.reset()
        self._start_vel, self._start_accel = start, accel
        for f in fixes:
            self._fuse(f)
        return FixResult.REINIT

    def update(self, t_s: float, north_m: float, east_m: float, meas_sigma_m: float | None = None,
               may_start: bool = True) -> FixResult:  # fmt: skip
        """A tag fix (local NED, m) captured at ``t_s``, in any order within the history.
        ``may_start`` False: it may join the track, never start one (a first fix, or a restart)."""
        r = self.r if meas_sigma_m is None else meas_sigma_m**2
        if not may_start and self.t is None:
            self.stats[FixResult.REJECTED.value] += 1
            return FixResult.REJECTED
        self._may_start = may_start
        result = self._fuse((t_s, _POS, north_m, east_m, r))
        self.stats[result.value] += 1
        return result

    def fuse_velocity(self, t_s: float, vn: float, ve: float, sigma_m_s: float) -> None:
        """Fold in the UGV's own reported velocity (its telemetry) as a velocity measurement."""
        self._fuse((t_s, _VEL, vn, ve, sigma_m_s**2))

    def set_accel(self, t_s: float, an_m_s2: float, ae_m_s2: float) -> None:
        """The UGV's acceleration (north, east) from ``t_s`` on: the prediction's input (0, 0: none).
        A change under ACCEL_STEP_M_S2 is not worth the history's re-run (over 0.3 s, 6 mm/s);
        a switch to or from none always is."""
        step = math.hypot(an_m_s2 - self.an, ae_m_s2 - self.ae)
        switch = (an_m_s2, ae_m_s2) == (0.0, 0.0) or (self.an, self.ae) == (0.0, 0.0)
        if step >= ACCEL_STEP_M_S2 or (switch and step > 0.0):
            self._fuse((t_s, _ACC, an_m_s2, ae_m_s2, 0.0))

    def shift(self, north_m: float, east_m: float) -> None:
        """The local frame moved by (north, east): the state, the history and its states move with it."""
        if self.t is None:
            return
        self.pn += north_m
        self.pe += east_m
        self._meas = [(t, k, a + north_m, b + east_m, r) if k == _POS else (t, k, a, b, r)
                      for t, k, a, b, r in self._meas]  # fmt: skip
        self._before = [None if s is None else (s[0], s[1] + north_m, s[2], s[3] + east_m, *s[4:])
                        for s in self._before]  # fmt: skip
        self._rejected = [(t, k, a + north_m, b + east_m, r) for t, k, a, b, r in self._rejected]

    def estimate(self, t_s: float) -> UgvEstimate | None:
        """The state predicted to ``t_s``: forward, or back (the core steps on the UAV state's stamp,
        which stands still while the state stream stalls; fixes captured since still arrive)."""
        if self.t is None or self.n < 2:
            return None
        dt = t_s - self.t
        p11 = self.p11 + self.q * dt * dt
        sigma = math.sqrt(p11)
        converged = self.n >= self.min_samples and sigma < self.converge_m_s
        h = 0.5 * dt * dt
        pos = (self.pn + self.vn * dt + self.an * h, self.pe + self.ve * dt + self.ae * h)
        vel = (self.vn + self.an * dt, self.ve + self.ae * dt)
        return UgvEstimate(t_s, pos, vel, sigma, self.n, converged)


class ManoeuvreDetector:
    """The UGV's acceleration from its own velocity reports, and whether it is manoeuvring.

    The acceleration is the least-squares slope of the reports over the last ``window_s``: a slope,
    not a difference, so the reports' noise (GPS velocity: a few cm/s per report) averages out over
    the window, and their slow bias cancels. It is the acceleration at the window's mean report time
    (``accel_t_s``), split on the window's mean course into the part along it (a change of speed)
    and the part across it (a turn, ``turn_accel_ne_m_s2``). The UGV manoeuvres (a brake, a start)
    while the part along its course is above ``accel_m_s2`` for ``PERSIST_S``: a prediction cannot
    know where a change of speed ends. A turn at a steady speed is no manoeuvre (a 1 m/s turn of
    10 m radius, 0.1 m/s^2; a car at 5 m/s on 30 m, 0.83 m/s^2): the tracker's input acceleration
    predicts it. A slope over ``max_accel_m_s2``, in any direction, or reports that are no straight
    line in time (``FIT_RMS_MAX_M_S``: a glitch, a jump), are a manoeuvre and no turn; a turn that
    changes faster than ``JERK_MAX_M_S3`` (a swerve, a lane change: the input, a window's half
    late, would be wrong) is a manoeuvre while still fed. Slower than
    ``COURSE_MIN_M_S`` the course is noise: the whole slope counts as a change of speed. Fed the
    reports in time order; a gap longer than the window starts over."""

    PERSIST_S = 0.1  # over the threshold this long (at 10 Hz: two reports; at 100 Hz: ten)
    MIN_REPORTS = 3  # in the window (a 5 Hz GPS gives three or four)
    COURSE_MIN_M_S = 0.5
    FIT_RMS_MAX_M_S = 0.2  # the reports further than this (rms) off their line: a glitch, no slope
    # the turn's change over JERK_BASE_S (a steady 5 m/s turn of 30 m: 0.14 m/s^3; 10 m/s of 33 m:
    # 0.9; the slope's noise, 5 cm/s per report at 100 Hz, about 0.2 over that baseline)
    JERK_MAX_M_S3 = 2.0
    JERK_BASE_S = 0.3

    def __init__(self, accel_m_s2: float, window_s: float, max_accel_m_s2: float = math.inf):
        self.accel_m_s2 = accel_m_s2
        self.window_s = window_s
        self.max_accel_m_s2 = max_accel_m_s2
        self.active = False
        self.accel_t_s: float | None = None  # the window's mean report time (None: too few reports)
        # the reports' fitted line (the slope through their mean) at the newest report's time: their
        # noise averaged, not their lag (None: too few reports, or no straight line: a glitch)
        self.fit_ne_m_s: tuple[float, float] | None = None
        self.turn_accel_ne_m_s2: tuple[float, float] = (0.0, 0.0)  # the slope across the course
        self._reports: deque[tuple[float, float, float]] = deque()  # t, vn, ve
        self._over_since: float | None = None  # over the threshold since
        self._turns: deque[tuple[float, float, float]] = deque()  # accel_t_s, the turn (north, east)

    def reset(self) -> None:
        self._reports.clear()
        self._turns.clear()
        self.active = False
        self.accel_t_s = self.fit_ne_m_s = None
        self.turn_accel_ne_m_s2 = (0.0, 0.0)
        self._over_since = None

    def update(self, t_s: float, vn: float, ve: float) -> bool:
        r = self._reports
        if r and t_s <= r[-1][0]:
            return self.active  # the same report again (or an older one)
        if r and t_s - r[-1][0] > self.window_s:
            self.reset()
        r.append((t_s, vn, ve))
        while t_s - r[0][0] > self.window_s:
            r.popleft()
        along = None
        self.accel_t_s, self.fit_ne_m_s, self.turn_accel_ne_m_s2 = None, None, (0.0, 0.0)
        if len(r) >= self.MIN_REPORTS and t_s - r[0][0] >= 0.6 * self.window_s:
            self.accel_t_s, along, self.turn_accel_ne_m_s2 = self._split()
            if self._jerk() > self.JERK_MAX_M_S3:
                along = math.inf
        if along is None or along <= self.accel_m_s2:
            self._over_since = None
        elif self._over_since is None:
            self._over_since = t_s
        self.active = self._over_since is not None and t_s - self._over_since >= self.PERSIST_S - 1e-9
        return self.active

    def _jerk(self) -> float:
        """How fast the turn changes: over JERK_BASE_S (0 till the turns span most of it)."""
        t, (an, ae), turns = self.accel_t_s, self.turn_accel_ne_m_s2, self._turns
        turns.append((t, an, ae))
        while len(turns) > 1 and t - turns[1][0] >= self.JERK_BASE_S:
            turns.popleft()
        t0, an0, ae0 = turns[0]
        return math.hypot(an - an0, ae - ae0) / (t - t0) if t - t0 >= 0.8 * self.JERK_BASE_S else 0.0

    def _split(self) -> tuple[float, float, tuple[float, float]]:
        """The window's mean time, the slope's size along the mean course, and its part across it."""
        r = self._reports
        n = len(r)
        tm = sum(t for t, _, _ in r) / n
        var = sum((t - tm) ** 2 for t, _, _ in r)
        if var <= 0:
            return tm, 0.0, (0.0, 0.0)
        an = sum((t - tm) * v for t, v, _ in r) / var
        ae = sum((t - tm) * v for t, _, v in r) / var
        vn, ve = sum(v for _, v, _ in r) / n, sum(v for _, _, v in r) / n
        misfit = sum((a - vn - an * (t - tm)) ** 2 + (b - ve - ae * (t - tm)) ** 2 for t, a, b in r) / n
        if misfit > self.FIT_RMS_MAX_M_S**2:
            return tm, math.inf, (0.0, 0.0)  # not a straight line in time: a glitch, a jump
        ahead = r[-1][0] - tm
        self.fit_ne_m_s = (vn + an * ahead, ve + ae * ahead)
        speed, size = math.hypot(vn, ve), math.hypot(an, ae)
        if size > self.max_accel_m_s2 or speed < self.COURSE_MIN_M_S:
            return tm, size, (0.0, 0.0)
        un, ue = vn / speed, ve / speed
        along = an * un + ae * ue
        return tm, abs(along), (an - along * un, ae - along * ue)


class VelocityBias:
    """How far a vehicle's reported velocity is from the rate of its own reported position: PX4
    holds its *estimated* velocity at the setpoint, and an EKF whose velocity disagrees with its
    position (held to GPS) flies off by the difference (PX4 SITL's, by 0.15-0.34 m/s rms for
    seconds at a time: scripts/px4_ekf_error.py). Over the last ``window_s``: the reported
    velocity's mean minus how far the reported position moved, over the time, per axis (as many as
    given), at most ``max_m_s`` in size; for a consistent estimate the two are the same however it
    accelerates. A state whose position moved more than ``STEP_M`` off its velocity since the one
    before (a frame jump, a GPS glitch: a step, not a speed) starts the window over. What it
    returns follows the bias at most ``rate_m_s2`` (a bias lasts seconds: a transient moves it
    little), from zero, and holds while the window fills. Fed the states in time order; the same
    state again is ignored."""

    STEP_M = 0.05  # per state (10-33 ms apart): a bias of 0.3 m/s moves it 3-10 mm

    def __init__(self, window_s: float, max_m_s: float, rate_m_s2: float):
        self.window_s = window_s
        self.max_m_s = max_m_s
        self.rate_m_s2 = rate_m_s2
        self._states: deque[tuple[float, tuple[float, ...], tuple[float, ...]]] = deque()  # t, pos, vel
        self._t: float | None = None
        self.bias_m_s: tuple[float, ...] = ()

    def reset(self) -> None:
        self._states.clear()

    def update(self, t_s: float, pos_m: tuple[float, ...], vel_m_s: tuple[float, ...]) -> tuple[float, ...]:
        """The bias to correct by after this state (per axis)."""
        if not self.bias_m_s:
            self.bias_m_s = (0.0,) * len(pos_m)
        r = self._states
        if self.window_s <= 0 or (r and t_s <= r[-1][0]):
            return self.bias_m_s
        if r:
            t0, p0, v0 = r[-1]
            off = [
                b - a - (u + w) / 2 * (t_s - t0) for a, b, u, w in zip(p0, pos_m, v0, vel_m_s, strict=True)
            ]
            if _norm(off) > self.STEP_M:
                r.clear()
        r.append((t_s, tuple(pos_m), tuple(vel_m_s)))
        while t_s - r[0][0] > self.window_s:
            r.popleft()
        target = self.bias_m_s  # hold while the window fills
        if len(r) >= 3 and t_s - r[0][0] >= 0.66 * self.window_s:
            span = r[-1][0] - r[0][0]
            moved = [(b - a) / span for a, b in zip(r[0][1], r[-1][1], strict=True)]  # the position's rate
            said = [0.0] * len(pos_m)  # the reported velocity's mean (trapezoidal): the same if consistent
            for (t0, _, v0), (t1, _, v1) in itertools.pairwise(r):
                for i in range(len(said)):
                    said[i] += (v0[i] + v1[i]) / 2 * (t1 - t0) / span
            target = tuple(clamp_norm([a - b for a, b in zip(said, moved, strict=True)], self.max_m_s))
        dt = 0.0 if self._t is None else min(max(t_s - self._t, 0.0), 0.1)
        self._t = t_s
        step = clamp_norm(list(_sub(target, self.bias_m_s)), self.rate_m_s2 * dt)
        self.bias_m_s = _add(self.bias_m_s, step)
        return self.bias_m_s


class JumpKind(enum.StrEnum):
    NEW = "new"  # a jump seen in the latest state: shift by it now
    REFINED = "refined"  # the states after it put the last jump elsewhere: shift by the difference
    UNDONE = "undone"  # ... or say it was none (a late state): shift it back


@dataclass(frozen=True, slots=True)
class FrameJump:
    """What to do about a jump of the UAV's local frame (NED, m)."""

    kind: JumpKind
    t_s: float  # the stamp of the first state seen in the new frame
    shift_ned_m: tuple[float, float, float]  # move everything held in the local frame by this, now
    jump_ned_m: tuple[float, float, float]  # the jump as now estimated (all shifts so far; 0 if undone)


JUMP_BEFORE_STATES = 3  # the jump's size: the median of the states after it less that of these before
JUMP_CONFIRM_STATES = 2  # ... and after it, this many more than the first


def _norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


def _add(a, b) -> tuple[float, ...]:
    return tuple(x + y for x, y in zip(a, b, strict=True))


def _sub(a, b) -> tuple[float, ...]:
    return tuple(x - y for x, y in zip(a, b, strict=True))


def _median(vectors) -> tuple[float, ...]:
    return tuple(statistics.median(axis) for axis in zip(*vectors, strict=True))


ZERO3 = (0.0, 0.0, 0.0)


class FrameJumpDetector:
    """Jumps of the UAV's local frame (PX4's EKF resets its position: it steps, its velocity does not)
    in the UAV's states, stamped as they arrive; and how far behind its stamp the latest state is.

    The inconsistency of two consecutive states is the position change less the mean velocity x dt.
    A state stamped late (arrival jitter) makes it up to |v| x the lateness *along the velocity*, and
    the next state as much back; a jump is a step that stays. The residual r of a state: the sum of the
    inconsistencies so far, less the jumps followed. A state whose inconsistency and whose r's offset
    from the median r of the JUMP_BEFORE_STATES before it both exceed ``threshold_m`` is a candidate,
    in any direction (a jump along the flight looks like a late state at first): nothing is shifted
    yet, and it and the states after it are flown by where the states before it put the UAV
    (``held_ned_m``). JUMP_CONFIRM_STATES later the median offset of it and those is the jump: NEW,
    shifted by it then; or nothing (a late state, and the way back). A second candidate off the first
    (that one was late, this is the jump's first state) starts the confirmation again. States more
    than ``max_gap_s`` apart, or out of order, start afresh.

    ``behind_ned_m``: a state whose r is behind that median along its velocity was made earlier than
    its stamp says, by that over its speed (at most jitter_s): where the UAV is at the stamp is this
    much ahead of the state's position, its velocity x that time, in the state's own frame (for
    vision's poses). ``held_ned_m``: what to add to the state's position to fly by it: the same, or
    while a candidate is being confirmed, to where the states before it put the UAV.
    """

    def __init__(self, threshold_m: float, max_gap_s: float, jitter_s: float):
        self.threshold_m = threshold_m
        self.max_gap_s = max_gap_s
        self.jitter_s = jitter_s
        self.reset()

    def reset(self) -> None:
        self._prev: tuple | None = None  # t, pos, vel
        self._restart()
        self.behind_ned_m = self.held_ned_m = ZERO3

    def _restart(self) -> None:
        self._sum = ZERO3  # the inconsistencies so far
        self._followed = ZERO3  # the jumps followed so far (the shifts returned)
        self._r: deque[tuple[float, ...]] = deque([ZERO3], maxlen=JUMP_BEFORE_STATES)  # r of the last states
        self._open: tuple | None = None  # a candidate being confirmed: t_s, r before, the states' r since

    def copy(self) -> FrameJumpDetector:
        """An independent copy (to ask about a state without taking it)."""
        c = copy.copy(self)
        c._r = deque(self._r, maxlen=JUMP_BEFORE_STATES)
        c._open = None if self._open is None else (*self._open[:2], list(self._open[2]))
        return c

    def update(self, t_s: float, pos_ned_m, vel_ned_m_s) -> FrameJump | None:
        """The UAV's latest state (its arrival stamp, local NED position and velocity); the same state
        again is ignored (``behind_ned_m`` kept)."""
        prev = self._prev
        if prev is not None and t_s == prev[0] and tuple(pos_ned_m) == prev[1]:
            return None
        self._prev = (t_s, tuple(pos_ned_m), tuple(vel_ned_m_s))
        self.behind_ned_m = self.held_ned_m = ZERO3
        if prev is None or not 0.0 < t_s - prev[0] <= self.max_gap_s:
            self._restart()
            return None
        dt = t_s - prev[0]
        v_mean = tuple((a + b) / 2 for a, b in zip(prev[2], vel_ned_m_s, strict=True))
        inconsistency = tuple(b - a - v * dt for a, b, v in zip(prev[1], pos_ned_m, v_mean, strict=True))
        self._sum = _add(self._sum, inconsistency)
        r = _sub(self._sum, self._followed)
        level = _median(self._r)
        off = _sub(r, level)
        if _norm(inconsistency) > self.threshold_m and _norm(off) > self.threshold_m:
            # a candidate: a jump, or a late state (then the next comes back); followed if it stays
            first = self._open is None or _norm(_sub(r, self._open[2][0])) > self.threshold_m
            if first:  # ... or the one being confirmed was a late state, this the jump's first
                before = level if self._open is None else self._open[1]
                self.behind_ned_m = self._behind(off, vel_ned_m_s)
                self.held_ned_m = _sub(before, r)
                self._r.append(r)
                self._open = (t_s, before, [r])
                return None
        self.behind_ned_m = self.held_ned_m = self._behind(off, vel_ned_m_s)
        self._r.append(r)
        if self._open is None:
            return None
        t_jump, before, after = self._open
        after.append(r)
        if len(after) <= JUMP_CONFIRM_STATES:  # flown by where the states before it put the UAV till then
            self.held_ned_m = _sub(before, r)
            return None
        self._open = None
        jump = _sub(_median(after), before)
        if _norm(jump) <= self.threshold_m:  # a late state, and the way back
            return None
        self._follow(jump, since=len(after))
        self.behind_ned_m = self.held_ned_m = self._behind(_sub(_sub(r, before), jump), vel_ned_m_s)
        return FrameJump(JumpKind.NEW, t_jump, jump, jump)  # confirmed: shifted now

    def _follow(self, shift, since: int) -> None:
        """The frame followed moves by ``shift``: so does r, and the r kept of the last ``since`` states
        (those already in the frame being corrected)."""
        self._followed = _add(self._followed, shift)
        n = len(self._r)
        kept = [_sub(x, shift) if i >= n - since else x for i, x in enumerate(self._r)]
        self._r.clear()
        self._r.extend(kept)

    def _behind(self, off, vel_ned_m_s) -> tuple[float, float, float]:
        speed = _norm(vel_ned_m_s)
        if speed < 1e-9:
            return ZERO3
        late_s = -sum(a * b for a, b in zip(off, vel_ned_m_s, strict=True)) / (speed * speed)
        late_s = min(max(late_s, 0.0), self.jitter_s)
        return tuple(v * late_s for v in vel_ned_m_s)
