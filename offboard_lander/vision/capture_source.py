"""Any camera cv2.VideoCapture opens (device, file, RTSP/UDP/TCP URL, GStreamer pipeline).

A worker thread grabs continuously and keeps only the newest frame, so a slow consumer sees
fresh frames rather than a backlog; ``read`` waits for a frame newer than the last one returned.
Frames are stamped with the host's clock at reception minus ``latency_s`` (TimeBase.HOST).

Every ``open`` starts afresh (a new capture, worker and frame count from 1), so the source can be
opened, closed and opened again any number of times; ``close`` is idempotent.

A network stream (``rtsp://``, ``udp://``, ``tcp://``, ``http://``, ...: ``drains_backlog``)
starts with a backlog: FFmpeg probes a stream without a container (a raw MJPEG byte stream on
``tcp://``) for about 4 s before ``open`` returns and buffers the frames it read meanwhile, which
would come first, stamped as new though seconds old. So the worker first discards every frame
whose grab returns sooner than a live stream delivers one (``LIVE_GRAB_S``, or half the stream's
frame period if that is shorter) and delivers from the second grab in a row that had to wait for
its frame (so seq starts past the discarded); it logs how many it discarded. It stops discarding
after ``DRAIN_MAX_S`` regardless (a video file on a server reads fast throughout), with a warning,
and delivers what comes; a ``read`` meanwhile waits for it. Devices, video files and GStreamer
pipelines (which may read a file, ``filesrc ! ...``; a live one bounds its own queue, ``appsink
max-buffers=1 drop=true``) deliver every frame from the first.
``OPENCV_FFMPEG_CAPTURE_OPTIONS=probesize;32`` in the environment skips FFmpeg's probing and so
the wait in ``open`` (OpenCV's "environment variables reference"; setting it replaces OpenCV's
default ``rtsp_transport;tcp``, so add that for RTSP).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from urllib.parse import urlsplit

import cv2

from ..errors import FrameSourceError, FrameStall
from .frames import Frame, FrameSource, TimeBase

log = logging.getLogger(__name__)

OPEN_TIMEOUT_MS = 5000
READ_TIMEOUT_MS = 3000
JOIN_TIMEOUT_S = READ_TIMEOUT_MS / 1000 + 1  # a worker blocked in cap.grab() returns within this
NETWORK_SCHEMES = frozenset(
    {"rtsp", "rtsps", "rtmp", "rtmps", "rtp", "srtp", "srt", "udp", "tcp", "http", "https"}
)
# A grab of a buffered frame returns once it is decoded; a live one waits for the frame to arrive.
# The simulator's 640x480 MJPEG at 30 Hz through tests/mjpeg_relay.py: buffered 0.4-0.8 ms, but
# 2.5-6 ms when the grab waits for the GIL (the relay's loop in the same process) and once in
# ~1300 grabs 8.6 ms; live 15-47 ms (median 29; the first live grab after the backlog may wait less).
LIVE_GRAB_S = 0.008
LIVE_GRABS = 2  # in a row end the backlog: a single grab may have waited on other threads instead
DRAIN_MAX_S = 2.0  # the relay's ~130 buffered frames drained in 0.07-0.15 s


def drains_backlog(target: str | int) -> bool:
    """Whether ``target`` is a network stream, whose frames buffered during open are discarded."""
    if not isinstance(target, str) or "!" in target:  # a device index, or a GStreamer pipeline
        return False
    return urlsplit(target.strip()).scheme.lower() in NETWORK_SCHEMES


class _Grabber:
    """One open of the camera: its capture, the worker thread that owns it, and the newest frame."""

    def __init__(self, cap: cv2.VideoCapture, name: str, latency_s: float, drain: bool):
        self.cap = cap
        self.name = name
        self.latency_s = latency_s
        self.stop = threading.Event()
        self.cond = threading.Condition()
        self.latest: Frame | None = None
        self.ended: str | None = None
        self.draining = drain  # discarding the frames buffered during open
        self.waits = 0  # the grabs in a row that waited for their frame, while draining
        self.returned = 0  # the seq of the last frame taken
        self.thread = threading.Thread(target=self._run, name=f"camera {name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        seq = 0  # every frame grabbed counts, discarded or not: seq n is the stream's n-th frame
        started = time.monotonic()
        try:
            fps = self.cap.get(cv2.CAP_PROP_FPS) if self.draining else 0.0
            live_grab_s = min(LIVE_GRAB_S, 0.5 / fps) if fps > 0 else LIVE_GRAB_S
            while not self.stop.is_set():
                before = time.monotonic()
                ok = self.cap.grab()
                now = time.monotonic()
                seq += 1
                if ok and self.draining and not self._backlog_ends(seq, now - before >= live_grab_s, started):
                    continue
                ok, image = self.cap.retrieve() if ok else (False, None)
                if not ok:
                    self._end("ended or stopped delivering frames")
                    return
                if image.ndim == 3:
                    image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
                with self.cond:
                    self.draining = False
                    self.latest = Frame(seq, now - self.latency_s, image, TimeBase.HOST)
                    self.cond.notify_all()
        except Exception as err:  # OpenCV's own errors: the reads say why, not "stalled"
            self._end(f"failed: {err}")
        finally:
            self.cap.release()  # here, not in close: never while this thread is inside cap.grab()

    def _backlog_ends(self, seq: int, waited: bool, started: float) -> bool:
        """Whether frame ``seq``, just grabbed, is delivered: it and the one before had to wait to arrive,
        or time is up."""
        self.waits = self.waits + 1 if waited else 0
        if self.waits >= LIVE_GRABS:
            log.info("camera %r: discarded %d frames buffered while it opened", self.name, seq - 1)
            return True
        draining_s = time.monotonic() - started
        if draining_s >= DRAIN_MAX_S:
            log.warning(
                "camera %r: frames still come faster than a live stream's after %.1f s (%d discarded); "
                "delivering them, their stamps may be late",
                self.name, draining_s, seq - 1,
            )  # fmt: skip
            return True
        return False

    def _end(self, reason: str) -> None:
        with self.cond:
            self.ended = self.ended or reason
            self.cond.notify_all()

    def take_newer(self, timeout_s: float) -> Frame | None:
        """The newest frame if it is newer than the last one taken, waiting at most ``timeout_s`` (after
        the backlog is discarded)."""
        with self.cond:
            self.cond.wait_for(lambda: self.ended or not self.draining, DRAIN_MAX_S)  # the stream delivers
            self.cond.wait_for(lambda: self.ended or self._newer(), timeout_s)
            if not self._newer():
                return None
            self.returned = self.latest.seq
            return self.latest

    def _newer(self) -> bool:
        return self.latest is not None and self.latest.seq > self.returned

    def close(self) -> None:
        self.stop.set()
        self._end("closed")  # a read waiting now returns at once


class CaptureSource(FrameSource):
    def __init__(self, target: str | int, latency_s: float = 0.0):
        self.target = target
        self.name = str(target)
        self.latency_s = latency_s
        self._grabber: _Grabber | None = None

    async def open(self) -> None:
        if self._grabber is not None:
            raise FrameSourceError(f"camera {self.target!r}: already open (close it first)")

        def _open() -> cv2.VideoCapture:
            params = [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
                OPEN_TIMEOUT_MS,
                cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                READ_TIMEOUT_MS,
            ]
            return cv2.VideoCapture(self.target, cv2.CAP_ANY, params)

        cap = await asyncio.to_thread(_open)
        if not cap.isOpened():
            cap.release()
            raise FrameSourceError(f"camera {self.target!r}: cannot be opened by cv2.VideoCapture")
        self._grabber = _Grabber(cap, self.name, self.latency_s, drains_backlog(self.target))

    async def read(self, timeout_s: float = 1.0) -> Frame:
        grabber = self._grabber
        if grabber is None:
            raise FrameSourceError(f"camera {self.target!r}: not open (open it before reading)")
        frame = await asyncio.to_thread(grabber.take_newer, timeout_s)
        if frame is None and grabber.ended:
            raise FrameSourceError(f"camera {self.target!r}: {grabber.ended}")
        if frame is None:
            raise FrameStall(f"camera {self.target!r}: stalled, no frame for {timeout_s:.1f} s")
        return frame

    async def close(self) -> None:
        grabber, self._grabber = self._grabber, None
        if grabber is None:
            return
        grabber.close()
        await asyncio.to_thread(grabber.thread.join, JOIN_TIMEOUT_S)
        if grabber.thread.is_alive():
            log.warning("camera %r: its capture thread did not stop in %.0f s", self.target, JOIN_TIMEOUT_S)
