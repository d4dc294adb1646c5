"""Estimating the UGV's velocity from tag positions in local NED (so the UAV may move meanwhile).

- ``PaperLeastSquares``: the paper's estimator (section 3.3, eq. 2): least squares over *all*
  samples kept as six running sums; converged when successive estimates differ by less than a
  threshold (0.05 m/s).
- ``KalmanTracker``: the default, a constant-velocity Kalman filter per axis with white
  acceleration noise, so it follows a UGV that accelerates or turns; it uses each frame's capture
  time (latency), predicts to any instant, and gives the velocity's standard deviation, so the
  phase gate is a confidence, not a difference of two noisy numbers.
Both are pure: ``update(t, north, east)``, ``estimate(t)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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


class KalmanTracker:
    """Constant-velocity Kalman filter on north and east (independent axes, same model).

    State per axis: (position, velocity); process noise: white acceleration of ``accel_sigma``;
    measurement noise: ``meas_sigma_m`` (or per update). Updates must come in capture-time order;
    an older one is ignored.
    """

    def __init__(self, accel_sigma_m_s2: float = 0.5, meas_sigma_m: float = 0.03, converge_m_s: float = 0.05,
                 min_samples: int = 5):  # fmt: skip
        self.q = accel_sigma_m_s2**2
        self.r = meas_sigma_m**2
        self.converge_m_s = converge_m_s
        self.min_samples = min_samples
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.x = np.zeros((2, 2))  # rows: north, east; columns: position, velocity
        self.p = np.zeros((2, 2, 2))
        self.n = 0

    def _predicted(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        f = np.array([[1.0, dt], [0.0, 1.0]])
        q = self.q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        x = self.x @ f.T
        p = f @ self.p @ f.T + q  # per axis (broadcast over the first index)
        return x, p

    def update(self, t_s: float, north_m: float, east_m: float, meas_sigma_m: float | None = None) -> None:
        z = np.array([north_m, east_m])
        r = self.r if meas_sigma_m is None else meas_sigma_m**2
        if self.t is None:
            self.t = t_s
            self.x = np.column_stack([z, np.zeros(2)])
            self.p = np.array([np.diag([r, 4.0])] * 2)  # velocity unknown: +-2 m/s
            self.n = 1
            return
        if t_s <= self.t:
            return
        self.x, self.p = self._predicted(t_s - self.t)
        self.t = t_s
        for axis in range(2):
            p = self.p[axis]
            s = p[0, 0] + r
            k = p[:, 0] / s
            self.x[axis] += k * (z[axis] - self.x[axis, 0])
            self.p[axis] = p - np.outer(k, p[0, :])
        self.n += 1

    def estimate(self, t_s: float) -> UgvEstimate | None:
        if self.t is None or self.n < 2:
            return None
        x, p = self._predicted(max(t_s - self.t, 0.0))
        sigma = math.sqrt(max(p[0][1, 1], p[1][1, 1]))
        converged = self.n >= self.min_samples and sigma < self.converge_m_s
        return UgvEstimate(
            t_s, (float(x[0, 0]), float(x[1, 0])), (float(x[0, 1]), float(x[1, 1])), sigma, self.n, converged
        )

    def fuse_velocity(self, t_s: float, vn: float, ve: float, sigma_m_s: float) -> None:
        """Fold in the UGV's own reported velocity (its telemetry) as a velocity measurement."""
        if self.t is None or t_s < self.t:
            return
        self.x, self.p = self._predicted(t_s - self.t)
        self.t = t_s
        r = sigma_m_s**2
        for axis, z in enumerate((vn, ve)):
            p = self.p[axis]
            s = p[1, 1] + r
            k = p[:, 1] / s
            self.x[axis] += k * (z - self.x[axis, 1])
            self.p[axis] = p - np.outer(k, p[1, :])
