"""The camera's lens and what is known of it: the true intrinsics and distortion (OpenCV's model),
the mounting misalignment, and the calibration a lander would be given (the truth, off by what a
careful checkerboard calibration leaves), drawn per seed.

The distortion is rendered by a map from each pixel of the distorted image to the ideal pinhole
image's pixel it shows (``undistort_map``), computed once per camera.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import SimError
from ..rotation import euler_to_matrix
from ..world_file import CameraSpec


def intrinsics(spec: CameraSpec) -> np.ndarray:
    """The true camera matrix: square pixels, the principal point at the centre, fx from hfov_deg."""
    f = (spec.width_px / 2) / math.tan(math.radians(spec.hfov_deg) / 2)
    return np.array([[f, 0.0, spec.width_px / 2], [0.0, f, spec.height_px / 2], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Calibration:
    """A camera matrix and OpenCV distortion coefficients (k1, k2, p1, p2, k3) for an image size."""

    width_px: int
    height_px: int
    camera_matrix: np.ndarray
    distortion: np.ndarray

    def save(self, path: str | Path) -> None:
        """As OpenCV's calibration file (FileStorage YAML: what ``fly``'s ``calibration`` loads)."""
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        except cv2.error:
            fs = None
        if fs is None or not fs.isOpened():
            raise SimError(f"{path}: cannot be written")
        fs.write("image_width", self.width_px)
        fs.write("image_height", self.height_px)
        fs.write("camera_matrix", self.camera_matrix)
        fs.write("distortion_coefficients", self.distortion.reshape(1, -1))
        fs.release()


def true_calibration(spec: CameraSpec) -> Calibration:
    return Calibration(spec.width_px, spec.height_px, intrinsics(spec), np.array(spec.distortion, float))


def lander_calibration(spec: CameraSpec, rng: np.random.Generator) -> Calibration:
    """The calibration the lander is given: the truth, off by ``calibration_error`` (drawn from
    ``rng``: focal length, principal point, distortion residuals)."""
    truth = true_calibration(spec)
    e = spec.calibration_error
    draws = rng.standard_normal(8)  # always drawn, so the streams after do not depend on ``enabled``
    if not e.enabled:
        return truth
    k = truth.camera_matrix.copy()
    scale = 1.0 + e.focal_sigma * draws[0]
    k[0, 0] *= scale
    k[1, 1] *= scale
    k[0, 2] += e.principal_point_sigma_px * draws[1]
    k[1, 2] += e.principal_point_sigma_px * draws[2]
    dist = truth.distortion + np.array(e.distortion_sigma) * draws[3:8]
    return Calibration(spec.width_px, spec.height_px, k, dist)


def misalignment(spec: CameraSpec, rng: np.random.Generator) -> np.ndarray:
    """The camera's mounting error as a rotation in the body frame (roll, pitch, yaw each drawn with
    ``misalignment_sigma_deg``)."""
    roll, pitch, yaw = (math.radians(spec.misalignment_sigma_deg) * d for d in rng.standard_normal(3))
    return np.array(euler_to_matrix(roll, pitch, yaw))


def distort_px(cal: Calibration, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ideal pinhole pixels (u, v) -> where the lens puts them (OpenCV's model)."""
    k, (k1, k2, p1, p2, k3) = cal.camera_matrix, cal.distortion.tolist()
    x, y = (u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]


@functools.cache
def _undistort_map(width: int, height: int, k: tuple, dist: tuple) -> tuple[np.ndarray, float]:
    cal = Calibration(width, height, np.array(k).reshape(3, 3), np.array(dist))
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
    k_mat = cal.camera_matrix
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4's name for it
        ideal = cv2.undistortPointsIter(pts, k_mat, cal.distortion, None, k_mat, criteria)
    else:  # OpenCV 5: one function
        ideal = cv2.undistortPoints(pts, k_mat, cal.distortion, None, None, k_mat, criteria)
    ideal = ideal.reshape(height, width, 2).astype(np.float32)
    ideal.setflags(write=False)
    # how far from the principal point (normalised) the frame reaches in the ideal image
    n = (ideal - np.array([k[2], k[5]], np.float32)) / np.array([k[0], k[4]], np.float32)
    return ideal, float(np.sqrt((n**2).sum(axis=2)).max())


def undistort_map(cal: Calibration) -> tuple[np.ndarray, float]:
    """(height, width, 2) float32: each distorted pixel's ideal pinhole pixel; and the largest
    normalised radius the frame shows (beyond it the distortion polynomial is not used)."""
    return _undistort_map(
        cal.width_px, cal.height_px, tuple(cal.camera_matrix.ravel().tolist()), tuple(cal.distortion.tolist())
    )
