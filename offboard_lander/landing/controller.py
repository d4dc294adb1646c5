"""Horizontal velocity feedforward plus PID per axis (paper eq. 3-4), and vertical P (eq. 5).

Units: error in m, output in m/s; kp in 1/s, ki in 1/s^2, kd in s. The horizontal output is
clamped to a maximum speed (its norm); the integrator stops growing while the output saturates
(anti-windup), its contribution is bounded, and it fades instead of integrating when told to (the
core does while the UGV manoeuvres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .params import PidGains


@dataclass
class HorizontalPid:
    gains: PidGains
    max_speed_m_s: float
    integral_m_s: list[float] = field(default_factory=lambda: [0.0, 0.0])  # ki * integral, per axis
    _t: float | None = None

    def reset(self) -> None:
        self.integral_m_s = [0.0, 0.0]
        self._t = None

    def step(self, t_s: float, error_ne_m: tuple[float, float], error_rate_ne_m_s: tuple[float, float],
             feedforward_ne_m_s: tuple[float, float],
             fade_s: float | None = None) -> tuple[float, float]:  # fmt: skip
        """v = v_ff + kp e + ki \\int e dt + kd de/dt, clamped to max speed. ``fade_s``: instead of
        integrating, the integral fades with this time constant (what it learnt no longer holds)."""
        g = self.gains
        dt = 0.0 if self._t is None else max(t_s - self._t, 0.0)
        self._t = t_s
        raw = [
            feedforward_ne_m_s[i]
            + g.kp_per_s * error_ne_m[i]
            + self.integral_m_s[i]
            + g.kd_s * error_rate_ne_m_s[i]
            for i in range(2)
        ]
        out = clamp_norm(raw, self.max_speed_m_s)
        if fade_s is not None:
            self.integral_m_s = [x * math.exp(-dt / fade_s) for x in self.integral_m_s]
            return out[0], out[1]
        saturated = out != raw
        for i in range(2):
            pushing_out = saturated and error_ne_m[i] * raw[i] > 0
            if not pushing_out:
                lim = g.integral_limit_m_s
                self.integral_m_s[i] = min(
                    max(self.integral_m_s[i] + g.ki_per_s2 * error_ne_m[i] * dt, -lim), lim
                )
        return out[0], out[1]


def vertical_velocity(height_m: float, reference_m: float, gain_per_s: float, max_m_s: float) -> float:
    """Eq. 5: NED down velocity towards the reference height above the deck (positive: descend)."""
    v = gain_per_s * (height_m - reference_m)
    return min(max(v, -max_m_s), max_m_s)


def clamp_norm(v: list[float], limit: float) -> list[float]:
    """``v`` (any length) scaled down to ``limit`` in size, if it is longer; else ``v`` itself."""
    n = math.hypot(*v)
    return v if n <= limit else [x * limit / n for x in v]
