"""The camera as a network stream that ordinary tools open: MJPEG over HTTP on loopback.

    http://127.0.0.1:8090/camera.mjpg   multipart/x-mixed-replace (cv2.VideoCapture, VLC, browsers)
    http://127.0.0.1:8090/              a page showing it
    http://127.0.0.1:8090/snapshot.jpg  the latest frame

Each part carries ``X-Frame-Seq`` and ``X-Capture-Monotonic`` (the host's monotonic clock at
capture, for measuring the latency of a pipeline on the same machine), and with the world's
``camera.stamps_capture_time`` ``X-Capture-Time`` (simulation seconds, the UAV's boot clock, the
time base of ATTITUDE.time_boot_ms); without it, as from a real camera, the reader stamps frames on
arrival. Frames leave the simulator after their latency (the world's ``latency_s`` and its
jitter). Slow clients get the newest frame, never a backlog.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import cv2
import numpy as np

log = logging.getLogger(__name__)

BOUNDARY = "frame"
PAGE = (
    b"<!doctype html><title>offboard-lander sim camera</title>"
    b"<body style='margin:0;background:#222'><img src='/camera.mjpg' style='width:100%'></body>"
)


def encode_jpeg(image: np.ndarray, quality: int) -> bytes | None:
    """A frame as the stream sends it, at the world's ``camera.jpeg_quality`` (None: OpenCV could
    not encode it)."""
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return jpeg.tobytes() if ok else None


class MjpegServer:
    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self._clients: set[asyncio.Queue] = set()
        self._server: asyncio.Server | None = None
        self.latest: tuple[bytes, float, int, float] | None = None
        self.frames_sent = 0

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/camera.mjpg"

    @property
    def has_clients(self) -> bool:
        return bool(self._clients)

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._handle, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            for q in list(self._clients):
                q.put_nowait(None)
            with contextlib.suppress(Exception):
                async with asyncio.timeout(2):
                    await self._server.wait_closed()

    def publish(
        self, jpeg: bytes, capture_time_s: float | None, seq: int, captured_monotonic_s: float = 0.0
    ) -> None:
        """Hand a frame to every client (called when its latency has elapsed); ``capture_time_s``
        None: the frame carries no capture time."""
        self.latest = (jpeg, capture_time_s, seq, captured_monotonic_s)
        for q in self._clients:
            if q.full():
                q.get_nowait()  # drop the stale frame: clients get the newest
            q.put_nowait(self.latest)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            async with asyncio.timeout(5):
                request = await reader.readuntil(b"\r\n\r\n")
            path = request.split(b" ", 2)[1].decode(errors="replace") if request.count(b" ") >= 2 else "/"
            if path.startswith("/camera.mjpg"):
                await self._stream(writer)
            elif path.startswith("/snapshot.jpg") and self.latest is not None:
                jpeg, t, seq, _ = self.latest
                writer.write(_headers(200, "image/jpeg", len(jpeg), t, seq) + jpeg)
            elif path == "/":
                writer.write(_headers(200, "text/html", len(PAGE)) + PAGE)
            else:
                writer.write(_headers(404, "text/plain", 9) + b"not found")
            await writer.drain()
        except (TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            pass
        finally:
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    async def _stream(self, writer: asyncio.StreamWriter) -> None:
        queue: asyncio.Queue = asyncio.Queue(maxsize=1)
        self._clients.add(queue)
        try:
            writer.write(
                b"HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary="
                + BOUNDARY.encode()
                + b"\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n"
            )
            while True:
                item = await queue.get()
                if item is None:
                    return
                jpeg, t, seq, mono = item
                stamp = f"X-Capture-Time: {t:.6f}\r\n" if t is not None else ""
                head = (
                    f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                    f"{stamp}X-Frame-Seq: {seq}\r\nX-Capture-Monotonic: {mono:.6f}\r\n\r\n"
                )
                writer.write(head.encode() + jpeg + b"\r\n")
                async with asyncio.timeout(5):
                    await writer.drain()
                self.frames_sent += 1
        except (TimeoutError, ConnectionError):
            pass
        finally:
            self._clients.discard(queue)


def _headers(status: int, ctype: str, length: int, t: float | None = None, seq: int | None = None) -> bytes:
    reason = {200: "OK", 404: "Not Found"}[status]
    extra = (f"X-Capture-Time: {t:.6f}\r\n" if t is not None else "") + (
        f"X-Frame-Seq: {seq}\r\n" if seq is not None else ""
    )
    return (
        f"HTTP/1.1 {status} {reason}\r\nContent-Type: {ctype}\r\nContent-Length: {length}\r\n{extra}"
        "Connection: close\r\n\r\n"
    ).encode()
