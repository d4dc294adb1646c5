"""Any camera cv2.VideoCapture opens (device, file, RTSP/UDP URL, GStreamer pipeline).

A worker thread grabs continuously and keeps only the newest frame, so a slow consumer sees
fresh frames rather than a backlog; ``read`` waits for a frame newer than the last one returned.
"""

from __future__ import annotations

import asyncio
import threading
import time

import cv2

from ..errors import FrameSourceError
from .frames import Frame, FrameSource, TimeBase

OPEN_TIMEOUT_MS = 5000
READ_TIMEOUT_MS = 3000


class CaptureSource(FrameSource):
    def __init__(self, target: str | int, latency_s: float = 0.0):
        self.target = target
        self.name = str(target)
        self.latency_s = latency_s
        self._cap: cv2.VideoCapture | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._ended: str | None = None
        self._seq = 0
        self._returned = 0

    async def open(self) -> None:
        def _open() -> cv2.VideoCapture:
            params = [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
                OPEN_TIMEOUT_MS,
                cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                READ_TIMEOUT_MS,
            ]
            return cv2.VideoCapture(self.target, cv2.CAP_ANY, params)

        self._cap = await asyncio.to_thread(_open)
        if not self._cap.isOpened():
            raise FrameSourceError(f"camera {self.target!r}: cannot be opened by cv2.VideoCapture")
        self._thread = threading.Thread(target=self._grab, name=f"camera {self.target}", daemon=True)
        self._thread.start()

    def _grab(self) -> None:
        while not self._stop.is_set():
            ok, image = self._cap.read()
            now = time.monotonic()
            with self._cond:
                if not ok:
                    self._ended = "ended or stopped delivering frames"
                    self._cond.notify_all()
                    return
                if image.ndim == 3:
                    image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
                self._seq += 1
                self._latest = Frame(self._seq, now - self.latency_s, image, TimeBase.HOST)
                self._cond.notify_all()

    async def read(self, timeout_s: float = 1.0) -> Frame:
        def _wait() -> Frame | None:
            with self._cond:
                self._cond.wait_for(
                    lambda: self._ended or (self._latest and self._latest.seq > self._returned), timeout_s
                )
                if self._latest is not None and self._latest.seq > self._returned:
                    return self._latest
                return None

        frame = await asyncio.to_thread(_wait)
        if frame is None:
            reason = self._ended or f"stalled, no frame for {timeout_s:.1f} s"
            raise FrameSourceError(f"camera {self.target!r}: {reason}")
        self._returned = frame.seq
        return frame

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, READ_TIMEOUT_MS / 1000 + 1)
        if self._cap is not None:
            self._cap.release()
