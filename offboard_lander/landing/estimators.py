"""Estimating the UGV's velocity from tag positions in local NED (so the UAV may move meanwhile).

- ``PaperLeastSquares``: the paper's estimator (section 3.3, eq. 2): least squares over *all*
  samples kept as six running sums; converged when successive estimates differ by less than a
  threshold (0.05 m/s).
- ``KalmanTracker``: the default, a constant-velocity Kalman filter per axis with white
  acceleration noise, so it follows a UGV that accelerates or turns; it uses each frame's capture
  time (latency), predicts to any instant, and gives the velocity's standard deviation, so the
  phase gate is a confidence, not a difference of two noisy numbers. It fuses fixes that arrive
  out of sequence (captured before a velocity already fused) by re-running a short history, gates
  each fix on its innovation, and restarts the track when the fixes keep failing the gate.
Both are pure: ``update(t, north, east)``, ``estimate(t)``, ``shift(north, east)`` (a frame jump).
"""

from __future__ import annotations

import bisect
import enum
import math
from collections import Counter
from dataclasses import dataclass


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
_POS, _VEL = 0, 1


class KalmanTracker:
    """Constant-velocity Kalman filter on north and east: independent axes, the same model.

    State per axis: (position, velocity); process noise: white acceleration of ``accel_sigma``;
    measurement noise: ``meas_sigma_m`` (or per update), the same on both axes, so both axes share
    one covariance (p00, p01, p11): plain floats, no arrays, cheap at 100 Hz.

    Out of sequence: every measurement (position fix or velocity) is kept for ``history_s`` with
    the state just before it. One older than the latest is inserted in time order: the state
    before it is restored and it and every later measurement are applied again (the exact filter
    on the time-ordered sequence). One older than the history, or than the track, is dropped.

    Gate: a fix whose normalized innovation squared (both axes, 2 dof) exceeds ``gate_nis`` is
    rejected (counted); ``gate_reinit_fixes`` rejected in a row mean the target really moved (or
    the track was wrong): the track restarts from those fixes. ``stats`` counts every outcome and
    survives ``reset``.
    """

    def __init__(self, accel_sigma_m_s2: float = 0.5, meas_sigma_m: float = 0.03, converge_m_s: float = 0.05,
                 min_samples: int = 5, history_s: float = 1.0, gate_nis: float = GATE_NIS_2DOF_999,
                 gate_reinit_fixes: int = 5):  # fmt: skip
        self.q = accel_sigma_m_s2**2
        self.r = meas_sigma_m**2
        self.converge_m_s = converge_m_s
        self.min_samples = min_samples
        self.history_s = history_s
        self.gate_nis = gate_nis
        self.gate_reinit_fixes = gate_reinit_fixes
        self.stats: Counter = Counter()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.pn = self.vn = self.pe = self.ve = 0.0
        self.p00 = self.p01 = self.p11 = 0.0
        self.n = 0
        self._times: list[float] = []  # the history, in time order ...
        self._meas: list[tuple] = []  # ... (t, kind, a, b, variance) ...
        self._before: list[tuple | None] = []  # ... and the state before each (None: no track yet)
        self._rejected: list[tuple] = []  # the fixes rejected in a row

    # -- the filter on floats -------------------------------------------------------------------------
    def _state(self) -> tuple | None:
        if self.t is None:
            return None
        return self.t, self.pn, self.vn, self.pe, self.ve, self.p00, self.p01, self.p11, self.n

    def _restore(self, s: tuple | None) -> None:
        if s is None:
            self.t = None
            self.n = 0
            return
        self.t, self.pn, self.vn, self.pe, self.ve, self.p00, self.p01, self.p11, self.n = s

    def _predict(self, t_s: float) -> None:
        dt = t_s - self.t
        if dt > 0.0:
            q, dt2 = self.q, dt * dt
            self.pn += self.vn * dt
            self.pe += self.ve * dt
            self.p00 += 2.0 * dt * self.p01 + dt2 * self.p11 + q * dt2 * dt2 / 4.0
            self.p01 += dt * self.p11 + q * dt2 * dt / 2.0
            self.p11 += q * dt2
            self.t = t_s

    def _apply(self, m: tuple) -> None:
        """One measurement, at or after the state's time (a position fix starts a track)."""
        t, kind, a, b, r = m
        if self.t is None:
            self.t, self.pn, self.vn, self.pe, self.ve = t, a, 0.0, b, 0.0
            self.p00, self.p01, self.p11 = r, 0.0, 4.0  # velocity unknown: +-2 m/s
            self.n = 1
            return
        self._predict(t)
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

    def _nis(self, t: float, north_m: float, east_m: float, r: float) -> float:
        """The fix's normalized innovation squared against the state predicted to ``t``."""
        dt = t - self.t
        pn, pe = self.pn + self.vn * dt, self.pe + self.ve * dt
        p00 = self.p00 + 2.0 * dt * self.p01 + dt * dt * self.p11 + self.q * dt**4 / 4.0
        return ((north_m - pn) ** 2 + (east_m - pe) ** 2) / (p00 + r)

    # -- measurements in any order ----------------------------------------------------------------
    def _fuse(self, m: tuple) -> FixResult:
        """Insert ``m`` into the history in time order and bring the state up to the latest."""
        t, kind = m[0], m[1]
        i = bisect.bisect_right(self._times, t)
        if self._times and t < self._times[-1] - self.history_s:
            return FixResult.DROPPED
        before = self._before[i] if i < len(self._before) else self._state()
        if before is None and (kind == _VEL or self._times):
            return FixResult.DROPPED  # no track to fold it into (a velocity; a fix older than the track)
        if before is not None and t < before[0]:
            return FixResult.DROPPED  # older than the oldest state kept
        latest = self._state()
        if i < len(self._times):
            self._restore(before)
        if kind == _POS and self.t is not None:
            if self._nis(t, m[2], m[3], m[4]) > self.gate_nis:
                self._restore(latest)
                return self._reject(m)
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
        self._rejected.append(m)
        if len(self._rejected) < self.gate_reinit_fixes:
            return FixResult.REJECTED
        fixes = sorted(self._rejected)
        self.reset()
        for f in fixes:
            self._fuse(f)
        return FixResult.REINIT

    def update(self, t_s: float, north_m: float, east_m: float, meas_sigma_m: float | None = None
               ) -> FixResult:  # fmt: skip
        """A tag fix (local NED, m) captured at ``t_s``, in any order within the history."""
        r = self.r if meas_sigma_m is None else meas_sigma_m**2
        result = self._fuse((t_s, _POS, north_m, east_m, r))
        self.stats[result.value] += 1
        return result

    def fuse_velocity(self, t_s: float, vn: float, ve: float, sigma_m_s: float) -> None:
        """Fold in the UGV's own reported velocity (its telemetry) as a velocity measurement."""
        self._fuse((t_s, _VEL, vn, ve, sigma_m_s**2))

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
        if self.t is None or self.n < 2:
            return None
        dt = max(t_s - self.t, 0.0)
        p11 = self.p11 + self.q * dt * dt
        sigma = math.sqrt(p11)
        converged = self.n >= self.min_samples and sigma < self.converge_m_s
        pos = (self.pn + self.vn * dt, self.pe + self.ve * dt)
        return UgvEstimate(t_s, pos, (self.vn, self.ve), sigma, self.n, converged)
