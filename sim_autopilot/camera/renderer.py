"""Render one downward-camera frame: the deck by homography into its region, over the ground.

The ground is the ground texture seen through the camera's pose (one warp of the frame), or, with
``perspective_ground`` off, a window cut from a pre-noised texture that slides with the camera.
Only the deck's on-screen bounding box is rendered: by homography, or through the lens's
distortion (each distorted pixel's ideal pixel, from lens.py, then the homography) when it has one.
The ground is not distorted: a random texture looks the same either way. Noise is added from
pre-drawn noise frames; motion blur is a line kernel along the deck's image motion during the
exposure. Frames are greyscale uint8 (what ArUco detection uses).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..world_file import CameraSpec
from .lens import distort_px, true_calibration, undistort_map
from .scene import GROUND_PX_PER_M, DeckTexture

MIN_GROUND_VIEW = 0.3  # the optical axis this far down (cosine of its tilt) or more shows the ground

# camera axes (OpenCV: x right, y down, z out of the lens) in the body frame (FRD), looking down:
# the image's right is the body's right, the image's up is the body's forward
R_BODY_FROM_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
NOISE_FRAMES = 8
NOISE_SHIFT_PX = 64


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
        self.lens = true_calibration(spec)
        self.k = self.lens.camera_matrix
        self.distorted = bool(np.any(self.lens.distortion))
        if self.distorted:
            self._ideal_px, self._max_radius = undistort_map(self.lens)
            lo, hi = self._ideal_px.reshape(-1, 2).min(axis=0), self._ideal_px.reshape(-1, 2).max(axis=0)
            self._ideal_extent = (*lo.tolist(), *hi.tolist())  # what of the ideal image the frame shows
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
        # the ground for perspective: one period, clean (the noise is the sensor's, added per frame),
        # and at half resolution for when the camera is high
        self._ground_levels = (ground, cv2.pyrDown(ground))

    def _texture_homography(
        self, cam_pos_ned_m: np.ndarray, r_cam_ned: np.ndarray, origin_ned_m: np.ndarray, col: np.ndarray,
        row: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """Texture pixel (col, row, 1) -> image pixel (homogeneous), for a texture lying flat with
        its pixel (0, 0) at ``origin_ned_m`` and one column / one row the NED steps ``col`` / ``row``."""
        m = np.column_stack([r_cam_ned @ col, r_cam_ned @ row, r_cam_ned @ (origin_ned_m - cam_pos_ned_m)])
        return self.k @ m

    def _plane_homography(self, cam: CameraPose, tex: DeckTexture, pose: DeckPose, ppm: float) -> np.ndarray:
        """Texture pixel (col, row, 1) -> image pixel (homogeneous), for a plate at ``pose``."""
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        fwd = np.array([c, s, 0.0])
        right = np.array([-s, c, 0.0])
        half_l, half_w = tex.length_m / 2, tex.width_m / 2
        origin = (
            np.array([pose.north_m, pose.east_m, pose.down_m]) + half_l * fwd - half_w * right
        )  # texture (0,0)
        # one column to the right, one row towards the back
        return self._texture_homography(cam.pos_ned_m, cam.r_ned_cam.T, origin, right / ppm, -fwd / ppm)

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
        if self.distorted:
            return self._distorted_box(*uv.min(axis=0).tolist(), *uv.max(axis=0).tolist())
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(y0), int(x1), int(y1)

    def background(self, cam: CameraPose) -> np.ndarray:
        """The ground: in perspective (clean: the noise comes after), or a window of the pre-noised
        texture that slides as the camera moves (fixed scale)."""
        return (
            self._perspective_ground(cam) if self._ground_in_perspective(cam) else self._sliding_ground(cam)
        )

    def _ground_in_perspective(self, cam: CameraPose) -> bool:
        return self.spec.perspective_ground and cam.r_ned_cam[2, 2] >= MIN_GROUND_VIEW

    def _perspective_ground(self, cam: CameraPose) -> np.ndarray:
        """The ground plane (down = 0) through the camera: texture column = east, row = -north."""
        period_m = self._period / GROUND_PX_PER_M  # the texture repeats: move the camera into one period
        pos = cam.pos_ned_m.copy()
        pos[:2] = np.mod(pos[:2], period_m)
        height_m = max(-pos[2], 0.05)
        level = 0 if self.k[0, 0] / height_m >= GROUND_PX_PER_M / 2 else 1
        tex = self._ground_levels[level]
        ppm = GROUND_PX_PER_M / 2**level
        col, row = np.array([0.0, 1.0 / ppm, 0.0]), np.array([-1.0 / ppm, 0.0, 0.0])
        # rendered at half resolution, then doubled: the ground is a background of soft blobs (its
        # finest grain 2-4 texture pixels), and a full-size warp costs most of a frame
        w, h = self.spec.width_px, self.spec.height_px
        half = np.diag([0.5, 0.5, 1.0]) @ self._texture_homography(
            pos, cam.r_ned_cam.T, np.zeros(3), col, row
        )
        small = cv2.warpPerspective(
            tex, half, ((w + 1) // 2, (h + 1) // 2), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP
        )
        return cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST)

    def _sliding_ground(self, cam: CameraPose) -> np.ndarray:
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
        clean = self._ground_in_perspective(cam)
        for tex, pose in on_ground:
            self._draw(img, cam, tex, pose, image_motion_px, noise=not clean)
        self._draw(img, cam, self.deck, deck, image_motion_px, noise=not clean)
        if clean and self._noise_parts:  # the sensor's noise over the whole frame
            up, down = self._noise_parts[self._next_noise()]
            img = cv2.subtract(cv2.add(img, up), down)
        return img

    def _next_noise(self) -> int:
        i = int(self.rng.integers(NOISE_FRAMES))
        if i == self._last_noise:  # a real sensor never gives the same noise twice running
            i = (i + 1) % NOISE_FRAMES
        self._last_noise = i
        return i

    def _draw(
        self,
        img: np.ndarray,
        cam: CameraPose,
        tex: DeckTexture,
        pose: DeckPose,
        motion_px: tuple[float, float],
        noise: bool = True,
    ) -> None:
        """A plate into the image: warped (through the lens), blurred by the motion, with the
        sensor's noise unless it comes later."""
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
        roi = img[y0:y1, x0:x1].copy()  # contiguous, so OpenCV writes into it
        if self.distorted:  # each pixel's ideal pixel, then the texture's
            ideal = np.ascontiguousarray(self._ideal_px[y0:y1, x0:x1])
            at_tex = cv2.perspectiveTransform(ideal, np.linalg.inv(h_img))
            cv2.remap(level, at_tex, None, cv2.INTER_LINEAR, dst=roi, borderMode=cv2.BORDER_TRANSPARENT)
        else:
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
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
        if noise and self._noise_parts:
            up, down = self._noise_parts[self._next_noise()]
            roi = cv2.subtract(cv2.add(roi, up[y0:y1, x0:x1]), down[y0:y1, x0:x1])
        img[y0:y1, x0:x1] = roi

    def _distorted_box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[int, int, int, int] | None:
        """The region of the distorted image that shows the ideal image's box (x0, y0)-(x1, y1): its
        edges, clipped to what the frame shows of the ideal image, through the lens (the world
        file's lens is monotonic that far: world_file.py); None when the frame shows none of it."""
        w, h = self.spec.width_px, self.spec.height_px
        ex0, ey0, ex1, ey1 = self._ideal_extent
        x0, y0, x1, y1 = max(x0, ex0), max(y0, ey0), min(x1, ex1), min(y1, ey1)
        if x1 <= x0 or y1 <= y0:
            return None
        t = np.linspace(0.0, 1.0, 9)
        u = np.concatenate([x0 + (x1 - x0) * t, x0 + (x1 - x0) * t, np.full(9, x0), np.full(9, x1)])
        v = np.concatenate([np.full(9, y0), np.full(9, y1), y0 + (y1 - y0) * t, y0 + (y1 - y0) * t])
        ud, vd = distort_px(self.lens, u, v)
        bx0, by0 = max(math.floor(ud.min()) - 2, 0), max(math.floor(vd.min()) - 2, 0)
        bx1, by1 = min(math.ceil(ud.max()) + 2, w), min(math.ceil(vd.max()) + 2, h)
        if bx1 <= bx0 or by1 <= by0:
            return None
        return bx0, by0, bx1, by1

    def project(self, cam: CameraPose, point_ned_m: np.ndarray) -> tuple[float, float, float]:
        """(u, v, depth) of a world point: where it is in the (distorted) image; beyond what the
        frame shows, a pixel off the frame in its direction (twice the frame's half-diagonal out)."""
        p = cam.r_ned_cam.T @ (np.asarray(point_ned_m) - cam.pos_ned_m)
        uv = self.k @ p
        u, v = uv[0] / uv[2], uv[1] / uv[2]
        if self.distorted and p[2] > 0:
            if math.hypot(p[0] / p[2], p[1] / p[2]) > self._max_radius:
                cx, cy = self.k[0, 2], self.k[1, 2]
                out = 2 * math.hypot(self.spec.width_px, self.spec.height_px) / 2
                scale = out / max(math.hypot(u - cx, v - cy), 1e-9)
                return float(cx + (u - cx) * scale), float(cy + (v - cy) * scale), float(p[2])
            ud, vd = distort_px(self.lens, np.array([u]), np.array([v]))
            u, v = ud[0], vd[0]
        return float(u), float(v), float(p[2])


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
