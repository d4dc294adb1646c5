"""Step- and sine-response metrics, as tests/data/px4_sih/summary.md defines them.

The same functions measure the real PX4 traces and the simulator, so the comparison is like for
like. Inputs are plain arrays of time (s) and values; NaNs are dropped.
"""

from __future__ import annotations

import math

import numpy as np


def _clean(t, v):
    t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
    ok = ~(np.isnan(t) | np.isnan(v))
    return t[ok], v[ok]


def first_crossing(t, v, level: float, t_from: float = 0.0) -> float:
    """First time at or after ``t_from`` that ``v`` reaches ``level`` (from below), else NaN."""
    t, v = _clean(t, v)
    idx = np.nonzero((t >= t_from) & (v >= level))[0]
    return float(t[idx[0]]) if idx.size else math.nan


def rise_of_final(t, v, cmd: float, t_step: float, t_end: float) -> float:
    """10-90 % rise time of the change to the mean over the last 2 s of the hold (v normalised so the
    step is positive: pass ``v * sign(cmd)`` and ``abs(cmd)``)."""
    t, v = _clean(t, v)
    v0 = float(np.mean(v[(t >= t_step - 0.5) & (t < t_step)])) if np.any(t < t_step) else 0.0
    final = float(np.mean(v[(t >= t_end - 2.0) & (t < t_end)]))
    change = final - v0
    t10 = first_crossing(t, v, v0 + 0.1 * change, t_step)
    t90 = first_crossing(t, v, v0 + 0.9 * change, t_step)
    return t90 - t10


def peak_horizontal_accel(t, vn, ve, t_from: float, t_to: float) -> float:
    """|d(vn, ve)/dt| by finite differences and a 3-sample moving average, peak in [t_from, t_to]."""
    t = np.asarray(t, dtype=float)
    vn, ve = np.asarray(vn, dtype=float), np.asarray(ve, dtype=float)
    dt = np.diff(t)
    an, ae = np.diff(vn) / dt, np.diff(ve) / dt
    mag = np.hypot(an, ae)
    smooth = np.convolve(mag, np.ones(3) / 3, mode="same")
    tm = 0.5 * (t[1:] + t[:-1])
    window = (tm >= t_from) & (tm <= t_to)
    return float(np.nanmax(smooth[window]))


def peak_tilt_deg(t, roll, pitch, t_from: float, t_to: float) -> float:
    t = np.asarray(t, dtype=float)
    tilt = np.degrees(np.arccos(np.cos(np.asarray(roll)) * np.cos(np.asarray(pitch))))
    return float(np.nanmax(tilt[(t >= t_from) & (t <= t_to)]))


def sine_fit(t, v, freq_hz: float, t_from: float, t_to: float) -> tuple[float, float]:
    """Least-squares fit v = a sin(wt) + b cos(wt) + c over the window: (amplitude, phase rad)."""
    t, v = _clean(t, v)
    w = (t >= t_from) & (t <= t_to)
    om = 2 * math.pi * freq_hz
    a = np.column_stack([np.sin(om * t[w]), np.cos(om * t[w]), np.ones(w.sum())])
    (s, c, _), *_ = np.linalg.lstsq(a, v[w], rcond=None)
    return float(math.hypot(s, c)), float(math.atan2(c, s))


def sine_gain_phase(t, cmd, resp, freq_hz: float, t_from: float, t_to: float) -> tuple[float, float]:
    """Gain and phase lag (deg, positive = response lags) of ``resp`` against ``cmd``."""
    amp_c, ph_c = sine_fit(t, cmd, freq_hz, t_from, t_to)
    amp_r, ph_r = sine_fit(t, resp, freq_hz, t_from, t_to)
    lag = math.degrees((ph_c - ph_r + math.pi) % (2 * math.pi) - math.pi)
    return amp_r / amp_c, lag
