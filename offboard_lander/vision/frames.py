"""Frame sources: one small interface for every camera, yielding (capture time, image).

    async with open_frame_source("http://127.0.0.1:8090/camera.mjpg") as source:  # open_source.py
        frame = await source.read(timeout_s=1.0)

``read`` returns the next frame, or raises FrameStall (no frame within the timeout; the source
may deliver again), FrameSourceError (ended, cannot be opened) or FrameDecodeError (this frame was
garbage; the next read may succeed).

Capture times are in the source's time base: VEHICLE (the simulator stamps frames with the
UAV's boot clock, the time base of ATTITUDE.time_boot_ms) or HOST (time.monotonic() at reception
minus the configured latency, for cameras that stamp nothing).
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

import numpy as np


class TimeBase(enum.StrEnum):
    VEHICLE = "vehicle"
    HOST = "host"


@dataclass(frozen=True, slots=True)
class Frame:
    seq: int
    capture_time_s: float
    image: np.ndarray  # greyscale uint8 (H, W)
    time_base: TimeBase
    captured_monotonic_s: float | None = None  # the host's clock at capture, when the source knows it


class FrameSource(ABC):
    """A camera. Use as ``async with``; ``read`` waits at most ``timeout_s`` for a frame."""

    name: str = "camera"

    async def __aenter__(self) -> FrameSource:
        await self.open()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    @abstractmethod
    async def open(self) -> None: ...

    @abstractmethod
    async def read(self, timeout_s: float = 1.0) -> Frame: ...

    @abstractmethod
    async def close(self) -> None: ...


class LocalTimeFrames(FrameSource):
    """Frames stamped on the vehicle's clock, restamped on the local one (``to_local``).

    Host-stamped frames already are on the local clock (the asyncio loop's, time.monotonic)."""

    def __init__(self, source: FrameSource, to_local):
        self.source = source
        self.to_local = to_local
        self.name = source.name

    async def open(self) -> None:
        await self.source.open()

    async def read(self, timeout_s: float = 1.0) -> Frame:
        f = await self.source.read(timeout_s)
        if f.time_base is not TimeBase.VEHICLE:
            return f
        return replace(f, capture_time_s=self.to_local(f.capture_time_s))

    async def close(self) -> None:
        await self.source.close()
