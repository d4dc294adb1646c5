"""`offboard-lander fly`: a mission against real vehicles (PX4, or `offboard-lander sim`) over MAVSDK.

Everything that can be checked is checked before anything connects (the mission file, the URLs,
the camera specification, the log's folder); PX4's parameters are checked (preflight.py) and the
camera is opened before anything arms. The run
is the MissionManager's, with the online command channel beside it and a flight log of every tick.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from .clock import LoopClock
from .errors import LinkError, VisionError
from .flightlog import FlightLog
from .interrupts import Interrupts
from .landing.core import LandingInputs, LandingOutput
from .mission.commands import CommandServer
from .mission.manager import MissionManager, MissionResult, Vision
from .mission.schema import Mission
from .mission.vision import vision_pipeline
from .preflight_check import check_params
from .sched import is_realtime
from .vehicle.discovery import check_url
from .vehicle.mavsdk_vehicle import connect_vehicles
from .vision.frames import FrameSource
from .vision.open_source import open_frame_source
from .vision.pipeline import frame_size_mismatch

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 30.0
STATUS_PERIOD_S = 1.0
CAMERA_CHECK_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class FlyOptions:
    log_path: Path | None = None
    command_port: int | None = None  # None: no command channel
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    realtime_priority: bool = True  # MAVSDK's threads under SCHED_FIFO where permitted (``sched``)
    set_params: bool = False  # the preflight sets the PX4 parameters it recommends (preflight.py)


def with_links(
    mission: Mission, connection: str | None, ugv: str | None, camera: str | None,
    system_id: int | None = None, deck_height_m: float | None = None,
) -> Mission:  # fmt: skip
    """The mission with the command line's URLs (each checked: LinkError), the UAV's system id and
    the deck height in place of its own."""
    uav_update: dict = {}
    if connection:
        uav_update["connection"] = connection
    if camera:
        uav_update["camera"] = mission.uav.camera.model_copy(update={"url": camera})
    if system_id is not None:
        uav_update["system_id"] = system_id
    m = mission.model_copy(update={"uav": mission.uav.model_copy(update=uav_update)})
    ugv_update: dict = {}
    if ugv:
        ugv_update["connection"] = ugv
    if deck_height_m is not None:
        ugv_update["deck_height_m"] = deck_height_m
    m = m.model_copy(update={"ugv": m.ugv.model_copy(update=ugv_update)})
    try:
        m = Mission.model_validate(m.model_dump())  # the overrides checked as the file's values are
    except ValidationError as err:
        raise LinkError(
            f"the command line's overrides: {err.errors()[0]['loc']}: {err.errors()[0]['msg']}"
        ) from None
    check_url(m.uav.connection)
    if needs_ugv(m):
        check_url(m.ugv.connection)
        if m.uav.system_id == m.ugv.system_id:
            raise LinkError(f"the UAV and the UGV both have system id {m.uav.system_id}: they must differ")
    return m


def needs_ugv(m: Mission) -> bool:
    return bool(m.ugv.actions) or any(a.action == "land_on_ugv" for a in m.uav.actions)


def needs_camera(m: Mission) -> bool:
    return any(a.action == "land_on_ugv" for a in m.uav.actions)


def camera_source(m: Mission) -> FrameSource:
    """The camera the mission names (FrameSourceError for a specification that cannot be one)."""
    return open_frame_source(m.uav.camera.url, latency_s=m.uav.camera.latency_s)


async def check_uav_params(
    mission: Mission, set_params: bool, echo: Callable[[str], None], timeout_s: float = CONNECT_TIMEOUT_S
) -> None:
    """`offboard-lander preflight`: connect to the UAV alone and check its parameters."""
    robots = {"uav": (mission.uav.connection, mission.uav.system_id)}
    async with connect_vehicles(robots, LoopClock(), timeout_s, realtime_priority=False) as vehicles:
        await check_params(vehicles["uav"], mission, set_params, echo)


class LiveStatus:
    """One line a second while landing: phase, height, error, the estimate; and every transition and
    note (such as the UGV's telemetry going stale) as it happens."""

    def __init__(self, echo: Callable[[str], None]):
        self.echo = echo
        self._next = -1.0

    def __call__(self, out: LandingOutput, inputs: LandingInputs) -> None:
        if out.transition is not None:
            self.echo(
                f"[{out.t_s:8.2f}] {out.transition.old} -> {out.transition.new}: {out.transition.reason}"
            )
        if out.note is not None:
            self.echo(f"[{out.t_s:8.2f}] {out.phase}: {out.note}")
        if out.t_s < self._next:
            return
        self._next = out.t_s + STATUS_PERIOD_S
        h = f"{out.height_m:5.2f} m" if out.height_m is not None else "  ?  "
        err = f"{math.hypot(*out.error_ne_m):5.2f} m" if out.error_ne_m else "  ?  "
        est = out.estimate
        e = f"UGV ({est.vel_ne_m_s[0]:+.2f}, {est.vel_ne_m_s[1]:+.2f}) m/s" if est else "UGV ?"
        tag = "tag" if out.tag_fresh else "no tag"
        self.echo(f"[{out.t_s:8.2f}] {out.phase:<10} height {h}  error {err}  {e}  {tag}")


async def fly_mission(
    mission: Mission,
    opts: FlyOptions,
    echo: Callable[[str], None] = log.info,
    interrupts: Interrupts | None = None,
) -> MissionResult:
    """The mission against its vehicles. ``interrupts`` (Ctrl-C, SIGTERM) go to the manager once it
    runs, so that they end the run through its emergency behaviour rather than cancel it."""
    clock = LoopClock()  # on run_realtime's loop (the CLI's): its timers keep the 100 Hz deadlines
    robots = {"uav": (mission.uav.connection, mission.uav.system_id)}
    if needs_ugv(mission):
        robots["ugv"] = (mission.ugv.connection, mission.ugv.system_id)
    camera = camera_source(mission) if needs_camera(mission) else None
    vision = vision_pipeline(mission) if camera is not None else None
    status = LiveStatus(echo)
    async with contextlib.AsyncExitStack() as stack:
        flight_log = stack.enter_context(FlightLog(opts.log_path)) if opts.log_path else None

        def on_tick(out: LandingOutput, inputs: LandingInputs) -> None:
            status(out, inputs)
            if flight_log is not None:
                flight_log.write(out, inputs, mode=vehicles["uav"].state().flight_mode)

        echo(f"connecting: {', '.join(f'{n} {u} (system {i})' for n, (u, i) in robots.items())}")
        vehicles = await stack.enter_async_context(
            connect_vehicles(robots, clock, opts.connect_timeout_s, opts.realtime_priority)
        )
        echo(f"connected; the control loop runs at {'real-time' if is_realtime() else 'normal'} priority")
        if camera is not None:  # it must deliver before anything arms; land_on_ugv opens it again;
            # before the parameters, which --set-params would change for a flight then refused
            async with camera:
                frame = await camera.read(CAMERA_CHECK_TIMEOUT_S)
            stack.callback(vision.close)
            wrong = frame_size_mismatch(frame.image, vision.detector.cal)
            if wrong:
                raise VisionError(f"camera {camera.name}: {wrong}; nothing armed")
            echo(f"camera: {camera.name}, {frame.image.shape[1]}x{frame.image.shape[0]}")
        await check_params(vehicles["uav"], mission, opts.set_params, echo)  # PreflightError: no arming
        manager = MissionManager(
            mission,
            vehicles,
            clock,
            Vision(camera, vision) if camera is not None else None,
            on_tick,
            lambda robot, act: echo(f"{robot}: {act.action}"),
            flight_log.write_state if flight_log is not None else None,
        )
        if opts.command_port is not None:
            server = await stack.enter_async_context(CommandServer(manager, opts.command_port))
            echo(f"commands on 127.0.0.1:{server.port}")
        if interrupts is not None:
            interrupts.route(manager.interrupt)
        return await manager.run()
