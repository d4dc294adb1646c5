"""An MJPEG-over-HTTP camera (multipart/x-mixed-replace), read with asyncio streams.

Parts with an ``X-Capture-Time`` header (the simulator's) are stamped with it in the vehicle's
time base; parts without it get the host's reception time minus ``latency_s``. Every ``open`` is
a new connection (frames without ``X-Frame-Seq`` are counted from 1 again); ``close`` is idempotent.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from urllib.parse import urlparse

import cv2
import numpy as np

from ..errors import FrameDecodeError, FrameSourceError, FrameStall
from .frames import Frame, FrameSource, TimeBase

MAX_HEADER_BYTES = 16_384
MAX_FRAME_BYTES = 20_000_000


class MjpegHttpSource(FrameSource):
    def __init__(self, url: str, latency_s: float = 0.0, connect_timeout_s: float = 5.0):
        parsed = urlparse(url)
        if parsed.scheme not in ("http", "https") or not parsed.hostname:
            raise FrameSourceError(f"camera URL {url!r}: expected http://HOST:PORT/PATH")
        self.url = url
        self.name = url
        self._host = parsed.hostname
        self._port = parsed.port or (443 if parsed.scheme == "https" else 80)
        self._tls = parsed.scheme == "https"
        self._path = (parsed.path or "/") + (f"?{parsed.query}" if parsed.query else "")
        self.latency_s = latency_s
        self.connect_timeout_s = connect_timeout_s
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._boundary = b""
        self._seq = 0

    async def open(self) -> None:
        if self._writer is not None:
            raise FrameSourceError(f"{self.url}: already open (close it first)")
        self._boundary, self._seq = b"", 0
        try:
            async with asyncio.timeout(self.connect_timeout_s):
                self._reader, self._writer = await asyncio.open_connection(
                    self._host, self._port, ssl=self._tls or None
                )
                accept = "Accept: multipart/x-mixed-replace"
                self._writer.write(
                    f"GET {self._path} HTTP/1.1\r\nHost: {self._host}\r\n{accept}\r\n\r\n".encode()
                )
                await self._writer.drain()
                head = await self._reader.readuntil(b"\r\n\r\n")
        except TimeoutError:
            await self.close()
            raise FrameSourceError(f"{self.url}: no answer within {self.connect_timeout_s:.0f} s") from None
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError) as err:
            await self.close()
            raise FrameSourceError(f"{self.url}: cannot open the stream ({err})") from None
        status, headers = _parse_head(head)
        if status != 200:
            await self.close()
            raise FrameSourceError(f"{self.url}: HTTP status {status}")
        ctype = headers.get("content-type", "")
        if "multipart" not in ctype or "boundary=" not in ctype:
            await self.close()
            raise FrameSourceError(f"{self.url}: not an MJPEG stream (Content-Type {ctype!r})")
        self._boundary = ("--" + ctype.split("boundary=", 1)[1].split(";")[0].strip().strip('"')).encode()

    async def read(self, timeout_s: float = 1.0) -> Frame:
        if self._reader is None:
            raise FrameSourceError(f"{self.url}: not open (open it before reading)")
        try:
            async with asyncio.timeout(timeout_s):
                jpeg, headers = await self._next_part()
        except TimeoutError:
            raise FrameStall(f"{self.url}: stalled, no frame for {timeout_s:.1f} s") from None
        except asyncio.IncompleteReadError:
            raise FrameSourceError(f"{self.url}: the stream ended") from None
        except (asyncio.LimitOverrunError, ValueError) as err:
            raise FrameSourceError(f"{self.url}: malformed stream ({err})") from None
        received = time.monotonic()
        image = await asyncio.to_thread(decode_jpeg, jpeg)
        if image is None:
            raise FrameDecodeError(f"{self.url}: a frame of {len(jpeg)} bytes is not a decodable image")
        self._seq = int(headers.get("x-frame-seq", self._seq + 1))
        if "x-capture-time" in headers:
            mono = float(headers["x-capture-monotonic"]) if "x-capture-monotonic" in headers else None
            return Frame(self._seq, float(headers["x-capture-time"]), image, TimeBase.VEHICLE, mono)
        return Frame(self._seq, received - self.latency_s, image, TimeBase.HOST)

    async def _next_part(self) -> tuple[bytes, dict[str, str]]:
        reader = self._reader
        while True:  # skip to the next boundary line
            line = await reader.readline()
            if not line:
                raise asyncio.IncompleteReadError(b"", None)
            if line.strip() == self._boundary:
                break
        raw = await reader.readuntil(b"\r\n\r\n")
        if len(raw) > MAX_HEADER_BYTES:
            raise ValueError("part headers too long")
        _, headers = _parse_head(b"HTTP/1.1 200 OK\r\n" + raw)
        length = int(headers.get("content-length", "-1"))
        if not 0 < length <= MAX_FRAME_BYTES:
            raise ValueError(f"bad Content-Length {headers.get('content-length')!r}")
        return await reader.readexactly(length), headers

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(Exception):
                await self._writer.wait_closed()
        self._reader = self._writer = None


def _parse_head(head: bytes) -> tuple[int, dict[str, str]]:
    lines = head.decode("latin-1").split("\r\n")
    try:
        status = int(lines[0].split(" ", 2)[1])
    except (IndexError, ValueError):
        raise FrameSourceError(f"not an HTTP response: {lines[0][:60]!r}") from None
    headers = {}
    for line in lines[1:]:
        if ":" in line:
            k, v = line.split(":", 1)
            headers[k.strip().lower()] = v.strip()
    return status, headers


def decode_jpeg(jpeg: bytes) -> np.ndarray | None:
    """A stream's frame as the lander detects on it: greyscale (None: not a decodable image)."""
    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
