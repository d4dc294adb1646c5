"""The time that control code reads: injected, never time.time().

``LoopClock`` reads the running asyncio loop's clock, so the very same code runs in real time
(``fly``) and in virtual time (``trial``, where the loop's clock jumps whenever every task waits).
``RealTimeClock`` is the same clock with deadlines kept to a fraction of a millisecond, for ``fly``.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t_s: float) -> None: ...


class LoopClock:
    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(max(t_s - self.now(), 0.0))


PRECISE_LAST_S = 0.0015  # the last stretch before a deadline (epoll rounds up to 1 ms), slept precisely


class RealTimeClock(LoopClock):
    """The loop's timers wake up to 1 ms late (epoll's resolution, rounded up), which made the
    100 Hz setpoint period jitter by a millisecond: wait on the loop until just before the
    deadline, then sleep the rest precisely (blocking the loop for at most PRECISE_LAST_S, while
    other threads run). Real time only: in virtual time the loop's clock is not the wall's."""

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(max(t_s - self.now() - PRECISE_LAST_S, 0.0))  # always yields to the loop
        rest_s = t_s - self.now()
        if rest_s > 0:
            time.sleep(rest_s)  # noqa: ASYNC251 -- deliberate: a bounded, precise block
