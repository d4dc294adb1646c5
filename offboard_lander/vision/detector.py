"""ArUco detection with region-of-interest tracking, nested markers, and metric pose.

- ROI tracking: the next frame is searched around the last detection first (much cheaper than a
  full frame); when nothing is found there the full frame is searched. A region is searched for
  markers of the same least size in pixels as the full frame is: OpenCV's minimum perimeter is a
  fraction of the image searched, so a small crop would otherwise chase every speck of ground
  texture (it made a 140 px crop cost 40 % of a whole frame).
- Nested markers: OpenCV reports one marker of a nested pair (the inner one, even when it is a
  few pixels wide). When an inner marker is found, it is painted white and its region searched
  again, which yields the outer marker too (its central cells are white by design).
- Pose: solvePnP with SOLVEPNP_IPPE_SQUARE on each marker's own size, so both markers of a nested
  pair give metric positions of the same centre.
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
MIN_PERIMETER_RATE = 0.03  # OpenCV's default: of the larger side of the frame, in a crop as well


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
        self.stats: Counter = Counter()

    def reset(self) -> None:
        self._roi = None

    # -- detection -------------------------------------------------------------------------------
    def _detect_in(self, gray: np.ndarray, box: tuple[int, int, int, int] | None) -> dict[int, np.ndarray]:
        x0, y0 = (box[0], box[1]) if box else (0, 0)
        img = gray[box[1] : box[3], box[0] : box[2]] if box else gray
        rate = MIN_PERIMETER_RATE * max(gray.shape) / max(img.shape)
        if rate != self._params.minMarkerPerimeterRate:
            self._params.minMarkerPerimeterRate = rate
            self._aruco.setDetectorParameters(self._params)
        corners, ids, _ = self._aruco.detectMarkers(img)
        found: dict[int, np.ndarray] = {}
        if ids is None:
            return found
        offset = np.array([x0, y0], dtype=np.float32)
        for raw_id, c in zip(ids.ravel(), corners, strict=True):
            mid = int(raw_id)
            if mid in self.table.sizes_m and mid not in found:
                found[mid] = c.reshape(4, 2) + offset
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

    @property
    def tracking(self) -> bool:
        """The next frame is searched around the last detection first."""
        return self.roi_tracking and self._roi is not None

    def detect(
        self, image: np.ndarray, search_box: tuple[int, int, int, int] | None = None
    ) -> list[MarkerDetection]:
        """All known markers in the frame, each with its pose (camera frame).

        The region around the last detection is searched first. Without one, or when it misses,
        ``search_box`` (x0, y0, x1, y1) limits the search to where the tag is expected
        (vision.prediction), and an empty box means nowhere; by default the whole frame is searched.
        """
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        found: dict[int, np.ndarray] = {}
        if self.tracking:
            found = self._detect_in(gray, self._roi)
            self.stats["roi_hit" if found else "roi_miss"] += 1
        if not found and search_box is None:
            found = self._detect_in(gray, None)
            self.stats["full_frame"] += 1
        elif not found and search_box[2] > search_box[0] and search_box[3] > search_box[1]:
            found = self._detect_in(gray, search_box)
            self.stats["predicted_box"] += 1
        self._outer_of_nested(gray, found)
        detections = [self._pose(mid, c, gray.shape) for mid, c in found.items()]
        detections = [d for d in detections if d is not None]
        if detections:
            biggest = max(detections, key=lambda d: d.side_px)
            self._roi = self._box_around(biggest.corners_px, ROI_GROWTH, gray.shape)
        else:
            self._roi = None
        return detections

    def _pose(self, marker_id: int, corners: np.ndarray, shape) -> MarkerDetection | None:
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
        h, w = shape[:2]
        inside = bool(
            (img_pts[:, 0] >= EDGE_PX).all() and (img_pts[:, 1] >= EDGE_PX).all()
            and (img_pts[:, 0] <= w - 1 - EDGE_PX).all() and (img_pts[:, 1] <= h - 1 - EDGE_PX).all()
        )  # fmt: skip
        return MarkerDetection(marker_id, s, corners, tvec.ravel(), err, side, inside)


def best_detection(detections: list[MarkerDetection]) -> MarkerDetection | None:
    """The most precise of a frame's detections: the biggest fully visible marker, else the biggest."""
    if not detections:
        return None
    visible = [d for d in detections if d.fully_visible]
    return max(visible or detections, key=lambda d: d.side_px)
