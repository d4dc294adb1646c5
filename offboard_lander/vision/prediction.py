"""Where the tag should appear: the UGV's reported position projected into the image.

While the detector has no track, searching the whole frame is the expensive case (11 ms on a
textured 640x480 ground, against about 1 ms for a region around the tag). The UGV reports its
position, so the tag lies within the GPS error of it: project that disc into the image and search
only the part of the frame it covers, or nothing when the disc lies outside the view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .calibration import CameraCalibration
from .transform import CameraMount, VehiclePose, ned_from_body

CIRCLE_POINTS = 12
WHOLE_FRAME_FRACTION = 0.9  # a predicted box bigger than this share of the frame: search it all


@dataclass(frozen=True, slots=True)
class TagPrediction:
    """The tag is expected within ``radius_m`` of ``local_ned_m`` (the UAV's local NED frame)."""

    local_ned_m: tuple[float, float, float]
    radius_m: float


Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels, end exclusive)
WHOLE_FRAME: Box | None = None
OUT_OF_VIEW: Box = (0, 0, 0, 0)


def in_camera(points_ned_m: np.ndarray, pose: VehiclePose, mount: CameraMount) -> np.ndarray:
    """Local NED points (N, 3) in OpenCV's camera frame (x right, y down, z out of the lens)."""
    r_ned_body = ned_from_body(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    rel_body = (points_ned_m - np.asarray(pose.pos_ned_m)) @ r_ned_body  # R^T (p - x) per row
    return (rel_body - np.asarray(mount.offset_body_m)) @ mount.r_body_cam


def project_ned(
    points_ned_m: np.ndarray, pose: VehiclePose, mount: CameraMount, cal: CameraCalibration
) -> np.ndarray | None:
    """Pixel coordinates (N, 2) of local NED points, or None if any lies behind the lens."""
    cam = in_camera(points_ned_m, pose, mount)
    if (cam[:, 2] <= 0.05).any():
        return None
    return (cam[:, :2] / cam[:, 2:3]) @ cal.camera_matrix[:2, :2].T + cal.camera_matrix[:2, 2]


def _outside_the_view_cone(prediction: TagPrediction, pose, mount, cal) -> bool:
    """The whole disc lies further off the optical axis than the frame's corners reach."""
    v = in_camera(np.array([prediction.local_ned_m]), pose, mount)[0]
    dist = float(np.linalg.norm(v))
    if dist <= prediction.radius_m:
        return False  # the camera is inside the disc's sphere: it may be anywhere
    off_axis = math.acos(max(-1.0, min(1.0, v[2] / dist)))
    half_diagonal = math.atan(math.hypot(cal.width_px / 2, cal.height_px / 2) / cal.fx)
    return off_axis - math.asin(prediction.radius_m / dist) > half_diagonal


def search_box(
    prediction: TagPrediction, pose: VehiclePose, mount: CameraMount, cal: CameraCalibration
) -> Box | None:
    """The image region to search: a box, OUT_OF_VIEW (empty), or WHOLE_FRAME (None)."""
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)
    n, e, d = prediction.local_ned_m
    ring = np.column_stack(
        [n + prediction.radius_m * np.cos(a), e + prediction.radius_m * np.sin(a), np.full_like(a, d)]
    )
    uv = project_ned(ring, pose, mount, cal)
    if uv is None:  # part of the disc is behind the lens (a steep tilt, far away)
        return OUT_OF_VIEW if _outside_the_view_cone(prediction, pose, mount, cal) else WHOLE_FRAME
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
    x0, y0 = max(int(x0), 0), max(int(y0), 0)
    x1, y1 = min(int(x1), cal.width_px), min(int(y1), cal.height_px)
    if x1 <= x0 or y1 <= y0:
        return OUT_OF_VIEW
    if (x1 - x0) * (y1 - y0) > WHOLE_FRAME_FRACTION * cal.width_px * cal.height_px:
        return WHOLE_FRAME
    return x0, y0, x1, y1
