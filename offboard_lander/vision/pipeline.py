"""The vision pipeline: frame -> detection (in a worker thread) -> tag position in NED.

Detection never runs on the event loop, so it cannot delay the 100 Hz control loop. Each result
says what happened to its frame: a TagObservation, or why there is none. A prediction of where
the tag is (``expect``: the UGV's reported position) limits the search to the part of the frame
where it can be: without a track, and when the track's own region misses (rather than the whole
frame, which costs ten times more). Without a track, a frame is searched whole anyway once every
``FULL_SCAN_PERIOD_S``, so a wrong prediction delays the acquisition but never prevents it.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..errors import FrameDecodeError, FrameStall
from .detector import (
    MAX_REPROJECTION_ERROR_PER_SIDE,
    MAX_REPROJECTION_ERROR_PX,
    MarkerDetector,
    best_detection,
    reprojection_bound_px,
)
from .frames import Frame, FrameSource
from .prediction import OUT_OF_VIEW, TagPrediction, project_ned, search_box
from .transform import CameraMount, PoseHistory, TagObservation, observe

log = logging.getLogger(__name__)
NO_POSE = "no vehicle pose at the capture time"
OUT_OF_VIEW_REASON = "tag predicted outside the view"
REPROJECTION_REASON = "marker refused: reprojection error"  # ... "13.9 px over 7.2"
FULL_SCAN_PERIOD_S = 1.0
SAME_TAG_M = 0.5  # two markers' positions this close: one tag (the nested pair), farther: two
FROZEN_REASON = "frozen frame (the same image as the last)"  # a stuck camera, not a tag standing still
STALL_REASON = "no frame"  # none within the read's timeout: the source may deliver again
UNDECODABLE_REASON = "undecodable frame"
WRONG_SIZE_REASON = "frame size is not the calibration's"  # its intrinsics would misplace the tag


def frame_size_mismatch(image: np.ndarray, cal) -> str | None:
    """Why a frame of this size cannot be measured with this calibration, or None."""
    height, width = image.shape[:2]
    if (width, height) == (cal.width_px, cal.height_px):
        return None
    return (
        f"the camera delivers {width}x{height} frames, its calibration is for {cal.width_px}x"
        f"{cal.height_px}: calibrate the camera at the resolution it delivers (the mission's "
        "camera.calibration), or set the camera to the calibrated one"
    )


@dataclass(frozen=True, slots=True)
class FrameResult:
    seq: int
    capture_time_s: float
    observation: TagObservation | None
    # "tag", "no marker", REPROJECTION_REASON + its figures, NO_POSE, OUT_OF_VIEW_REASON, FROZEN_REASON,
    # STALL_REASON, UNDECODABLE_REASON, WRONG_SIZE_REASON
    reason: str
    detect_ms: float


class VisionPipeline:
    def __init__(
        self,
        detector: MarkerDetector,
        mount: CameraMount,
        poses: PoseHistory,
        in_thread: bool = True,
        max_reprojection_error_px: float = MAX_REPROJECTION_ERROR_PX,
        max_reprojection_error_per_side: float = MAX_REPROJECTION_ERROR_PER_SIDE,
        detect_time_s: Callable[[int], float] | None = None,
    ):
        """``in_thread=False`` detects inline: for virtual time, where a thread's work takes no time;
        ``detect_time_s`` then gives the time a detection would have taken from the pixels it
        searched (detector.searched_px), spent on the loop's clock before its result is used.
        A marker whose pose reprojects worse than these allow (detector.reprojection_bound_px) is no
        tag fix."""
        self.detector = detector
        self.reprojection_bound = (max_reprojection_error_px, max_reprojection_error_per_side)
        self.mount = mount
        self.poses = poses
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vision") if in_thread else None
        self._detect_time_s = detect_time_s
        self._prediction: TagPrediction | None = None
        self._full_scan_s: float | None = None  # the last one (or the first frame without a track)
        self._last_image = None  # a real sensor's noise makes every image differ: one that does not is stuck

    def expect(self, prediction: TagPrediction | None) -> None:
        """Where the tag should be (local NED), for the frames searched without a track."""
        self._prediction = prediction

    def _search_box(self, pose):
        """Where to search without a track (or when the track's region misses): the prediction's
        box, OUT_OF_VIEW, or None (the whole frame: no prediction, or the periodic full scan)."""
        if self._prediction is None or pose is None:
            return None
        if not self.detector.tracking:
            if self._full_scan_s is None:
                self._full_scan_s = pose.t_s
            elif pose.t_s - self._full_scan_s >= FULL_SCAN_PERIOD_S - 1e-6:
                self._full_scan_s = pose.t_s
                return None
        return search_box(self._prediction, pose, self.mount, self.detector.cal)

    def _predicted_px(self, pose) -> np.ndarray | None:
        """The pixel where the tag should be (None: no prediction, or behind the lens)."""
        if self._prediction is None or pose is None:
            return None
        uv = project_ned(np.array([self._prediction.local_ned_m]), pose, self.mount, self.detector.cal)
        return None if uv is None else uv[0]

    def _nearest_tag(self, detections: list, pose, capture_time_s: float) -> list:
        """Of several markers of the landing tag's ids in one frame, those of the one nearest where
        the tag should be (a second marker with the same id elsewhere is not the deck's): the
        detections within SAME_TAG_M of the nearest (the nested pair is one tag). Without a
        prediction, all of them."""
        if self._prediction is None:
            return detections
        want = self._prediction.local_ned_m
        at = [observe(d, pose, self.mount, capture_time_s).local_ned_m for d in detections]
        off = [math.hypot(p[0] - want[0], p[1] - want[1]) for p in at]
        near = at[off.index(min(off))]
        return [
            d
            for d, p in zip(detections, at, strict=True)
            if math.hypot(p[0] - near[0], p[1] - near[1]) <= SAME_TAG_M
        ]

    def _frozen(self, frame: Frame) -> bool:
        last, self._last_image = self._last_image, frame.image.copy()
        return last is not None and last.shape == frame.image.shape and np.array_equal(last, frame.image)

    async def process(self, frame: Frame) -> FrameResult:
        loop = asyncio.get_running_loop()
        if frame_size_mismatch(frame.image, self.detector.cal):
            return FrameResult(frame.seq, frame.capture_time_s, None, WRONG_SIZE_REASON, 0.0)
        if self._frozen(frame):
            return FrameResult(frame.seq, frame.capture_time_s, None, FROZEN_REASON, 0.0)
        seen_from = self.poses.at(frame.capture_time_s)
        box = self._search_box(seen_from)
        if box == OUT_OF_VIEW and not self.detector.tracking:  # a track is searched all the same
            return FrameResult(frame.seq, frame.capture_time_s, None, OUT_OF_VIEW_REASON, 0.0)
        prefer = self._predicted_px(seen_from)
        t0 = time.perf_counter()
        if self._executor is None:
            detections = self.detector.detect(frame.image, box, prefer)
            spent_s = self._detect_time_s(self.detector.searched_px) if self._detect_time_s else 0.0
            if spent_s > 0:
                await asyncio.sleep(spent_s)
        else:
            detect = self.detector.detect
            detections = await loop.run_in_executor(self._executor, detect, frame.image, box, prefer)
        ms = (time.perf_counter() - t0) * 1000
        pose = self.poses.at(frame.capture_time_s)  # after the detection: the history has grown
        if len(detections) > 1 and pose is not None:
            detections = self._nearest_tag(detections, pose, frame.capture_time_s)
        best = best_detection(detections, *self.reprojection_bound)
        if best is None and detections:
            least = min(detections, key=lambda d: d.reprojection_error_px)
            bound = reprojection_bound_px(least.side_px, *self.reprojection_bound)
            why = f"{REPROJECTION_REASON} {least.reprojection_error_px:.1f} px over {bound:.1f}"
            return FrameResult(frame.seq, frame.capture_time_s, None, why, ms)
        if best is None:
            return FrameResult(frame.seq, frame.capture_time_s, None, "no marker", ms)
        if pose is None:
            return FrameResult(frame.seq, frame.capture_time_s, None, NO_POSE, ms)
        obs = observe(best, pose, self.mount, frame.capture_time_s)
        return FrameResult(frame.seq, frame.capture_time_s, obs, "tag", ms)

    async def results(self, source: FrameSource, timeout_s: float = 1.0) -> AsyncIterator[FrameResult]:
        """Results for every frame of ``source``, and one STALL_REASON result for each ``timeout_s``
        without a frame; an ended source raises FrameSourceError."""
        while True:
            try:
                frame = await source.read(timeout_s)
            except FrameStall:
                yield FrameResult(-1, float("nan"), None, STALL_REASON, 0.0)
                continue
            except FrameDecodeError as err:
                log.warning("%s", err)
                yield FrameResult(-1, float("nan"), None, UNDECODABLE_REASON, 0.0)
                continue
            yield await self.process(frame)

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
