"""PX4-like estimator error: what a vehicle reports is the truth plus a slow, seeded error.

Each component is a first-order Gauss-Markov process (the EKF's output is smooth, but biased for
tens of seconds; see reference/px4-sih/summary.md). The truth is kept apart for the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class EstimatorErrorConfig:
    """Standard deviations of the reported-minus-true error, and its correlation time."""

    enabled: bool = True
    pos_horizontal_sigma_m: float = 0.3
    pos_vertical_sigma_m: float = 0.3
    vel_horizontal_sigma_m_s: float = 0.05
    vel_vertical_sigma_m_s: float = 0.05
    correlation_time_s: float = 20.0


class EstimatorError:
    """Gauss-Markov error on position and velocity (NED), advanced once per control tick."""

    def __init__(self, config: EstimatorErrorConfig, rng: np.random.Generator):
        self.config = config
        self._rng = rng
        c = config
        self._sigma = np.array(
            [c.pos_horizontal_sigma_m] * 2
            + [c.pos_vertical_sigma_m]
            + [c.vel_horizontal_sigma_m_s] * 2
            + [c.vel_vertical_sigma_m_s]
        )
        if not c.enabled:
            self._sigma[:] = 0.0
        self.error = self._rng.normal(0.0, 1.0, 6) * self._sigma  # start in the stationary state

    def step(self, dt: float) -> None:
        if not self.config.enabled:
            return
        phi = math.exp(-dt / self.config.correlation_time_s)
        self.error = phi * self.error + math.sqrt(1 - phi * phi) * self._sigma * self._rng.normal(0.0, 1.0, 6)

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.error[:3]

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return self.error[3:]
