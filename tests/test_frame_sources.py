"""Frame sources: the simulator's stream (plain cv2.VideoCapture and ours), replay, broken streams;
and every source opening, closing and opening again."""

import asyncio
import contextlib
import logging
import math
import threading
import time

import aiotools
import cv2
import numpy as np
import pytest
from vision_helpers import camera_world, detector, pose_uav

from offboard_lander.errors import FrameDecodeError, FrameSourceError
from offboard_lander.mission.schema import parse_mission
from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.trial import lockstep
from offboard_lander.vision import capture_source
from offboard_lander.vision.capture_source import CaptureSource, drains_backlog
from offboard_lander.vision.frames import Frame, LocalTimeFrames, TimeBase
from offboard_lander.vision.open_source import open_frame_source
from offboard_lander.vision.pipeline import VisionPipeline
from offboard_lander.vision.replay_source import FolderReplaySource, record_frames
from offboard_lander.vision.transform import CameraMount, PoseHistory, VehiclePose


@pytest.fixture
async def sim():
    async with SimProcess(free_udp_port(), free_udp_port()) as s:
        yield s


@pytest.fixture
async def stamping_sim(tmp_path):
    """A simulator whose stream carries each frame's true capture time (X-Capture-Time)."""
    world = tmp_path / "world.yaml"
    world.write_text("camera: {stamps_capture_time: true}\n")
    async with SimProcess(free_udp_port(), free_udp_port(), world) as s:
        yield s


@pytest.mark.realtime
async def test_plain_cv2_videocapture_reads_the_simulators_stream(sim):
    def grab(n):
        cap = cv2.VideoCapture(sim.camera_url)
        assert cap.isOpened()
        shapes = []
        while len(shapes) < n:
            ok, img = cap.read()
            assert ok
            shapes.append(img.shape)
        cap.release()
        return shapes

    shapes = await asyncio.wait_for(asyncio.to_thread(grab, 20), 20)
    assert set(shapes) == {(480, 640, 3)}  # 3-channel BGR, as OpenCV's FFmpeg backend returns it


@pytest.mark.realtime
async def test_the_default_stream_is_stamped_on_arrival_as_a_real_cameras(sim):
    async with open_frame_source(sim.camera_url, latency_s=0.03) as source:
        frames = []
        for _ in range(5):
            frames.append(await source.read(timeout_s=2.0))
            received_s = time.monotonic()
    assert all(f.time_base is TimeBase.HOST for f in frames)
    # the host's clock at reception less the 30 ms it was told
    assert 0.03 <= received_s - frames[-1].capture_time_s < 0.03 + 0.2


@pytest.mark.realtime
async def test_mjpeg_source_stamps_frames_with_the_vehicles_capture_time(stamping_sim):
    async with open_frame_source(stamping_sim.camera_url) as source:
        frames = [await source.read(timeout_s=2.0) for _ in range(31)]
    assert all(f.time_base is TimeBase.VEHICLE and f.image.shape == (480, 640) for f in frames)
    times = np.array([f.capture_time_s for f in frames])
    periods = np.diff(times)
    assert (periods > 0).all()
    assert periods.mean() == pytest.approx(1 / 30, abs=0.003)  # 30 Hz, on the 100 Hz control grid
    assert [f.seq for f in frames] == list(range(frames[0].seq, frames[0].seq + 31))


@pytest.mark.realtime
async def test_videocapture_source_on_the_same_stream_uses_host_time(sim):
    async with CaptureSource(sim.camera_url, latency_s=0.05) as source:
        a = await source.read(3.0)
        b = await source.read(3.0)
    assert a.time_base is TimeBase.HOST and b.seq > a.seq and b.capture_time_s > a.capture_time_s
    assert a.image.ndim == 2


async def test_replay_folder_gives_back_the_recorded_frames(tmp_path):
    rng = np.random.default_rng(0)
    recorded = [
        Frame(i, 10.0 + i / 30, rng.integers(0, 255, (48, 64), dtype=np.uint8), TimeBase.VEHICLE)
        for i in range(1, 6)
    ]
    assert record_frames(recorded, tmp_path / "rec") == 5
    async with open_frame_source(str(tmp_path / "rec")) as source:
        assert isinstance(source, FolderReplaySource)
        replayed = [await source.read() for _ in range(5)]
        with pytest.raises(FrameSourceError, match="ended"):
            await source.read()
    for a, b in zip(recorded, replayed, strict=True):
        assert (a.seq, a.capture_time_s) == (b.seq, pytest.approx(b.capture_time_s, abs=1e-6))
        assert np.array_equal(a.image, b.image)


