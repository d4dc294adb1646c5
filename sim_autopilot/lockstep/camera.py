"""The camera in lockstep: frames rendered on the world's clock, delivered after their latency."""

from __future__ import annotations

import asyncio
from collections import deque

from offboard_lander.errors import FrameSourceError
from offboard_lander.vision.frames import Frame, FrameSource, TimeBase

from ..world import World


class LockstepCamera(FrameSource):
    """Filled by the world task (``capture_if_due``); read by the app like any other camera."""

    name = "lockstep camera"

    def __init__(self, world: World):
        self.world = world
        self.latency_s = world.config.camera.latency_s
        self._queue: deque[tuple[float, Frame]] = deque()
        self._new = asyncio.Event()
        self.rendered = 0

    def capture_if_due(self) -> None:
        w = self.world
        if not w.camera.due(w.time_s):
            return
        f = w.camera.capture()
        self.rendered += 1
        self._queue.append(
            (f.capture_time_s + self.latency_s, Frame(f.seq, f.capture_time_s, f.image, TimeBase.VEHICLE))
        )
        self._new.set()

    async def open(self) -> None:
        pass

    async def read(self, timeout_s: float = 1.0) -> Frame:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._queue:
            self._new.clear()
            try:
                async with asyncio.timeout(max(deadline - loop.time(), 0.0)):
                    await self._new.wait()
            except TimeoutError:
                raise FrameSourceError(f"{self.name}: stalled, no frame for {timeout_s:.1f} s") from None
        ready, frame = self._queue.popleft()
        await asyncio.sleep(max(ready - self.world.time_s, 0.0))  # the capture latency
        return frame

    async def close(self) -> None:
        self._queue.clear()
