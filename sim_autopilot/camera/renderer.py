"""Render one downward-camera frame: the deck by homography into its region, over a prepared ground.

Only the deck's on-screen bounding box is warped; the rest of the frame is a window cut from a
pre-noised ground texture, so a frame costs well under a millisecond while the deck is small.
Noise is added from pre-drawn noise frames; motion blur is a line kernel along the deck's image
motion during the exposure. Frames are greyscale uint8 (what ArUco detection uses).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..world_file import CameraSpec
from .scene import GROUND_PX_PER_M, DeckTexture

# camera axes (OpenCV: x right, y down, z out of the lens) in the body frame (FRD), looking down:
# the image's right is the body's right, the image's up is the body's forward
R_BODY_FROM_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
NOISE_FRAMES = 8
NOISE_SHIFT_PX = 64


def intrinsics(spec: CameraSpec) -> np.ndarray:
    f = (spec.width_px / 2) / math.tan(math.radians(spec.hfov_deg) / 2)
    return np.array([[f, 0.0, spec.width_px / 2], [0.0, f, spec.height_px / 2], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class CameraPose:
    """Where the camera is (world NED, m) and how it is turned (camera -> NED rotation)."""

    pos_ned_m: np.ndarray
    r_ned_cam: np.ndarray


@dataclass(frozen=True, slots=True)
class DeckPose:
    north_m: float
    east_m: float
    down_m: float
    heading_rad: float


class Renderer:
    def __init__(self, spec: CameraSpec, deck: DeckTexture, ground: np.ndarray, rng: np.random.Generator):
        self.spec = spec
        self.k = intrinsics(spec)
        self.deck = deck
        self.rng = rng
        self._period = ground.shape[0]
        w, h = spec.width_px, spec.height_px
        sigma = spec.noise_sigma
        # NOISE_FRAMES frames of sensor noise, windows of one field at their own offsets (one draw
        # instead of eight: each frame's noise is i.i.d. per pixel, the frames shifted copies)
        noise: list[np.ndarray] = []
        if sigma:
            field = rng.standard_normal((h + NOISE_SHIFT_PX, w + NOISE_SHIFT_PX), dtype=np.float32) * sigma
            offsets = rng.integers(0, NOISE_SHIFT_PX + 1, (NOISE_FRAMES, 2)).tolist()
            noise = [field[dy : dy + h, dx : dx + w].astype(np.int16) for dy, dx in offsets]
        # each frame's noise as its positive and its negative part: added, then subtracted, both
        # saturating, they give exactly clip(image + noise, 0, 255), at a fraction of its cost
        self._last_noise = -1  # the noise frame of the last render
        self._noise_parts = [
            (np.clip(f, 0, 255).astype(np.uint8), np.clip(-f, 0, 255).astype(np.uint8)) for f in noise
        ]
        # the ground, tiled to hold any window of the image's size, and pre-noised: the frame's
        # background then costs one copy
        n = self._period
        g = _tiled(ground, n + h, n + w)
        if noise:
            g = cv2.add(g, _tiled(noise[0], n + h, n + w), dtype=cv2.CV_8U)  # saturated: 0..255
        self._ground_noisy = np.ascontiguousarray(g)

    def _plane_homography(self, cam: CameraPose, tex: DeckTexture, pose: DeckPose, ppm: float) -> np.ndarray:
        """Texture pixel (col, row, 1) -> image pixel (homogeneous), for a plate at ``pose``."""
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        fwd = np.array([c, s, 0.0])
        right = np.array([-s, c, 0.0])
        half_l, half_w = tex.length_m / 2, tex.width_m / 2
        origin = (
            np.array([pose.north_m, pose.east_m, pose.down_m]) + half_l * fwd - half_w * right
        )  # texture (0,0)
        a = right / ppm  # one column to the right
        b = -fwd / ppm  # one row towards the back
        r_cam_ned = cam.r_ned_cam.T
        m = np.column_stack([r_cam_ned @ a, r_cam_ned @ b, r_cam_ned @ (origin - cam.pos_ned_m)])
        return self.k @ m

    def _bbox(self, cam: CameraPose, tex: DeckTexture, pose: DeckPose) -> tuple[int, int, int, int] | None:
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        pts = []
        for f in (-1, 1):
            for r in (-1, 1):
                n = pose.north_m + c * f * tex.length_m / 2 - s * r * tex.width_m / 2
                e = pose.east_m + s * f * tex.length_m / 2 + c * r * tex.width_m / 2
                pts.append(cam.r_ned_cam.T @ (np.array([n, e, pose.down_m]) - cam.pos_ned_m))
        pts = np.array(pts)
        w, h = self.spec.width_px, self.spec.height_px
        if (pts[:, 2] <= 0.02).all():
            return None
        if (pts[:, 2] <= 0.02).any():  # the plate reaches behind the lens: render the whole frame
            return 0, 0, w, h
        uv = (self.k @ pts.T).T
        uv = uv[:, :2] / uv[:, 2:3]
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(y0), int(x1), int(y1)

    def background(self, cam: CameraPose) -> np.ndarray:
        """A window of the ground texture that slides as the camera moves (fixed scale)."""
        w, h = self.spec.width_px, self.spec.height_px
        x = int(cam.pos_ned_m[1] * GROUND_PX_PER_M) % self._period
        y = int(-cam.pos_ned_m[0] * GROUND_PX_PER_M) % self._period
        return self._ground_noisy[y : y + h, x : x + w].copy()

    def render(
        self,
        cam: CameraPose,
        deck: DeckPose,
        image_motion_px: tuple[float, float] = (0.0, 0.0),
        on_ground: Sequence[tuple[DeckTexture, DeckPose]] = (),
    ) -> np.ndarray:
        """The ground, the plates lying on it (``on_ground``: a false marker), then the deck."""
        img = self.background(cam)
        for tex, pose in on_ground:
            self._draw(img, cam, tex, pose, image_motion_px)
        self._draw(img, cam, self.deck, deck, image_motion_px)
        return img

    def _draw(
        self,
        img: np.ndarray,
        cam: CameraPose,
        tex: DeckTexture,
        pose: DeckPose,
        motion_px: tuple[float, float],
    ) -> None:
        """A plate into the image: warped, blurred by the motion, with the sensor's noise."""
        box = self._bbox(cam, tex, pose)
        if box is None:
            return
        x0, y0, x1, y1 = box
        depth = float(
            (cam.r_ned_cam.T @ (np.array([pose.north_m, pose.east_m, pose.down_m]) - cam.pos_ned_m))[2]
        )
        screen_ppm = self.k[0, 0] / max(depth, 0.05)
        level, ppm = tex.level_for(screen_ppm)
        h_img = self._plane_homography(cam, tex, pose, ppm)
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        roi = img[y0:y1, x0:x1].copy()  # contiguous, so OpenCV writes into it
        cv2.warpPerspective(
            level,
            shift @ h_img,
            (x1 - x0, y1 - y0),
            dst=roi,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
        if math.hypot(*motion_px) >= 1.0:
            roi = cv2.filter2D(roi, -1, _line_kernel(motion_px))
        if self._noise_parts:
            i = int(self.rng.integers(NOISE_FRAMES))
            if i == self._last_noise:  # a real sensor never gives the same noise twice running
                i = (i + 1) % NOISE_FRAMES
            self._last_noise = i
            up, down = self._noise_parts[i]
            roi = cv2.subtract(cv2.add(roi, up[y0:y1, x0:x1]), down[y0:y1, x0:x1])
        img[y0:y1, x0:x1] = roi

    def project(self, cam: CameraPose, point_ned_m: np.ndarray) -> tuple[float, float, float]:
        """(u, v, depth) of a world point."""
        p = cam.r_ned_cam.T @ (np.asarray(point_ned_m) - cam.pos_ned_m)
        uv = self.k @ p
        return float(uv[0] / uv[2]), float(uv[1] / uv[2]), float(p[2])


def _tiled(tile: np.ndarray, height: int, width: int) -> np.ndarray:
    """``tile`` repeated to cover height x width."""
    h, w = tile.shape
    return np.tile(tile, (math.ceil(height / h), math.ceil(width / w)))[:height, :width]


def _line_kernel(motion_px: tuple[float, float]) -> np.ndarray:
    length = max(math.ceil(math.hypot(*motion_px)), 1)
    size = 2 * length + 1
    k = np.zeros((size, size), np.float32)
    dx, dy = motion_px[0] / length / 2, motion_px[1] / length / 2
    for i in range(-length, length + 1):
        k[round(length + i * dy), round(length + i * dx)] = 1.0
    return k / k.sum()
