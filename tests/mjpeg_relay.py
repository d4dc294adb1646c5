"""A camera that only cv2.VideoCapture reads: the simulator's frames as a raw MJPEG byte stream.

    async with RawMjpegRelay(sim.camera_url) as relay:
        relay.url  # tcp://127.0.0.1:PORT: concatenated JPEGs, no headers, no capture times

Each client that connects gets its own upstream connection to the simulator's MJPEG-over-HTTP
stream (sim_autopilot/camera/stream.py), whose parts are forwarded as they arrive, stripped of
their headers. ``log`` keeps, per frame sent, the simulator's X-Capture-Monotonic (the host's
clock at capture) and the host's clock when the frame was written, for measuring latency.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from dataclasses import dataclass
from urllib.parse import urlparse

UPSTREAM_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class RelayedFrame:
    connection: int  # 1 for the first client that connected, 2 for the next, ...
    seq: int  # the simulator's X-Frame-Seq
    captured_monotonic_s: float  # the simulator's X-Capture-Monotonic
    sent_monotonic_s: float


class RawMjpegRelay:
    def __init__(self, upstream_url: str):
        parsed = urlparse(upstream_url)
        self._host, self._port = parsed.hostname, parsed.port
        self._path = parsed.path or "/"
        self.log: list[RelayedFrame] = []
        self.connections = 0
        self._server: asyncio.Server | None = None
        self.port = 0  # once entered
        self._tasks: set[asyncio.Task] = set()
        self._writers: set[asyncio.StreamWriter] = set()  # both ends of every connection

    @property
    def url(self) -> str:
        return f"tcp://127.0.0.1:{self.port}"

    async def __aenter__(self) -> RawMjpegRelay:
        self._server = await asyncio.start_server(self._handle, "127.0.0.1", 0)
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc) -> None:
        self._server.close()
        for w in list(self._writers):
            w.close()  # the handler's reads and writes fail: it returns
        async with asyncio.timeout(UPSTREAM_TIMEOUT_S):
            await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _handle(self, _reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._tasks.add(task)
        self.connections += 1
        connection = self.connections
        self._writers.add(writer)
        up_writer = None
        try:
            async with asyncio.timeout(UPSTREAM_TIMEOUT_S):
                up_reader, up_writer = await asyncio.open_connection(self._host, self._port)
                self._writers.add(up_writer)
                up_writer.write(f"GET {self._path} HTTP/1.1\r\nHost: {self._host}\r\n\r\n".encode())
                await up_reader.readuntil(b"\r\n\r\n")  # the response's head
            while True:
                async with asyncio.timeout(UPSTREAM_TIMEOUT_S):
                    jpeg, headers = await _next_part(up_reader)
                writer.write(jpeg)
                await writer.drain()
                self.log.append(
                    RelayedFrame(
                        connection,
                        int(headers["x-frame-seq"]),
                        float(headers["x-capture-monotonic"]),
                        time.monotonic(),
                    )
                )
        except (OSError, TimeoutError, asyncio.IncompleteReadError):
            pass  # the client or the simulator went away
        finally:
            self._tasks.discard(task)
            for w in (writer, up_writer):
                if w is not None:
                    self._writers.discard(w)
                    w.close()
                    with contextlib.suppress(Exception):
                        await w.wait_closed()


async def _next_part(reader: asyncio.StreamReader) -> tuple[bytes, dict[str, str]]:
    """One part of a multipart/x-mixed-replace stream: its payload and its headers (lower-case)."""
    while True:  # skip to the boundary line
        line = await reader.readline()
        if not line:
            raise asyncio.IncompleteReadError(b"", None)
        if line.startswith(b"--"):
            break
    raw = (await reader.readuntil(b"\r\n\r\n")).decode("latin-1")
    headers = {}
    for line in raw.split("\r\n"):
        if ":" in line:
            key, value = line.split(":", 1)
            headers[key.strip().lower()] = value.strip()
    return await reader.readexactly(int(headers["content-length"])), headers
