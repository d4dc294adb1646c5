"""Lockstep spends what the real-time path costs (the world file's lockstep section): frames through
JPEG at the camera's quality and decoded, the detection's time from the pixels it searched, and
telemetry that reaches the lander late and stamped on arrival; all free in the ideal world; a trial
still a pure function of its seed."""

from __future__ import annotations

import asyncio
from pathlib import Path

import aiotools
import numpy as np
import pytest
from vision_helpers import pose_uav

from offboard_lander.mission.schema import load_mission
from offboard_lander.mission.vision import vision_pipeline
from offboard_lander.trial import WORLD_STEP_S, run_trial, simulated_camera_calibration
from offboard_lander.vehicle.inprocess import InProcessVehicle
from offboard_lander.vision.frames import Frame, TimeBase
from offboard_lander.vision.inprocess_source import InProcessCamera
from offboard_lander.vision.mjpeg_source import decode_jpeg
from sim_autopilot.camera.stream import encode_jpeg
from sim_autopilot.world import World
from sim_autopilot.world_file import IDEALISED, merged, parse_world

MISSION = Path(__file__).parents[1] / "missions" / "land.yaml"


async def _first_frame(w: World) -> tuple[Frame, float]:
    """The in-process camera's first frame, and the world time its read returned at."""
    camera = InProcessCamera(w, 0.03)
    with aiotools.VirtualClock().patch_loop():
        loop = asyncio.get_running_loop()
        anchor = loop.time() - w.time_s

        async def step() -> None:
            while True:
                await asyncio.sleep(WORLD_STEP_S)
                w.run_for(WORLD_STEP_S)
                camera.capture_if_due()

        stepper = asyncio.create_task(step())
        await camera.open()
        frame = await camera.read(1.0)
        returned_s = loop.time() - anchor
        stepper.cancel()
    return frame, returned_s


def _world(quality: int, jpeg: bool, decode_s: float = 0.0) -> World:
    w = World(
        parse_world(
            {
                "ugv": {"motion": None},
                "camera": {"jpeg_quality": quality},
                "lockstep": {"jpeg": jpeg, "decode_s": decode_s},
            }
        )
    )
    pose_uav(w, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0)
    return w


async def test_lockstep_frames_are_the_streams_jpeg_at_the_worlds_quality():
    """The same world and seed, the frame rendered identically: with JPEG on, the lander gets that
    render as the real-time simulator's stream encodes it at the world's quality and the MJPEG
    source decodes it; else the render itself."""
    raw, _ = await _first_frame(_world(20, jpeg=False))
    jpeg, _ = await _first_frame(_world(20, jpeg=True))
    assert np.array_equal(jpeg.image, decode_jpeg(encode_jpeg(raw.image, 20)))
    assert np.mean(np.abs(jpeg.image.astype(int) - raw.image.astype(int))) > 1.0  # quality 20 shows


async def test_the_decode_is_spent_after_arrival_and_never_moves_the_stamp():
    """A frame is stamped on arrival less the configured 30 ms; the decode comes after."""
    free, free_s = await _first_frame(_world(85, jpeg=True))
    slow, slow_s = await _first_frame(_world(85, jpeg=True, decode_s=0.02))
    assert free_s - free.capture_time_s == pytest.approx(0.03, abs=1e-6)
    assert slow_s - slow.capture_time_s == pytest.approx(0.05, abs=1e-6)
    assert slow.time_base is TimeBase.HOST and slow.capture_time_s == pytest.approx(free.capture_time_s)


async def test_a_detection_takes_the_modelled_time_of_the_pixels_it_searched():
    """Without a track or a prediction the whole frame is searched, with two threshold windows: its
    640 x 480 pixels twice are what the cost model is given, and the result comes that much later on
    the loop's clock. The next frame, its tag tracked, costs a small region's pixels."""
    w = _world(85, jpeg=False)
    first, _ = await _first_frame(w)
    asked: list[int] = []

    def cost_s(searched_px: int) -> float:
        asked.append(searched_px)
        return 0.25

    pipeline = vision_pipeline(load_mission(MISSION), False, simulated_camera_calibration(w), cost_s)
    with aiotools.VirtualClock().patch_loop():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await pipeline.process(first)
        took_s = loop.time() - t0
        w.run_for(0.04)
        await pipeline.process(Frame(first.seq + 1, w.time_s, w.camera.capture().image, TimeBase.HOST))
    assert asked[0] == 2 * 640 * 480 and took_s == pytest.approx(0.25)
    assert pipeline.detector.tracking and 0 < asked[1] < asked[0] / 4


def test_telemetry_reaches_the_lander_late_and_is_stamped_on_arrival():
    """A report made at a world tick is the lander's only ``latency_s`` later, and carries its
    arrival time; without a latency, at once with its own time."""
    w = World(parse_world({"ugv": {"motion": None}}))
    now = [0.0]
    late = InProcessVehicle(w, "uav", 0.004, lambda: now[0])
    at_once = InProcessVehicle(w, "uav")
    for _ in range(3):
        w.run_for(WORLD_STEP_S)
        late.mavsdk_tick(w.time_s)
    tick_s = w.time_s
    now[0] = tick_s + 0.0039
    assert late.state().t_s == pytest.approx(tick_s - WORLD_STEP_S + 0.004)  # the tick before's
    now[0] = tick_s + 0.004
    assert late.state().t_s == pytest.approx(tick_s + 0.004)
    assert at_once.state().t_s == pytest.approx(tick_s)
    assert late.state() is late.state()  # nothing new arrived: the same state
    assert late.local_time(1.0) == pytest.approx(1.004)  # a vehicle time, where the lander sees it
    with pytest.raises(ValueError, match="clock"):
        InProcessVehicle(w, "uav", 0.004)


def test_the_ideal_world_spends_nothing():
    costs = parse_world(merged({}, IDEALISED)).lockstep
    assert not costs.jpeg and costs.decode_s == costs.detect_fixed_s == costs.detect_s_per_mpx == 0.0
    assert costs.telemetry_latency_s == 0.0
    real = parse_world({}).lockstep
    assert real.jpeg and real.detect_s_per_mpx > 0 and real.telemetry_latency_s > 0


def test_a_trial_with_every_cost_is_still_a_pure_function_of_its_seed():
    """The costs come from models, never from this machine's clock: the same seed, the same flight.
    And they are spent: with a detection that takes 100 ms, the pipeline keeps up with about a third
    of the camera's 30 frames a second (the newest are read, never a backlog)."""
    drive = {"segments": [{"type": "constant", "speed_m_s": 1.0, "duration_s": 3600}]}
    world = {"seed": 7, "ugv": {"motion": drive}}
    mission = load_mission(MISSION)
    a, b = (run_trial(parse_world(world), mission) for _ in range(2))
    assert a["metrics"] == b["metrics"] and a["uav"]["touchdowns"] == b["uav"]["touchdowns"]
    assert a["lander"]["timeline"] == b["lander"]["timeline"] and a["metrics"]["success"]
    slow = run_trial(parse_world({**world, "lockstep": {"detect_fixed_s": 0.1}}), mission)["lander"]
    kept, slow_kept = (r["frames"] / r["rendered_frames"] for r in (a["lander"], slow))
    assert kept > 0.9 and slow_kept < 0.5, (kept, slow_kept)
