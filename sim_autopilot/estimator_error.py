"""PX4-like estimator error: what a vehicle reports is the truth plus a slow, seeded error.

Each component is a first-order Gauss-Markov process seen through a low-pass filter: biased for
seconds to tens of seconds, as PX4 SITL's EKF is (scripts/px4_ekf_error.py), but smooth, as an
EKF's output is. (A bare Gauss-Markov process is not differentiable: at 100 Hz its steps would read
as metres per second of fake velocity.) The truth is kept apart for the report.

On the ground a vehicle with a distance sensor has its height pulled to the truth: with
``ground_converge_m_s`` the vertical position error shrinks at that rate while it stands, and the
reported vertical velocity shows the motion (PX4 SITL's EKF, landed, reads its height sinking
0.3-0.9 m at 0.1-0.4 m/s for seconds: its land detector waits for that vertical speed to fall
under LNDMC_Z_VEL_MAX). In the air that correction fades at the position's correlation time.
"""

from __future__ import annotations

import math

import numpy as np

from .noise import Normals
from .world_file import AttitudeErrorSpec, EstimatorErrorSpec

SMOOTHING_TIME_S = 2.0  # the low-pass filter's time constant


class EstimatorError:
    """Gauss-Markov error on position and velocity (NED), advanced once per control tick."""

    def __init__(self, config: EstimatorErrorSpec, rng: np.random.Generator):
        """``config``: the standard deviations of the reported-minus-true error, its correlation times."""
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
        taus = [c.pos_correlation_time_s or c.correlation_time_s] * 3 + [c.correlation_time_s] * 3
        # the low-pass filter takes a little variance away: give it back, so sigma is what it says
        self._sigma_raw = [
            s * math.sqrt(1 + SMOOTHING_TIME_S / tau) for s, tau in zip(sigma.tolist(), taus, strict=True)
        ]
        self._taus = taus
        self._raw = (rng.normal(0.0, 1.0, 6) * self._sigma_raw).tolist()
        self._error = list(self._raw)  # start in the stationary state
        self._ground_fix_m = 0.0  # added to the vertical position error: the distance sensor's pull
        self.error = np.array(self._error)
        self._normals = Normals(rng, 6)
        self._dt: float | None = None  # the step's constants, for the last dt (always the same)

    def step(self, dt: float, grounded: bool = False) -> None:
        """Advance by ``dt`` (> 0); ``grounded``: the vehicle stands (for ground_converge_m_s)."""
        if not self.config.enabled or dt <= 0:
            return
        c = self.config
        if dt != self._dt:
            phis = [math.exp(-dt / tau) for tau in self._taus]
            self._dt, self._phis, self._smooth = dt, phis, min(dt / SMOOTHING_TIME_S, 1.0)
            self._drive_sigma = [
                math.sqrt(1 - phi * phi) * s for phi, s in zip(phis, self._sigma_raw, strict=True)
            ]
        smooth = self._smooth
        noise = self._normals.next()
        self._raw = [
            phi * r + ds * n
            for phi, r, ds, n in zip(self._phis, self._raw, self._drive_sigma, noise, strict=True)
        ]
        self._error = [e + (r - e) * smooth for e, r in zip(self._error, self._raw, strict=True)]
        error = list(self._error)
        if c.ground_converge_m_s > 0:
            before = self._ground_fix_m
            if grounded:  # towards cancelling the vertical error, at most at the rate
                gap = -self._error[2] - before
                self._ground_fix_m = before + max(
                    -c.ground_converge_m_s * dt, min(c.ground_converge_m_s * dt, gap)
                )
            else:
                self._ground_fix_m = before * self._phis[2]
            error[2] += self._ground_fix_m
            error[5] += (self._ground_fix_m - before) / dt  # the height's motion, in its velocity
        self.error = np.array(error)

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.error[:3]

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return self.error[3:]


class AttitudeError:
    """PX4-like error on the reported attitude: per axis (roll, pitch, yaw) a first-order
    Gauss-Markov bias plus white noise on every sample (rad), advanced once per control tick."""

    def __init__(self, config: AttitudeErrorSpec, rng: np.random.Generator):
        c = config
        on = 1.0 if c.enabled else 0.0
        axes_deg = (c.bias_sigma_deg, c.bias_sigma_deg, c.yaw_bias_sigma_deg)
        self._sigma = [math.radians(s) * on for s in axes_deg]
        self._noise = math.radians(c.noise_sigma_deg) * on
        self._tau = c.correlation_time_s
        self.enabled = bool(on) and (any(self._sigma) or self._noise > 0)
        self._bias = (rng.normal(0.0, 1.0, 3) * self._sigma).tolist()  # the stationary state
        self._normals = Normals(rng, 6)
        self.error_rad: tuple[float, float, float] = tuple(self._bias)

    def step(self, dt: float) -> None:
        if not self.enabled or dt <= 0:
            return
        phi = math.exp(-dt / self._tau)
        drive = math.sqrt(1 - phi * phi)
        n = self._normals.next()
        self._bias = [phi * b + drive * s * z for b, s, z in zip(self._bias, self._sigma, n[:3], strict=True)]
        self.error_rad = tuple(b + self._noise * z for b, z in zip(self._bias, n[3:], strict=True))
