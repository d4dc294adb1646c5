"""A vehicle's boot clock on the local one, from its timestamped messages as they arrive.

receipt - stamp = offset + delay, and the delay is never negative: the least of many is the offset.
But the offset drifts (a real autopilot's crystal by a few ppm; PX4 SITL's clock runs about 2 %
slower than the wall clock on these machines: 20 ms per second), and the least of a window is then
its oldest sample's, up to a window's drift behind. So: the least in each of ``bins`` slices of the
last ``window_s``, a least-squares line through them (its slope clamped to MAX_DRIFT), read where
it is asked."""

from __future__ import annotations

from collections import deque

MAX_DRIFT = 0.05  # s/s: no clock worth flying on is further off


class VehicleClockMap:
    def __init__(self, window_s: float = 2.0, bins: int = 8):
        self.window_s = window_s
        self.bin_s = window_s / bins
        self._pairs: deque[tuple[float, float]] = deque()  # (local receipt s, receipt - stamp s)
        self._line: tuple[float, float, float] | None = None  # t, offset at t, drift (s/s)

    @property
    def known(self) -> bool:
        return bool(self._pairs)

    def add(self, local_s: float, vehicle_s: float) -> None:
        self._pairs.append((local_s, local_s - vehicle_s))
        while local_s - self._pairs[0][0] > self.window_s:
            self._pairs.popleft()
        self._line = None

    def to_local(self, vehicle_s: float) -> float:
        """``vehicle_s`` (the vehicle's boot clock) on the local clock; ``known`` first."""
        if self._line is None:
            self._line = self._fit()
        t, offset, drift = self._line
        return vehicle_s + offset + drift * (vehicle_s + offset - t)

    def _fit(self) -> tuple[float, float, float]:
        first = self._pairs[0][0]
        least: dict[int, tuple[float, float]] = {}
        for t, off in self._pairs:
            k = int((t - first) / self.bin_s)
            if k not in least or off < least[k][1]:
                least[k] = (t, off)
        pts = list(least.values())
        tm = sum(t for t, _ in pts) / len(pts)
        om = sum(o for _, o in pts) / len(pts)
        var = sum((t - tm) ** 2 for t, _ in pts)
        if len(pts) < 3 or var <= 0:
            t, off = min(pts, key=lambda p: p[1])
            return t, off, 0.0
        drift = sum((t - tm) * (o - om) for t, o in pts) / var
        return tm, om, max(-MAX_DRIFT, min(MAX_DRIFT, drift))
