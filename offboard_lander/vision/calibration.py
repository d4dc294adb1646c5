"""Camera intrinsics and distortion, from an OpenCV calibration file or the simulator's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import VisionError


@dataclass(frozen=True)
class CameraCalibration:
    width_px: int
    height_px: int
    camera_matrix: np.ndarray  # 3x3
    distortion: np.ndarray  # OpenCV's (k1, k2, p1, p2[, k3 ...])

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])


def pinhole(width_px: int = 640, height_px: int = 480, hfov_deg: float = 82.0) -> CameraCalibration:
    """An ideal pinhole camera: the simulator's default is 640x480, 82 deg (fx = fy = 368.1 px)."""
    f = (width_px / 2) / math.tan(math.radians(hfov_deg) / 2)
    k = np.array([[f, 0.0, width_px / 2], [0.0, f, height_px / 2], [0.0, 0.0, 1.0]])
    return CameraCalibration(width_px, height_px, k, np.zeros(5))


def load_calibration(path: str | Path) -> CameraCalibration:
    """Read OpenCV's calibration YAML/XML (camera_matrix, distortion_coefficients, image_width/height)."""
    p = Path(path)
    if not p.is_file():
        raise VisionError(f"{p}: no such calibration file")
    try:  # OpenCV raises cv2.error, or SystemError wrapping it, on malformed files
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        try:
            if not fs.isOpened():
                raise VisionError(f"{p}: cannot be read as an OpenCV FileStorage file")
            k = fs.getNode("camera_matrix").mat()
            dist = fs.getNode("distortion_coefficients").mat()
            width = int(fs.getNode("image_width").real() or 0)
            height = int(fs.getNode("image_height").real() or 0)
        finally:
            fs.release()
    except (cv2.error, SystemError) as err:
        raise VisionError(f"{p}: not an OpenCV calibration file ({str(err).strip()[:120]})") from None
    if k is None or k.shape != (3, 3):
        raise VisionError(f"{p}: camera_matrix must be a 3x3 matrix")
    if dist is None:
        dist = np.zeros(5)
    if width <= 0 or height <= 0:
        raise VisionError(f"{p}: image_width and image_height must be positive integers")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise VisionError(f"{p}: camera_matrix focal lengths must be positive")
    return CameraCalibration(width, height, k.astype(float), dist.astype(float).ravel())


def save_calibration(cal: CameraCalibration, path: str | Path) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", cal.width_px)
    fs.write("image_height", cal.height_px)
    fs.write("camera_matrix", cal.camera_matrix)
    fs.write("distortion_coefficients", cal.distortion.reshape(1, -1))
    fs.release()
