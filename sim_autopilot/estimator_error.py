"""PX4-like estimator error: what a vehicle reports is the truth plus a slow, seeded error.

Each component is a first-order Gauss-Markov process seen through a low-pass filter: biased for
tens of seconds (reference/px4-sih/summary.md) but smooth, as an EKF's output is. (A bare
Gauss-Markov process is not differentiable: at 100 Hz its steps would read as metres per second
of fake velocity.) The truth is kept apart for the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .noise import Normals


@dataclass(frozen=True, slots=True)
class EstimatorErrorConfig:
    """Standard deviations of the reported-minus-true error, and its correlation time."""

    enabled: bool = True
    pos_horizontal_sigma_m: float = 0.3
    pos_vertical_sigma_m: float = 0.3
    vel_horizontal_sigma_m_s: float = 0.05
    vel_vertical_sigma_m_s: float = 0.05
    correlation_time_s: float = 20.0
    smoothing_time_s: float = 2.0


class EstimatorError:
    """Gauss-Markov error on position and velocity (NED), advanced once per control tick."""

    def __init__(self, config: EstimatorErrorConfig, rng: np.random.Generator):
        self.config = config
        c = config
        sigma = np.array(
            [c.pos_horizontal_sigma_m] * 2
            + [c.pos_vertical_sigma_m]
            + [c.vel_horizontal_sigma_m_s] * 2
            + [c.vel_vertical_sigma_m_s]
        )
        if not c.enabled:
            sigma[:] = 0.0
        # the low-pass filter takes a little variance away: give it back, so sigma is what it says
        self._sigma_raw = (sigma * math.sqrt(1 + c.smoothing_time_s / c.correlation_time_s)).tolist()
        self._raw = (rng.normal(0.0, 1.0, 6) * self._sigma_raw).tolist()
        self._error = list(self._raw)  # start in the stationary state
        self.error = np.array(self._error)
        self._normals = Normals(rng, 6)
        self._dt: float | None = None  # the step's constants, for the last dt (always the same)

    def step(self, dt: float) -> None:
        if not self.config.enabled:
            return
        if dt != self._dt:
            c = self.config
            phi = math.exp(-dt / c.correlation_time_s)
            drive = math.sqrt(1 - phi * phi)
            self._dt, self._phi, self._smooth = dt, phi, min(dt / c.smoothing_time_s, 1.0)
            self._drive_sigma = [drive * s for s in self._sigma_raw]
        phi, smooth = self._phi, self._smooth
        noise = self._normals.next()
        self._raw = [phi * r + ds * n for r, ds, n in zip(self._raw, self._drive_sigma, noise, strict=True)]
        self._error = [e + (r - e) * smooth for e, r in zip(self._error, self._raw, strict=True)]
        self.error = np.array(self._error)

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.error[:3]

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return self.error[3:]
