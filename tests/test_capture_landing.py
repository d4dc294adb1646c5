"""Landing through cv2.VideoCapture: the simulator's camera as a raw MJPEG byte stream over TCP.

The frames carry no capture time (tests/mjpeg_relay.py strips the simulator's headers), so
CaptureSource stamps them with the host's clock at reception minus the mission's camera
``latency_s``; the mission here configures the latency the stream really has.
"""

from __future__ import annotations

import asyncio
import statistics
import sys
from pathlib import Path

import pytest
from mjpeg_relay import RawMjpegRelay

from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vision.capture_source import CaptureSource
from sim_autopilot.world_file import load_world

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).parents[1]
WORLD = ROOT / "sim_autopilot" / "worlds" / "ugv_0_4.yaml"
MISSION = ROOT / "missions" / "land.yaml"
READ_S = 3.0  # read each open this long
STEADY_FRAMES = 30  # the last second of it
FIRST_FRAMES = 5
# One frame's latency spreads more than a median's: the simulator's frames leave on its 100 Hz grid
# (30 or 40 ms apart) and FFmpeg hands a frame on once the next begins. Over 1800 live frames it was
# 4 ms below to 17 ms above stream_latency_s; the frames FFmpeg buffered while probing the stream
# during open were up to 4.2 s old.
ONE_FRAME_TOLERANCE_S = 0.025


def stream_latency_s(world: Path) -> float:
    """Capture -> CaptureSource for the relayed stream: the simulator's camera latency (capture ->
    out of its stream) plus one frame period, as FFmpeg's raw MJPEG demuxer hands a frame on only
    once the next one begins (test_the_raw_stream_reopens_with_the_latency_the_mission_configures)."""
    camera = load_world(world).camera
    return camera.latency_s + 1 / camera.rate_hz


async def test_the_raw_stream_reopens_with_the_latency_the_mission_configures():
    expected_s = stream_latency_s(WORLD)
    async with SimProcess(free_udp_port(), free_udp_port(), world=WORLD) as sim:
        async with RawMjpegRelay(sim.camera_url) as relay:
            source = CaptureSource(relay.url, latency_s=0.0)  # capture_time_s: the reception time
            opens = []
            for _ in range(3):
                await source.open()
                frames = [await source.read(3.0)]
                while frames[-1].capture_time_s < frames[0].capture_time_s + READ_S:
                    frames.append(await source.read(3.0))
                await source.close()
                opens.append(frames)
        await sim.stop()
    assert relay.connections == 3
    for connection, frames in enumerate(opens, start=1):
        relayed = [r for r in relay.log if r.connection == connection]
        assert frames[0].seq >= 1 and frames[-1].seq <= len(relayed), (connection, frames[-1].seq)
        # this open's n-th frame is the n-th frame relayed to this connection
        latency_s = [f.capture_time_s - relayed[f.seq - 1].captured_monotonic_s for f in frames]
        steady_s = statistics.median(latency_s[-STEADY_FRAMES:])
        assert steady_s == pytest.approx(expected_s, abs=0.012), (connection, latency_s[-STEADY_FRAMES:])
        # the first frames after open are as fresh: CaptureSource discarded FFmpeg's backlog
        first_s = latency_s[:FIRST_FRAMES]
        assert first_s[0] == pytest.approx(expected_s, abs=ONE_FRAME_TOLERANCE_S), (connection, first_s)
        assert statistics.median(first_s) == pytest.approx(expected_s, abs=0.012), (connection, first_s)
        assert len(frames) > 2.5 * STEADY_FRAMES  # ~30 Hz from the first frame


async def fly(*args: str, timeout_s: float) -> tuple[int, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "offboard_lander", "fly", *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    return proc.returncode, out.decode()


async def test_lands_on_the_ugv_at_0_4_m_s_through_cv2_videocapture(tmp_path):
    text = MISSION.read_text()
    assert "latency_s: 0.03}" in text
    mission = tmp_path / "land.yaml"  # without its goto: from the deck (the world's start), 20 s shorter
    text = "".join(line for line in text.splitlines(True) if "{action: goto" not in line)
    mission.write_text(text.replace("latency_s: 0.03}", f"latency_s: {stream_latency_s(WORLD):.4f}}}"))
    async with SimProcess(free_udp_port(), free_udp_port(), world=WORLD) as sim:
        async with RawMjpegRelay(sim.camera_url) as relay:
            rc, out = await fly(
                "--mission", str(mission), "--connection", sim.uav_url, "--ugv", sim.ugv_url,
                "--camera", relay.url, "--command-port", "0", "--set-params", timeout_s=240,
            )  # fmt: skip
        await sim.stop()
    assert "Traceback" not in out, out
    assert rc == 0 and "mission completed" in out, out
    assert f"camera: {relay.url}" in out  # the pre-arm check went through cv2.VideoCapture too
    assert relay.connections == 2  # opened for the pre-arm check, and again for the landing
    last = sim.report["uav"]["touchdowns"][-1]  # the truth
    assert last["on_ugv_deck"] and last["marker_distance_m"] <= 0.15, last
    assert sim.report["uav"]["final_armed"] is False
