"""A vehicle's boot clock on the local one, from its timestamped messages as they arrive.

receipt - stamp = offset + delay, and the delay is never negative: the least of many is the offset.
But the offset drifts (a real autopilot's crystal by a few ppm; PX4 SITL's clock runs about 2 %
slower than the wall clock on these machines: 20 ms per second), and the least of a window is then
its oldest sample's, up to a window's drift behind. So: the least of each half of the last
``window_s``, the line through the two, read where it is asked."""

from __future__ import annotations

from collections import deque


class VehicleClockMap:
    def __init__(self, window_s: float = 2.0):
        self.window_s = window_s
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
        half = self._pairs[-1][0] - self.window_s / 2
        old = [p for p in self._pairs if p[0] < half]
        new = [p for p in self._pairs if p[0] >= half]
        t2, o2 = min(new, key=lambda p: p[1])
        if not old:
            return t2, o2, 0.0
        t1, o1 = min(old, key=lambda p: p[1])
        return t2, o2, (o2 - o1) / (t2 - t1) if t2 > t1 else 0.0
