"""ArUco detection with region-of-interest tracking, nested markers, and metric pose.

- ROI tracking: the next frame is searched around the last detection first (much cheaper than a
  full frame); when nothing is found there the full frame is searched. A region is searched for
  markers of the same least size in pixels as the full frame is: OpenCV's minimum perimeter is a
  fraction of the image searched, so a small crop would otherwise chase every speck of ground
  texture (it made a 140 px crop cost 40 % of a whole frame).
- Same-size search: the tracked region is searched first for markers of at least
  TRACK_SIDE_FRACTION of the last one's side, with one threshold window, and a marker wider than
  2 x DOWNSCALED_SIDE_PX in a copy scaled down by an integer factor, its corners refined at full
  resolution after. Only when that finds no marker fully inside the image (the big marker leaving
  the view) is the region searched in full. No nested second pass while both markers show, and
  as precise (tests/test_vision_accuracy.py).
- Nested markers: OpenCV reports one marker of a nested pair (the inner one, even when it is a
  few pixels wide). When an inner marker is found, it is painted white and its region searched
  again, which yields the outer marker too (its central cells are white by design).
- Pose: solvePnP with SOLVEPNP_IPPE_SQUARE on each marker's own size, so both markers of a nested
  pair give metric positions of the same centre; its reprojection error (the RMS pixel distance of
  the detected corners from the fitted square's) tells a true square from a quad with a misplaced
  corner, and ``best_detection`` refuses one above ``reprojection_bound_px``.
Positions are in OpenCV's camera frame (x right, y down, z out of the lens), metres.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import CameraCalibration
from .markers import MarkerTable

log = logging.getLogger(__name__)

ROI_GROWTH = 1.6  # the search region around the last marker, in units of its half-size ...
ROI_MARGIN_PX = 24  # ... plus this many pixels
EDGE_PX = 2.0  # a marker with a corner this close to the image edge is only partly visible
# a tracked region is searched first for markers of at least this fraction of the last one's side
# only: the ground's specks are no candidates, nor is a nested marker (OpenCV then reports its
# outer marker directly, with no second pass)
TRACK_SIDE_FRACTION = 0.4
DOWNSCALED_SIDE_PX = 40  # a bigger marker is tracked in a region scaled down to about this side ...
REFINE_WIN_MAX_PX = 8  # ... and its corners refined at full resolution, within this half-window
MIN_PERIMETER_RATE = 0.03  # OpenCV's default: of the larger side of the frame, in a crop as well
THRESHOLD_WIN_MAX_PX = 23  # OpenCV's default; with a step of 20, windows of 3 and 23 px
TRACKED_THRESHOLD_WIN_PX = 3  # a marker of known size: this one window finds it, in half the time
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
# The reprojection error a sound marker may have: this many px, or this fraction of its side when
# more. Measured on rendered frames (6,811 detections in 24 lockstep landings; 3,877 in random views
# at 0.25-8 m, tilted, noisy, blurred): markers under 250 px wide reproject within 1.72 px (under
# 1.4 px below 80 px); wider ones, the outer marker in the last half metre, within 1.32 % of their
# side (5.8 px at 442 px), while the three broken quads among them were 4.8 to 7.3 %. None of the
# sound ones reaches 0.7 of this bound. A corner moved by d px costs about d / 4 px: at 7 m (57 px)
# this refuses a corner 8 px out, at 0.4 m (300 px) one 30 px out.
MAX_REPROJECTION_ERROR_PX = 2.0
MAX_REPROJECTION_ERROR_PER_SIDE = 0.025


@dataclass(frozen=True, slots=True)
class MarkerDetection:
    marker_id: int
    size_m: float
    corners_px: np.ndarray  # (4, 2): OpenCV's order, top-left first, clockwise
    tag_in_camera_m: np.ndarray  # (3,) the marker's centre
    reprojection_error_px: float
    side_px: float
    fully_visible: bool


def _parameters() -> cv2.aruco.DetectorParameters:
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    # a marker inside its white border on a darker deck: OpenCV's default (0.125) groups the two
    # concentric squares and keeps the outer, undecodable one
    p.minMarkerDistanceRate = 0.05
    # two adaptive-threshold windows (3 and 23 px) instead of OpenCV's three (3, 13, 23): 40 % less
    # time on a textured frame, and the same detections to 8 m (tests/test_vision_accuracy.py)
    p.adaptiveThreshWinSizeMax = THRESHOLD_WIN_MAX_PX
    p.adaptiveThreshWinSizeStep = 20
    return p


class MarkerDetector:
    def __init__(self, table: MarkerTable, calibration: CameraCalibration, roi_tracking: bool = True):
        self.table = table
        self.cal = calibration
        self.roi_tracking = roi_tracking
        self._params = _parameters()
        self._aruco = cv2.aruco.ArucoDetector(table.aruco_dictionary(), self._params)
        self._roi: tuple[int, int, int, int] | None = None
        self._roi_side_px = 0.0
        self.stats: Counter = Counter()
        # the last detect's work: each pixel OpenCV searched, once per adaptive-threshold window (its
        # time goes with them: scripts/bench_vision.py fits it), and those a tracked region's
        # downscaling read
        self.searched_px = 0

    def reset(self) -> None:
        self._roi = None

    # -- detection -------------------------------------------------------------------------------
    def _detect_in(
        self,
        gray: np.ndarray,
        box: tuple[int, int, int, int] | None,
        min_side_px: float = 0.0,
        tracked: bool = False,
        prefer_px: np.ndarray | None = None,
    ) -> dict[int, np.ndarray]:
        """Markers with a side of at least ``min_side_px`` in ``box``; ``tracked``: a marker seen in
        the last frame, searched with one adaptive-threshold window only. Of two markers with one id,
        the one nearest ``prefer_px`` (where the tag should be), else the first OpenCV lists."""
        x0, y0 = (box[0], box[1]) if box else (0, 0)
        img = gray[box[1] : box[3], box[0] : box[2]] if box else gray
        p = self._params
        rate = max(MIN_PERIMETER_RATE * max(gray.shape), 4 * min_side_px) / max(img.shape)
        win_max = TRACKED_THRESHOLD_WIN_PX if tracked else THRESHOLD_WIN_MAX_PX
        if (rate, win_max) != (p.minMarkerPerimeterRate, p.adaptiveThreshWinSizeMax):
            p.minMarkerPerimeterRate, p.adaptiveThreshWinSizeMax = rate, win_max
            self._aruco.setDetectorParameters(p)
        corners, ids, _ = self._aruco.detectMarkers(img)
        windows = 1 + (p.adaptiveThreshWinSizeMax - p.adaptiveThreshWinSizeMin) // p.adaptiveThreshWinSizeStep
        self.searched_px += img.shape[0] * img.shape[1] * windows
        found: dict[int, np.ndarray] = {}
        if ids is None:
            return found
        offset = np.array([x0, y0], dtype=np.float32)
        for raw_id, raw in zip(ids.ravel(), corners, strict=True):
            mid = int(raw_id)
            if mid not in self.table.sizes_m:
                continue
            c = raw.reshape(4, 2) + offset
            if mid not in found or (
                prefer_px is not None and _off(c, prefer_px) < _off(found[mid], prefer_px)
            ):
                found[mid] = c
        return found

    def _box_around(self, corners: np.ndarray, growth: float, shape) -> tuple[int, int, int, int]:
        centre = corners.mean(axis=0)
        half = np.abs(corners - centre).max() * growth + ROI_MARGIN_PX
        h, w = shape[:2]
        x0, y0 = np.floor(centre - half).astype(int)
        x1, y1 = np.ceil(centre + half).astype(int)
        return max(int(x0), 0), max(int(y0), 0), min(int(x1), w), min(int(y1), h)

    def _outer_of_nested(self, gray: np.ndarray, found: dict[int, np.ndarray]) -> None:
        """For each inner marker found without its outer one: paint it out and look again."""
        for small, big in self.table.nested_in.items():
            if small not in found or big in found:
                continue
            c = found[small]
            ratio = self.table.sizes_m[big] / self.table.sizes_m[small]
            centre = c.mean(axis=0)
            outer_corners = centre + (c - centre) * ratio
            h, w = gray.shape[:2]
            if (outer_corners < -EDGE_PX).any() or (outer_corners > (w - 1 + EDGE_PX, h - 1 + EDGE_PX)).any():
                continue  # the outer marker reaches out of the image: OpenCV cannot find it there
            box = self._box_around(c, ratio * 1.25, gray.shape)
            patch = gray[box[1] : box[3], box[0] : box[2]].copy()
            quiet = (centre + (c - centre) * 1.5 - (box[0], box[1])).astype(np.int32)
            cv2.fillConvexPoly(patch, quiet, 255)
            outer = self._detect_in(patch, None)
            if big in outer:
                found[big] = outer[big] + np.array([box[0], box[1]], dtype=np.float32)
                self.stats["nested_second_pass"] += 1

    def _track(self, gray: np.ndarray, prefer_px: np.ndarray | None = None) -> dict[int, np.ndarray]:
        """The region around the last detection: first for markers about as big as it was, then,
        when none of them is fully visible (the big marker leaving the view), for every marker."""
        side = self._roi_side_px
        k = int(side // DOWNSCALED_SIDE_PX)  # the scale-down factor: the marker keeps this many px
        downscaled = k >= 2
        x0, y0, x1, y1 = self._roi
        if downscaled:  # an integer factor on a region trimmed to its multiple: exact pixel mapping
            x1, y1 = x0 + (x1 - x0) // k * k, y0 + (y1 - y0) // k * k
            small = cv2.resize(gray[y0:y1, x0:x1], None, fx=1 / k, fy=1 / k, interpolation=cv2.INTER_AREA)
            self.searched_px += (y1 - y0) * (x1 - x0)
            origin = np.array([x0, y0], dtype=np.float32)
            near = None if prefer_px is None else (prefer_px - origin + 0.5) / k - 0.5  # in the small image
            found = {
                m: (c + 0.5) * k - 0.5 + origin
                for m, c in self._detect_in(small, None, TRACK_SIDE_FRACTION * side / k, True, near).items()
            }
        else:
            found = self._detect_in(gray, self._roi, TRACK_SIDE_FRACTION * side, True, prefer_px)
        win = max(4, min(REFINE_WIN_MAX_PX, round(side / 12)))  # half a cell at most: no inner corner pulls
        margin_px = 2 * win if downscaled else EDGE_PX  # the refinement's window, inside the image
        if not any(_fully_visible(c, gray.shape, margin_px) for c in found.values()):
            return self._detect_in(gray, self._roi, prefer_px=prefer_px)
        self.stats["roi_same_size"] += 1
        if downscaled:
            for c in found.values():
                cv2.cornerSubPix(gray, c, (win, win), (-1, -1), SUBPIX_CRITERIA)
        return found

    @property
    def tracking(self) -> bool:
        """The next frame is searched around the last detection first."""
        return self.roi_tracking and self._roi is not None

    def detect(
        self,
        image: np.ndarray,
        search_box: tuple[int, int, int, int] | None = None,
        prefer_px: np.ndarray | None = None,
    ) -> list[MarkerDetection]:
        """All known markers in the frame, each with its pose (camera frame); of two with one id,
        the one nearest ``prefer_px``, the pixel where the tag should be (a second marker with the
        tag's id elsewhere is not the deck's).

        The region around the last detection is searched first. Without one, or when it misses,
        ``search_box`` (x0, y0, x1, y1) limits the search to where the tag is expected
        (vision.prediction), and an empty box means nowhere; by default the whole frame is searched.
        """
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        found: dict[int, np.ndarray] = {}
        self.searched_px = 0
        if self.tracking:
            found = self._track(gray, prefer_px)
            self.stats["roi_hit" if found else "roi_miss"] += 1
        if not found and search_box is None:
            found = self._detect_in(gray, None, prefer_px=prefer_px)
            self.stats["full_frame"] += 1
        elif not found and search_box[2] > search_box[0] and search_box[3] > search_box[1]:
            found = self._detect_in(gray, search_box, prefer_px=prefer_px)
            self.stats["predicted_box"] += 1
        self._outer_of_nested(gray, found)
        detections = [self.pose(mid, c, gray.shape) for mid, c in found.items()]
        detections = [d for d in detections if d is not None]
        if detections:
            biggest = max(detections, key=lambda d: d.side_px)
            self._roi = self._box_around(biggest.corners_px, ROI_GROWTH, gray.shape)
            self._roi_side_px = biggest.side_px
        else:
            self._roi = None
        return detections

    def pose(self, marker_id: int, corners: np.ndarray, shape) -> MarkerDetection | None:
        """The marker's pose from its four corners (px) in an image of ``shape``, with its reprojection
        error; None when there is no solution in front of the camera."""
        s = self.table.sizes_m[marker_id]
        obj = np.array(
            [[-s / 2, s / 2, 0], [s / 2, s / 2, 0], [s / 2, -s / 2, 0], [-s / 2, -s / 2, 0]], dtype=np.float64
        )
        img_pts = corners.astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(
            obj, img_pts, self.cal.camera_matrix, self.cal.distortion, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if not ok or tvec[2, 0] <= 0:
            return None
        proj, _ = cv2.projectPoints(obj, rvec, tvec, self.cal.camera_matrix, self.cal.distortion)
        err = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - img_pts) ** 2, axis=1))))
        side = float(np.mean(np.linalg.norm(np.roll(img_pts, -1, axis=0) - img_pts, axis=1)))
        return MarkerDetection(marker_id, s, corners, tvec.ravel(), err, side, _fully_visible(img_pts, shape))


def _off(corners_px: np.ndarray, px: np.ndarray) -> float:
    """How far a marker's centre is from ``px`` (pixels)."""
    return float(np.linalg.norm(corners_px.mean(axis=0) - px))


