"""A trial: a mission flown in lockstep against the simulator on a virtual clock, as fast as the CPU allows.

The flight is the app's own code (the mission manager and its actions), through the in-process
vehicle (vehicle/inprocess.py) and camera (vision/inprocess_source.py), with the real detector on
rendered frames. No MAVLink and no wall clock: an asyncio loop whose clock jumps whenever every task
waits, the world stepped on that clock. The report is the simulator's ground truth plus the lander's
phase timeline; a trial is one pure function of its inputs (what `trial`, `tune` and the benchmarks run).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import aiotools

from sim_autopilot.outcome import not_landed_because
from sim_autopilot.world import World
from sim_autopilot.world_file import WorldConfig, parse_world

from .bench.cache import code_version
from .clock import LoopClock
from .errors import LanderError
from .flightlog import FlightLog
from .landing.core import Phase
from .mission.emergency import CLEAR_WAIT_MAX_S
from .mission.manager import EMERGENCY_LAND_TIMEOUT_S, MissionManager, Outcome, Vision
from .mission.schema import Mission
from .mission.vision import vision_pipeline
from .tuning.metrics import overshoot_m, settling_time_s
from .vehicle.inprocess import InProcessVehicle
from .vision.calibration import CameraCalibration
from .vision.inprocess_source import InProcessCamera
from .vision.pipeline import VisionPipeline

WORLD_STEP_S = 0.01


# the emergency behaviour's own waits: the landing's (EMERGENCY_LAND_TIMEOUT_S, twice: the descent,
# then the disarm), the move aside (CLEAR_WAIT_MAX_S, asked twice), and 30 s for the climb off the
# deck, the pause before the Land and the commands' answers. A run longer than the mission's
# timeouts and these is hung
EMERGENCY_MAX_S = 2 * EMERGENCY_LAND_TIMEOUT_S + 2 * CLEAR_WAIT_MAX_S + 30.0
# the world runs on this long once the app has ended, nothing sent to the vehicles any more: PX4's
# offboard-loss failsafe (COM_OF_LOSS_T, 1 s) acts on a vehicle it left in OFFBOARD, and the truth
# (the outcome) sees what that last setpoint and the failsafe did
APP_GONE_S = 3.0
TRACKED = (Phase.ESTIMATE, Phase.FOLLOW, Phase.DESCEND)


TRUTH_COLUMNS = (
    "true_uav_n_m", "true_uav_e_m", "true_uav_d_m",
    "true_marker_n_m", "true_marker_e_m", "true_marker_d_m", "true_ugv_vn_m_s", "true_ugv_ve_m_s",
)  # fmt: skip


def truth_columns(world: World) -> dict[str, float]:
    """The simulator's ground truth for a flight log row, in the UAV's local NED frame."""
    origin = world.uav.origin_ned_m
    uav = world.uav_body.truth.pos_ned_m - origin
    marker = [m - o for m, o in zip(world.marker_ned_m(), origin, strict=True)]
    vn, ve, _ = world.ugv_body.vel_ned_m_s
    return dict(zip(TRUTH_COLUMNS, (*uav, *marker, vn, ve), strict=True))


@dataclass
class Lockstep:
    """The in-process vehicles, camera and vision of a world, the world stepping beside them."""

    world: World
    clock: LoopClock
    vehicles: dict[str, InProcessVehicle]
    camera: InProcessCamera
    vision: VisionPipeline


def simulated_camera_calibration(world: World) -> CameraCalibration:
    """The world's camera as a careful calibration measures it (sim_autopilot/camera/lens.py), in
    the lander's type: what a trial gives a mission that names no calibration file."""
    c = world.camera.lander_calibration
    return CameraCalibration(c.width_px, c.height_px, c.camera_matrix, c.distortion)