async def test_bad_camera_specifications_fail_clearly(tmp_path):
    with pytest.raises(FrameSourceError, match="empty"):
        open_frame_source("  ")
    with pytest.raises(FrameSourceError, match="no such file"):
        open_frame_source(str(tmp_path / "missing.mp4"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FrameSourceError, match="no images"):
        async with open_frame_source(str(tmp_path / "empty")):
            pass
    (tmp_path / "garbage.mp4").write_bytes(b"not a video at all")
    with pytest.raises(FrameSourceError, match="cannot be opened"):
        async with open_frame_source(str(tmp_path / "garbage.mp4")):
            pass


# -- a deliberately bad MJPEG server --------------------------------------------------------------
GOOD_JPEG = cv2.imencode(".jpg", np.full((48, 64), 128, np.uint8))[1].tobytes()


def part(payload: bytes, t: float | None = 1.0) -> bytes:
    stamp = f"X-Capture-Time: {t}\r\n" if t is not None else ""
    return (
        f"--b\r\nContent-Type: image/jpeg\r\nContent-Length: {len(payload)}\r\n{stamp}\r\n".encode()
        + payload
        + b"\r\n"
    )


HEAD = b"HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=b\r\n\r\n"


@contextlib.asynccontextmanager
async def bad_server(behaviour):
    async def handle(reader, writer):
        await reader.readuntil(b"\r\n\r\n")
        try:
            await behaviour(writer)
        finally:
            writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    try:
        yield f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}/camera.mjpg"
    finally:
        server.close()


async def test_a_stalled_stream_is_reported_not_waited_on_forever():
    async def stall(writer):
        writer.write(HEAD + part(GOOD_JPEG))
        await writer.drain()
        await asyncio.sleep(30)

    async with bad_server(stall) as url, open_frame_source(url) as source:
        assert (await source.read(1.0)).capture_time_s == 1.0
        with pytest.raises(FrameSourceError, match="stalled"):
            await asyncio.wait_for(source.read(0.3), 5)


async def test_garbage_frames_and_a_stream_that_ends():
    async def garbage_then_end(writer):
        writer.write(HEAD + part(b"\xff\xd8 definitely not a jpeg") + part(GOOD_JPEG, t=None))
        await writer.drain()

    async with bad_server(garbage_then_end) as url, open_frame_source(url, latency_s=0.02) as source:
        with pytest.raises(FrameDecodeError, match="not a decodable image"):
            await source.read(2.0)
        frame = await source.read(2.0)  # the source goes on after a bad frame
        assert frame.time_base is TimeBase.HOST  # no X-Capture-Time: the host's clock
        with pytest.raises(FrameSourceError, match="ended"):
            await source.read(2.0)


