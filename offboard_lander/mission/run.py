"""Run a mission's actions in order through the Vehicle interface (the same code for trial and fly)."""

from __future__ import annotations

from collections.abc import Callable

from ..actions.flight import GotoParams, goto, takeoff
from ..actions.land_on_ugv import LandingResult, LandOnUgvConfig, land_on_ugv
from ..clock import Clock
from ..vehicle.interface import Vehicle
from ..vision.frames import FrameSource
from ..vision.pipeline import VisionPipeline
from .schema import Goto, LandOnUgv, Mission, Takeoff


async def run_mission(
    mission: Mission,
    uav: Vehicle,
    ugv: Vehicle,
    camera: FrameSource,
    vision: VisionPipeline,
    clock: Clock,
    on_tick: Callable | None = None,
    on_action: Callable[[int, object], None] | None = None,
) -> LandingResult | None:
    result = None
    for i, act in enumerate(mission.actions):
        if on_action is not None:
            on_action(i, act)
        if isinstance(act, Takeoff):
            await takeoff(uav, clock, act.altitude_m, act.timeout_s)
        elif isinstance(act, Goto):
            target = (act.north_m, act.east_m, -act.altitude_m)
            await goto(uav, clock, target, act.timeout_s, GotoParams(speed_m_s=act.speed_m_s))
        elif isinstance(act, LandOnUgv):
            cfg = LandOnUgvConfig(mission.landing.params(), mission.ugv.deck_height_m, act.timeout_s)
            result = await land_on_ugv(uav, ugv, camera, vision, clock, cfg, on_tick)
    return result
