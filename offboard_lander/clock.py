"""The time that control code reads: injected, never time.time().

``LoopClock`` reads the running asyncio loop's clock, so the very same code runs in real time
(``fly``) and in virtual time (``trial``, where the loop's clock jumps whenever every task waits).

In real time the loop's timers must keep 100 Hz deadlines. asyncio's default loop on Linux waits
in epoll, which takes whole milliseconds and rounds up: every timer fired up to 1 ms late, and a
100 Hz setpoint period jittered by a millisecond. ``run_realtime`` runs a loop that waits in
select(2) instead, whose timeout has microseconds: the timers fire a fraction of a millisecond
after their deadline, and nothing has to block the loop to get there. It also makes other threads
(detection, frame decoding, MAVSDK's callbacks) hand the GIL back to the loop within 1 ms instead
of Python's default 5 ms, when the loop wakes while one of them runs Python code. With
``realtime_priority`` its thread runs under SCHED_FIFO where the process may (``sched``), so that
the wait is not behind other work for a core.
"""

from __future__ import annotations

import asyncio
import selectors
import sys
from collections.abc import Coroutine
from typing import Protocol, TypeVar

from .sched import make_normal, make_realtime

T = TypeVar("T")


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t_s: float) -> None: ...


class LoopClock:
    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(max(t_s - self.now(), 0.0))


def realtime_loop() -> asyncio.AbstractEventLoop:
    """An event loop whose timers have microsecond resolution (select's; file descriptors below
    1024, which a process with a handful of sockets keeps)."""
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


GIL_SWITCH_INTERVAL_S = 0.001  # how long a thread running Python may keep the loop waiting


def run_realtime(coro: Coroutine[object, object, T], realtime_priority: bool = False) -> T:
    """``asyncio.run`` on a ``realtime_loop``: for everything that keeps real-time deadlines.
    ``realtime_priority``: the loop's thread under SCHED_FIFO while it runs (for `fly`)."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    elevated = realtime_priority and make_realtime()
    try:
        with asyncio.Runner(loop_factory=realtime_loop) as runner:
            return runner.run(coro)
    finally:
        sys.setswitchinterval(before)
        if elevated:
            make_normal(0)
