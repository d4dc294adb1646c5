"""Wind: a mean vector plus Gauss-Markov gusts per axis (NED, m/s), seeded."""

from __future__ import annotations

import math

import numpy as np

from .noise import Normals


class Wind:
    def __init__(
        self,
        mean_ned_m_s: tuple[float, float, float],
        gust_sigma_m_s: float,
        gust_time_s: float,
        rng: np.random.Generator,
    ):
        self.mean = tuple(float(v) for v in mean_ned_m_s)
        self.sigma = (gust_sigma_m_s, gust_sigma_m_s, 0.3 * gust_sigma_m_s)
        self.tau = gust_time_s
        self.gust = (rng.normal(0.0, 1.0, 3) * self.sigma).tolist()
        self.ned_m_s = self._total()
        self._normals = Normals(rng, 3)

    def _total(self) -> tuple[float, float, float]:
        return tuple(m + g for m, g in zip(self.mean, self.gust, strict=True))

    def step(self, dt: float) -> None:
        if not any(self.sigma):
            return
        phi = math.exp(-dt / self.tau)
        drive = math.sqrt(1 - phi * phi)
        noise = self._normals.next()
        self.gust = [phi * g + drive * s * n for g, s, n in zip(self.gust, self.sigma, noise, strict=True)]
        self.ned_m_s = self._total()