def _fully_visible(corners_px: np.ndarray, shape, margin_px: float = EDGE_PX) -> bool:
    """No corner within ``margin_px`` of the image's edge."""
    h, w = shape[:2]
    lo, hi = corners_px.min(axis=0), corners_px.max(axis=0)
    return bool(lo.min() >= margin_px and hi[0] <= w - 1 - margin_px and hi[1] <= h - 1 - margin_px)


def reprojection_bound_px(
    side_px: float,
    max_px: float = MAX_REPROJECTION_ERROR_PX,
    per_side: float = MAX_REPROJECTION_ERROR_PER_SIDE,
) -> float:
    """The largest reprojection error (px) of a sound marker ``side_px`` wide."""
    return max(max_px, per_side * side_px)


def best_detection(
    detections: list[MarkerDetection],
    max_px: float = MAX_REPROJECTION_ERROR_PX,
    per_side: float = MAX_REPROJECTION_ERROR_PER_SIDE,
) -> MarkerDetection | None:
    """The most precise of a frame's detections within ``reprojection_bound_px``: the biggest fully
    visible marker, else the biggest, else None.

    Among those within the bound, size and not the lower error decides: of 182 rendered frames with
    both markers of the nested pair, the bigger gave the more accurate position in 171, the lower
    reprojection error (in px) in 116 (it is smaller in px for the smaller marker)."""
    sound = [
        d for d in detections if d.reprojection_error_px <= reprojection_bound_px(d.side_px, max_px, per_side)
    ]
    if not sound:
        return None
    visible = [d for d in sound if d.fully_visible]
    return max(visible or sound, key=lambda d: d.side_px)