@contextlib.asynccontextmanager
async def lockstep(world: World, mission: Mission) -> AsyncIterator[Lockstep]:
    """Run inside a virtual-time loop (aiotools.VirtualClock): the world advances whenever all wait.

    The vision pipeline is the mission's (its camera and marker), as ``fly`` builds it; a mission
    that names no calibration file gets the simulated camera's (sim_autopilot/camera/lens.py: the
    true lens as a careful calibration measures it), as a user calibrates their camera. What the
    real-time path costs (the world's lockstep section: JPEG, decode and detection time, telemetry
    latency) is spent on the virtual clock."""
    clock = LoopClock()
    anchor = clock.now() - world.time_s  # the loop's time at the world's time 0
    costs = world.config.lockstep

    def detect_time_s(searched_px: int) -> float:
        return costs.detect_fixed_s + costs.detect_s_per_mpx * searched_px / 1e6

    def world_now_s() -> float:
        return clock.now() - anchor

    ls = Lockstep(
        world,
        clock,
        {r: InProcessVehicle(world, r, costs.telemetry_latency_s, world_now_s) for r in ("uav", "ugv")},
        InProcessCamera(world, mission.uav.camera.latency_s, world_now_s),
        vision_pipeline(mission, False, simulated_camera_calibration(world), detect_time_s),
    )

    async def world_task() -> None:
        while True:
            await clock.sleep_until(anchor + world.time_s + WORLD_STEP_S)
            world.run_for(WORLD_STEP_S)
            for v in ls.vehicles.values():
                v.mavsdk_tick(world.time_s)
            ls.camera.capture_if_due()

    stepper = asyncio.create_task(world_task())
    try:
        yield ls
    finally:
        stepper.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await stepper
        ls.vision.close()


async def _trial(ls: Lockstep, mission: Mission, timeline: list, log: FlightLog | None) -> dict:
    world, clock = ls.world, ls.clock
    outcome: dict = {"error": None}

    trace: tuple[list, list] = ([], [])  # the true horizontal error from the first sighting to touchdown

    def on_tick(out, inputs) -> None:
        if log is not None:
            log.write(out, inputs, truth_columns(world), ls.vehicles["uav"].state().flight_mode)
        if out.phase in TRACKED:
            mn, me, _ = world.marker_ned_m()
            un, ue, _ = world.uav_body.truth.pos_ned_m
            trace[0].append(out.t_s)
            trace[1].append((mn - un, me - ue))
        if out.transition is None:
            return
        entry = {"t_s": round(out.t_s, 3), "phase": str(out.transition.new), "reason": out.transition.reason}
        if out.transition.new == "follow" and out.estimate is not None:  # the estimate against the truth
            true_n, true_e, _ = world.ugv_body.vel_ned_m_s
            est_n, est_e = out.estimate.vel_ne_m_s
            entry["estimate_error_m_s"] = round(math.hypot(est_n - true_n, est_e - true_e), 4)
        timeline.append(entry)

    def on_action(robot: str, act) -> None:
        if act.action == "land_on_ugv":
            outcome["land_command_s"] = world.time_s

    async def mission_task() -> None:
        def on_state(doing: str, uav, ugv, sp) -> None:
            log.write_state(doing, uav, ugv, sp, truth_columns(world))

        manager = MissionManager(
            mission,
            ls.vehicles,
            clock,
            Vision(ls.camera, ls.vision),
            on_tick,
            on_action,
            on_state if log is not None else None,
        )
        result = await manager.run()
        outcome["emergency"] = result.emergency  # what it sent, and the answers
        if result.outcome is not Outcome.COMPLETED:
            raise LanderError(f"{result.outcome}: {result.reason}")
        if result.landing is not None:
            landing = result.landing
            outcome.update(
                final_phase=str(landing.final_phase), frames=landing.frames, observations=landing.observations
            )

    bound = asyncio.timeout(mission.timeouts_s + EMERGENCY_MAX_S)
    try:
        async with bound:
            await mission_task()
    except (LanderError, TimeoutError) as err:
        outcome["error"] = str(err) or "the trial ran out of simulated time"
        outcome["hung"] = bound.expired()  # the app did not end within its own timeouts
    outcome["ended_s"] = round(world.time_s, 3)  # the app's end (the world runs on APP_GONE_S)
    outcome["rendered_frames"] = ls.camera.rendered
    outcome["settling_time_s"] = settling_time_s(*trace)
    outcome["overshoot_m"] = overshoot_m(trace[1])
    return outcome


