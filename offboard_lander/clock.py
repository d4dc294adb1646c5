"""The time that control code reads: injected, never time.time().

``LoopClock`` reads the running asyncio loop's clock, so the very same code runs in real time
(``fly``) and in virtual time (``trial``, where the loop's clock jumps whenever every task waits).
"""

from __future__ import annotations

import asyncio
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t_s: float) -> None: ...


class LoopClock:
    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(max(t_s - self.now(), 0.0))
