"""`offboard-lander demo`: the simulator and a short flight against it, in one command.

The outcome comes from the simulator's ground-truth report, beside what the flight measured
from the vehicle's own telemetry.
"""

from __future__ import annotations

import asyncio
import json
import logging
from pathlib import Path

from .scenarios.demo_flight import demo_flight
from .sim_process import SimProcess

log = logging.getLogger(__name__)


async def run_demo(uav_port: int, ugv_port: int, report_path: Path | None = None) -> dict:
    async with SimProcess(uav_port, ugv_port) as sim:
        flight = await demo_flight(sim.uav_url, sim.ugv_url)
        await sim.stop()
        report = sim.report or {}
        if report_path is not None and report:
            await asyncio.to_thread(report_path.write_text, json.dumps(report, indent=2) + "\n")
    uav = report.get("uav", {})
    touchdowns = uav.get("touchdowns", [])
    return {
        "flight (vehicle telemetry)": flight.as_dict(),
        "simulator ground truth": {
            "max_height_m": uav.get("trajectory", {}).get("max_height_m"),
            "touchdowns": len(touchdowns),
            "last_touchdown": touchdowns[-1] if touchdowns else None,
            "final_armed": uav.get("final_armed"),
            "ugv_distance_driven_m": report.get("ugv", {}).get("distance_driven_m"),
        },
    }
