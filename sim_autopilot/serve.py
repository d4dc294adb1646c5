"""`offboard-lander sim`: run a world in real time until Ctrl-C, SIGTERM or --duration, then
write the ground-truth report."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Callable
from pathlib import Path

from .mavlink.server import Ports, SimServer
from .world import World
from .world_file import WorldConfig

log = logging.getLogger(__name__)


def connection_banner(ports: Ports, server: SimServer | None = None) -> list[str]:
    lines = [
        f"UAV  system 1 (PX4 quadrotor): sends to {ports.host}:{ports.uav}  -> MAVSDK: udpin://0.0.0.0:{ports.uav}",
        f"UGV  system 2 (PX4 rover):     sends to {ports.host}:{ports.ugv}  -> MAVSDK: udpin://0.0.0.0:{ports.ugv}",
    ]
    if ports.gcs:
        lines.append(f"GCS  both systems also to {ports.host}:{ports.gcs} (QGroundControl)")
    if server is not None and server.camera_stream is not None:
        lines.append(f"CAM  downward camera, MJPEG over HTTP: {server.camera_stream.url}")
    return lines


async def serve(
    config: WorldConfig,
    ports: Ports,
    duration_s: float | None = None,
    report_path: Path | None = None,
    record_setpoints: bool = False,
    on_ready: Callable[[SimServer], None] | None = None,
) -> dict:
    server = SimServer(World(config), ports, record_setpoints=record_setpoints)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    task = asyncio.create_task(server.run(duration_s, stop))
    await server.ready.wait()
    if on_ready:
        on_ready(server)
    try:
        await task
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
    report = server.report()
    if report_path is not None:
        server.write_report(report_path)
        log.info("ground-truth report written to %s", report_path)
    return report
