"""`offboard-lander sim`: run a world in real time until Ctrl-C, SIGTERM or --duration, then
write the ground-truth report."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .errors import SimError
from .external_uav import ExternalUav, GroundTruthLink, parse_external_url
from .geo import GeoPoint
from .mavlink.server import Ports, SimServer
from .world import World
from .world_file import Home, WorldConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ExternalUavSpec:
    """A real PX4 as the UAV: its GCS link (``udpout:HOST:PORT``) and, if known, its system id."""

    url: str
    sysid: int | None = None
    connect_timeout_s: float = 15.0


def connection_banner(ports: Ports, server: SimServer | None = None) -> list[str]:
    ext = server.world.external_uav if server is not None else None
    ugv_sysid = int(server.world.ugv.params["MAV_SYS_ID"]) if server is not None else 2
    if ext is None:
        uav_sysid = int(server.world.uav.params["MAV_SYS_ID"]) if server is not None else 1
        uav = (
            f"UAV  system {uav_sysid} (PX4 quadrotor): sends to {ports.host}:{ports.uav}  -> MAVSDK: "
            f"udpin://0.0.0.0:{ports.uav}"
        )
    else:
        host, port = ext.link.peer
        uav = f"UAV  system {ext.link.sysid} (external PX4): its ground truth read from udpout:{host}:{port}"
    lines = [
        uav,
        f"UGV  system {ugv_sysid} (PX4 rover):     sends to {ports.host}:{ports.ugv}  -> MAVSDK: "
        f"udpin://0.0.0.0:{ports.ugv}",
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
    external: ExternalUavSpec | None = None,
) -> dict:
    async with contextlib.AsyncExitStack() as stack:
        external_uav = None
        if external is not None:
            link = GroundTruthLink(*parse_external_url(external.url), external.sysid)
            await link.open()
            stack.push_async_callback(link.close)
            first = await link.first_sample(external.connect_timeout_s)
            ugv_sysid = config.ugv.params.get("MAV_SYS_ID", 2)
            if link.sysid == ugv_sysid:
                raise SimError(
                    f"the external PX4 has system id {link.sysid}, the simulated UGV's: run PX4 SITL as "
                    "instance 2 or higher (system id 3 and up), or give the UGV another id in the world file "
                    "(ugv.params.MAV_SYS_ID)"
                )
            home = Home(lat_deg=first.lat_deg, lon_deg=first.lon_deg, alt_amsl_m=first.alt_m)
            config = config.model_copy(update={"home": home})  # the UAV stands on the pad at PX4's home
            external_uav = ExternalUav(link, GeoPoint(home.lat_deg, home.lon_deg, home.alt_amsl_m))
            log.info("external UAV: PX4 system %s, home %s", link.sysid, home)
        world = World(config, external_uav)
        return await _serve(world, ports, duration_s, report_path, record_setpoints, on_ready)


async def _serve(world, ports, duration_s, report_path, record_setpoints, on_ready) -> dict:
    server = SimServer(world, ports, record_setpoints=record_setpoints)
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