@pytest.mark.parametrize(
    "response, expected",
    [
        (b"HTTP/1.1 404 Not Found\r\n\r\n", "HTTP status 404"),
        (b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\n\r\n<html>", "not an MJPEG stream"),
        (b"garbage garbage\r\n\r\n", "not an HTTP response"),
        (HEAD + b"--b\r\nContent-Length: 99999999999\r\n\r\n", "malformed"),
    ],
)
async def test_broken_responses(response, expected):
    async def send(writer):
        writer.write(response)
        await writer.drain()
        await asyncio.sleep(1)

    async with bad_server(send) as url:
        source = open_frame_source(url)
        with pytest.raises(FrameSourceError, match=expected):
            await source.open()
            await source.read(2.0)
        await source.close()


async def test_nobody_listening():
    with pytest.raises(FrameSourceError, match="cannot open"):
        await open_frame_source(f"http://127.0.0.1:{free_udp_port()}/camera.mjpg").open()


async def test_pipeline_detects_off_the_event_loop_and_uses_the_pose_at_capture_time(tmp_path):
    w = camera_world()
    poses = PoseHistory()
    frames, truths = [], []
    for k in range(12):
        t = 5.0 + k / 30
        pose_uav(w, 0.1 * k, -0.2, 3.0, 0.1, -0.05, 0.2)
        w.tick = round(t * w.physics_hz)
        f = w.camera.capture()
        frames.append(Frame(f.seq, f.capture_time_s, f.image, TimeBase.VEHICLE))
        truths.append(f.truth)
        for dt in (-0.02, -0.01, 0.0, 0.01, 0.02):  # the 100 Hz attitude around each capture
            poses.add(VehiclePose(t + dt, 0.1, -0.05, 0.2, tuple(f.truth.uav_pos_ned_m)))
    record_frames(frames, tmp_path / "rec")
    det = detector()
    threads = set()
    original = det.detect

    def spy(image, search_box=None, prefer_px=None):
        threads.add(threading.current_thread().name)
        return original(image, search_box, prefer_px)

    det.detect = spy
    pipeline = VisionPipeline(det, CameraMount(), poses)
    results = []
    async with open_frame_source(str(tmp_path / "rec")) as source:
        async for r in pipeline.results(source):
            results.append(r)
            if len(results) == len(frames):
                break
    pipeline.close()
    assert threads and all(name.startswith("vision") for name in threads)
    for r, truth in zip(results, truths, strict=True):
        assert r.reason == "tag"
        err = np.array(r.observation.rel_ned_m) - truth.marker_rel_uav_ned_m
        assert math.hypot(err[0], err[1]) < 0.02
    early = await VisionPipeline(detector(), CameraMount(), poses).process(
        Frame(99, 1.0, frames[0].image, TimeBase.VEHICLE)
    )
    assert early.observation is None and early.reason.startswith("no vehicle pose")


# -- every source opens, closes and opens again, any number of times --------------------------------
CYCLES = 3


async def closed_source_fails_clearly(source) -> None:
    with pytest.raises(FrameSourceError, match="not open"):
        await source.read(0.5)
    await source.close()  # closing a closed source is harmless


def grey_video(path, frames: int) -> None:
    """An MJPG AVI whose frame k is a flat grey of 4 k (OpenCV's FFmpeg backend writes and reads it)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    assert writer.isOpened()
    for k in range(frames):
        writer.write(np.full((120, 160, 3), 4 * k, np.uint8))
    writer.release()


async def test_a_capture_source_opens_again_with_a_fresh_capture_each_time(tmp_path):
    grey_video(tmp_path / "grey.avi", 40)
    source = open_frame_source(str(tmp_path / "grey.avi"), latency_s=0.05)
    assert isinstance(source, CaptureSource)
    await closed_source_fails_clearly(source)
    for _ in range(CYCLES):
        await source.open()
        with pytest.raises(FrameSourceError, match="already open"):
            await source.open()
        frames = []
        with pytest.raises(FrameSourceError, match="ended"):  # a file ends; the reads up to it succeed
            while True:
                frames.append(await source.read(3.0))
        await source.close()
        await closed_source_fails_clearly(source)
        assert frames and all(f.time_base is TimeBase.HOST and f.image.shape == (120, 160) for f in frames)
        seqs = [f.seq for f in frames]
        assert seqs == sorted(set(seqs)) and seqs[0] >= 1 and seqs[-1] <= 40  # this open's frames only
        for f in frames:  # seq k is the file's frame k - 1: this open counted from the file's start
            assert abs(float(f.image.mean()) - 4 * (f.seq - 1)) < 2.0, f.seq


# -- a network stream's first frames: FFmpeg's backlog from probing it during open ---------------
class BufferedStream:
    """cv2.VideoCapture's part CaptureSource uses, on a stream that buffered ``backlog`` frames while
    it opened; frame k's image is a flat k % 256. A buffered grab returns at once, a live one after
    ``period_s``; after ``frames`` the stream ends."""

    def __init__(self, backlog: int, period_s: float, frames: int):
        self.backlog, self.period_s, self.frames = backlog, period_s, frames
        self.grabbed = 0

    def __call__(self, *_args):  # stands in for the class: cv2.VideoCapture(target, api, params)
        return self

    def isOpened(self):
        return True

    def get(self, _prop):
        return 0.0  # no frame rate known, as often for a raw stream

    def grab(self):
        if self.grabbed >= self.frames:
            return False
        if self.grabbed >= self.backlog:
            time.sleep(self.period_s)  # waiting for the camera's next frame
        self.grabbed += 1
        return True

    def retrieve(self):
        return True, np.full((8, 8), self.grabbed % 256, np.uint8)

    def release(self):
        pass


@pytest.mark.parametrize(
    "target",
    ["rtsp://10.0.0.7:554/stream", " RTSPS://cam/s", "udp://@:5600", "tcp://127.0.0.1:5000", "http://cam/v"],
)
def test_network_streams_drain_their_backlog(target):
    assert drains_backlog(target)


@pytest.mark.parametrize(
    "target",
    [0, "/dev/video0", "flight.mp4", "C:/videos/flight.mp4", "file:///flight.mp4",
     "rtspsrc location=rtsp://cam/s ! decodebin ! videoconvert ! appsink"],
)  # fmt: skip
def test_devices_files_and_pipelines_deliver_every_frame(target):
    assert not drains_backlog(target)  # a file's grabs are all fast: draining would eat it


async def test_a_network_streams_frames_buffered_during_open_are_discarded(monkeypatch, caplog):
    stream = BufferedStream(backlog=40, period_s=0.03, frames=50)
    monkeypatch.setattr(cv2, "VideoCapture", stream)
    caplog.set_level(logging.INFO, capture_source.__name__)
    async with CaptureSource("tcp://127.0.0.1:5000", latency_s=0.01) as source:
        first = await source.read(1.0)
        second = await source.read(1.0)
    # the backlog and the first live frame (one grab that waited may have waited on the GIL) go
    assert first.seq == 42 and first.image[0, 0] == 42  # seq counts the discarded: the stream's 42nd
    assert second.seq == 43
    assert "discarded 41 frames buffered while it opened" in caplog.text


async def test_a_stream_that_never_reads_like_a_live_one_is_delivered_after_the_drains_bound(
    monkeypatch, caplog
):
    monkeypatch.setattr(capture_source, "DRAIN_MAX_S", 0.3)
    monkeypatch.setattr(cv2, "VideoCapture", BufferedStream(backlog=10**6, period_s=0.0, frames=10**6))
    started_s = time.monotonic()
    async with CaptureSource("http://server/flight.mp4") as source:
        frame = await source.read(0.05)  # the drain's time is not a stall: the read waits it out
    assert time.monotonic() - started_s >= 0.3 and frame.seq > 1
    assert "still come faster than a live stream's after 0.3 s" in caplog.text


async def test_a_replayed_folder_opens_again_from_its_first_frame(tmp_path):
    recorded = [Frame(i, i / 30, np.full((48, 64), 10 * i, np.uint8), TimeBase.VEHICLE) for i in range(1, 5)]
    record_frames(recorded, tmp_path / "rec")
    source = open_frame_source(str(tmp_path / "rec"))
    await closed_source_fails_clearly(source)
    for _ in range(CYCLES):
        await source.open()
        with pytest.raises(FrameSourceError, match="already open"):
            await source.open()
        assert [(await source.read()).seq for _ in range(2)] == [1, 2]  # from the start, every time
        await source.close()
        await closed_source_fails_clearly(source)


async def test_local_time_frames_open_their_source_again_and_restamp_every_time(tmp_path):
    blank = np.zeros((48, 64), np.uint8)
    record_frames([Frame(i, 2.0 + i, blank, TimeBase.VEHICLE) for i in (1, 2)], tmp_path)
    source = LocalTimeFrames(open_frame_source(str(tmp_path)), lambda t: t + 100.0)
    await closed_source_fails_clearly(source)
    for _ in range(CYCLES):
        async with source:
            assert [(await source.read()).capture_time_s for _ in range(2)] == [103.0, 104.0]
        await closed_source_fails_clearly(source)


async def test_an_mjpeg_source_reconnects_and_counts_each_connections_frames_from_one():
    connections = []

    async def handle(reader, writer):
        connections.append(writer)
        await reader.readuntil(b"\r\n\r\n")
        writer.write(HEAD + b"".join(part(GOOD_JPEG, t=None) for _ in range(3)))  # no X-Frame-Seq
        await writer.drain()
        await reader.read()  # until the client hangs up
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    source = open_frame_source(f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}/c.mjpg", 0.01)
    try:
        await closed_source_fails_clearly(source)
        for _ in range(CYCLES):
            await source.open()
            with pytest.raises(FrameSourceError, match="already open"):
                await source.open()
            frames = [await source.read(2.0) for _ in range(3)]
            assert [f.seq for f in frames] == [1, 2, 3] and all(f.time_base is TimeBase.HOST for f in frames)
            await source.close()
            await closed_source_fails_clearly(source)
    finally:
        server.close()
    assert len(connections) == CYCLES


def test_the_lockstep_camera_opens_again_with_no_frame_from_before():
    world = camera_world()
    m = parse_mission({"version": 1, "uav": {"actions": [{"action": "takeoff", "expected_s": 20}]}})

    async def main():
        with aiotools.VirtualClock().patch_loop():
            async with lockstep(world, m) as ls:
                camera = ls.camera
                await closed_source_fails_clearly(camera)
                for _ in range(CYCLES):
                    await camera.open()
                    with pytest.raises(FrameSourceError, match="already open"):
                        await camera.open()
                    opened_s = world.time_s
                    frames = [await camera.read(1.0) for _ in range(4)]
                    await camera.close()
                    await closed_source_fails_clearly(camera)
                    assert min(f.capture_time_s for f in frames) >= opened_s  # none rendered before the open
                    assert [f.seq for f in frames] == list(range(frames[0].seq, frames[0].seq + 4))
                    rendered = camera.rendered
                    await asyncio.sleep(0.5)  # the world runs on with the camera closed
                    assert camera.rendered == rendered  # nothing rendered, nothing queued for the next open

    asyncio.run(main())
