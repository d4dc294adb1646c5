"""The simulator's camera as a frame source, in-process: frames rendered on the world's clock
(sim_autopilot's ``World.camera``), delivered after their latency, for trials on a virtual clock.

Stamped as the world's ``camera.stamps_capture_time`` says: with their true capture time (the
vehicle's clock), or, as a real camera's frames are, on arrival minus the latency the mission
configures (``latency_s``: the world's true latency differs from it and jitters). The in-process
vehicle's clock is the world's, so arrival is read on it. As the MJPEG stream's, each frame goes
through JPEG at the camera's quality and is decoded after it arrives (the world's lockstep section:
``jpeg``, ``decode_s``), unless the world makes that free."""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable

from sim_autopilot.camera.stream import encode_jpeg
from sim_autopilot.world import World

from ..errors import FrameSourceError, FrameStall
from .frames import Frame, FrameSource, TimeBase
from .mjpeg_source import decode_jpeg

WATCHED_S = 1.0  # a reader within this long counts as watching
QUEUE_FRAMES = 2  # like a real stream: the newest frames, never a backlog


class InProcessCamera(FrameSource):
    """Filled by the trial's world task (``capture_if_due``) while open and read; read like any other camera.

    Every ``open`` starts with no frames: none rendered before it, or for an earlier open, come out."""

    name = "in-process camera"

    def __init__(self, world: World, latency_s: float, now_s: Callable[[], float] | None = None):
        """``latency_s``: what the mission configures (capture -> arrival), for host stamps;
        ``now_s``: the lander's clock on the world's time base (default: the world's own, which
        moves in 10 ms steps), read when a frame arrives and is stamped."""
        self.world = world
        self.latency_s = latency_s
        self._now_s = now_s or (lambda: world.time_s)
        self._true_stamps = world.config.camera.stamps_capture_time
        costs = world.config.lockstep
        self._jpeg_quality = world.config.camera.jpeg_quality if costs.jpeg else None
        self._decode_s = costs.decode_s
        self._queue: deque[tuple[float, Frame]] = deque(maxlen=QUEUE_FRAMES)
        self._new = asyncio.Event()
        self._watched_until = -1.0
        self._open = False
        self.rendered = 0

    def capture_if_due(self) -> None:
        w = self.world
        if not self._open or not w.camera.due(w.time_s) or w.time_s > self._watched_until:
            return
        f = w.camera.capture()
        self.rendered += 1
        image = f.image if self._jpeg_quality is None else _through_jpeg(f.image, self._jpeg_quality)
        self._queue.append(
            (f.capture_time_s + f.latency_s, Frame(f.seq, f.capture_time_s, image, TimeBase.VEHICLE))
        )
        self._new.set()

    async def open(self) -> None:
        if self._open:
            raise FrameSourceError(f"{self.name}: already open (close it first)")
        self._queue.clear()
        self._watched_until = -1.0
        self._open = True

    async def read(self, timeout_s: float = 1.0) -> Frame:
        if not self._open:
            raise FrameSourceError(f"{self.name}: not open (open it before reading)")
        self._watched_until = self.world.time_s + WATCHED_S
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._queue:
            self._new.clear()
            try:
                async with asyncio.timeout(max(deadline - loop.time(), 0.0)):
                    await self._new.wait()
            except TimeoutError:
                raise FrameStall(f"{self.name}: stalled, no frame for {timeout_s:.1f} s") from None
            if not self._open:
                raise FrameSourceError(f"{self.name}: closed while a read waited")
        ready, frame = self._queue.popleft()
        now = self._now_s()
        arrived_s = max(ready, now)  # waited for, or read late from the queue
        await asyncio.sleep(max(ready - now, 0.0) + self._decode_s)  # the latency, then the decode
        if self._true_stamps:
            return frame
        return Frame(frame.seq, arrived_s - self.latency_s, frame.image, TimeBase.HOST)

    async def close(self) -> None:
        self._open = False
        self._queue.clear()
        self._watched_until = -1.0  # nothing is rendered for a closed camera
        self._new.set()  # a read waiting now sees it closed


def _through_jpeg(image, quality: int):
    """The image as the lander decodes it from the simulator's stream (its encoder, its decoder)."""
    jpeg = encode_jpeg(image, quality)
    decoded = None if jpeg is None else decode_jpeg(jpeg)
    if decoded is None:
        raise FrameSourceError("in-process camera: a frame did not survive its JPEG encoding")
    return decoded
