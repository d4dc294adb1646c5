"""`offboard-lander demo`: the simulator, and a mission (the shipped `land`) flown against it over MAVLink.

The very path of `fly` (MAVSDK, the camera stream, real time); the outcome comes from the
simulator's ground-truth report, never from what the lander believes about itself.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path

from .fly import FlyOptions, fly_mission, with_links
from .interrupts import Interrupts
from .mission.schema import Mission
from .sim_process import SimProcess, free_udp_port


async def run_demo(
    mission: Mission,
    report_path: Path | None,
    log_path: Path | None,
    world_path: Path | None,
    echo: Callable[[str], None],
    interrupts: Interrupts | None = None,
) -> dict:
    async with SimProcess(free_udp_port(), free_udp_port(), world=world_path) as sim:
        echo(f"simulator up: UAV {sim.uav_url}, UGV {sim.ugv_url}, camera {sim.camera_url}")
        flown = with_calibration(with_links(mission, sim.uav_url, sim.ugv_url, sim.camera_url), sim)
        result = await fly_mission(flown, FlyOptions(log_path=log_path, set_params=True), echo, interrupts)
        await sim.stop()
        report = sim.report or {}
    if report_path is not None and report:
        await asyncio.to_thread(report_path.write_text, json.dumps(report, indent=2) + "\n")
    return outcome(result.outcome, result.reason, report)


def with_calibration(mission: Mission, sim: SimProcess) -> Mission:
    """The simulator's camera calibration for a mission that names none (as a user calibrates theirs)."""
    cam = mission.uav.camera
    if cam.calibration is not None:
        return mission
    camera = cam.model_copy(update={"calibration": sim.calibration_path})
    uav = mission.uav.model_copy(update={"camera": camera})
    return mission.model_copy(update={"uav": uav})


def outcome(mission_outcome: str, reason: str, report: dict) -> dict:
    uav = report.get("uav", {})
    touchdowns = uav.get("touchdowns", [])
    last = touchdowns[-1] if touchdowns else {}
    liftoff = (uav.get("liftoffs_s") or [None])[0]
    return {
        "mission": f"{mission_outcome}{': ' + reason if reason else ''}",
        "landed on the UGV's deck": bool(last.get("on_ugv_deck")),
        "touchdown error (m)": last.get("marker_distance_m"),
        "touchdown relative speed (m/s)": last.get("rel_speed_m_s"),
        "flight time, liftoff to touchdown (s)": (
            round(last["time_s"] - liftoff, 2) if last and liftoff is not None else None
        ),
        "UGV distance driven (m)": report.get("ugv", {}).get("distance_driven_m"),
    }
