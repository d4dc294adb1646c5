"""The paper's tuning metrics (section 4.4), on a trace of the horizontal error. Pure functions.

The trace starts at the switch from GPS position control to vision velocity control (the tag's
first sighting) and ends at touchdown.
- settling time: from the start until the error enters the band (default 0.1 m) and stays in it;
- overshoot: how far the UAV passes the tag, along the direction of the initial error (a step
  response's overshoot, in metres; 0 when it never goes past).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

BAND_M = 0.1


def settling_time_s(
    t_s: Sequence[float], err_ne_m: Sequence[tuple[float, float]], band_m: float = BAND_M
) -> float:
    """Time from the trace's start until |error| stays within ``band_m``; inf if it never settles."""
    if not t_s:
        return math.inf
    last_out = None
    for i, (n, e) in enumerate(err_ne_m):
        if math.hypot(n, e) > band_m:
            last_out = i
    if last_out is None:
        return 0.0
    if last_out == len(t_s) - 1:
        return math.inf
    return t_s[last_out + 1] - t_s[0]


def overshoot_m(err_ne_m: Sequence[tuple[float, float]]) -> float:
    """How far past zero the error goes, along the direction of the initial error."""
    if not err_ne_m:
        return 0.0
    n0, e0 = err_ne_m[0]
    norm = math.hypot(n0, e0)
    if norm < 1e-9:
        return 0.0
    un, ue = n0 / norm, e0 / norm
    return max(0.0, -min(n * un + e * ue for n, e in err_ne_m))