def run_trial(config: WorldConfig, mission: Mission, log_path: Path | None = None) -> dict:
    """One mission, start to end, in lockstep; the ground-truth report with the lander's timeline.

    ``log_path``: also write the flight log (offboard_lander.flightlog) with the truth columns."""
    world = World(config)
    timeline: list = []
    wall0 = time.perf_counter()

    async def main() -> dict:
        with aiotools.VirtualClock().patch_loop():
            async with contextlib.AsyncExitStack() as stack:
                log = stack.enter_context(FlightLog(log_path, TRUTH_COLUMNS)) if log_path else None
                ls = await stack.enter_async_context(lockstep(world, mission))
                return await _trial(ls, mission, timeline, log)

    outcome = asyncio.run(main())
    world.run_for(APP_GONE_S)  # the app and its MAVSDK gone: what PX4 does with the vehicles then
    wall = time.perf_counter() - wall0
    report = world.recorder.report()
    report["lander"] = {
        "mission": mission.name,
        "preset": mission.landing.preset,
        "timeline": timeline,
        **outcome,
    }
    report["lockstep"] = {
        "wall_s": round(wall, 3),
        "speed_x": round(world.time_s / wall, 1) if wall else None,
    }
    if outcome.get("hung") and report["uav"]["outcome"] != "unsafe":  # unsafe says more
        report["uav"]["outcome"] = "hung"
    report["metrics"] = trial_metrics(report, world)
    return report


def trial_metrics(report: dict, world: World) -> dict:
    """What the benchmark tabulates, from the ground truth (never from what the lander believes)."""
    lander = report["lander"]
    land_cmd = lander.get("land_command_s")
    deck = [td for td in report["uav"]["touchdowns"] if land_cmd is not None and td["time_s"] >= land_cmd]
    first = deck[0] if deck else None
    not_landed = not_landed_because(first)  # footprint on the deck, gently, level, still there 2 s on
    if lander.get("error") is not None:
        not_landed.append("the lander failed")
    success = not not_landed
    phases: dict[str, float] = {}
    for e in lander["timeline"]:
        phases.setdefault(e["phase"], e["t_s"])  # the first time each phase was entered
    estimate_s = (
        phases["follow"] - phases["estimate"] if {"follow", "estimate"} <= phases.keys() else math.nan
    )
    follow = next((e for e in lander["timeline"] if "estimate_error_m_s" in e), None)
    return {
        "success": success,
        "outcome": report["uav"]["outcome"],  # how the whole run ended (sim_autopilot/outcome.py) ...
        "unsafe_because": report["uav"].get("unsafe_because", []),  # ... and why, if unsafe
        "not_landed_because": not_landed,
        "touchdown_error_m": first["marker_distance_m"] if first else math.nan,
        "touchdown_rel_speed_m_s": first["rel_speed_m_s"] if first else math.nan,
        "land_to_touchdown_s": (first["time_s"] - land_cmd) if first else math.nan,
        "estimate_converge_s": estimate_s,
        "estimate_error_m_s": follow["estimate_error_m_s"] if follow else math.nan,
        "settling_time_s": lander.get("settling_time_s", math.nan),
        "overshoot_m": lander.get("overshoot_m", math.nan),
    }


def scenario_trial(world_data: dict, mission: Mission, seed: int) -> dict:
    """One landing as a pure function of (world, mission, seed): its metrics (for tuning sweeps)."""
    report = run_trial(parse_world({**world_data, "seed": seed}), mission)
    lander_error = report["lander"]["error"]
    return {**report["metrics"], "error": lander_error, "seed": seed, "code_version": code_version()}
