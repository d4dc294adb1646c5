"""The downward camera bound to the world: when to capture, from where, and the truth of each frame."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..rotation import cross3
from .lens import Calibration, lander_calibration, misalignment
from .renderer import R_BODY_FROM_CAM, CameraPose, DeckPose, Renderer
from .scene import make_deck, make_ground, make_pad

MAX_BLUR_PX = 25.0
OCCLUDER_GREY = 96  # what covers the marker in an occlusion fault: a flat, mid-dark object

if TYPE_CHECKING:
    from ..world import World


@dataclass(frozen=True, slots=True)
class FrameTruth:
    """Ground truth at the instant of capture (world NED, m): for tests and benchmarks only."""

    uav_pos_ned_m: np.ndarray
    uav_rot_ned_body: np.ndarray
    camera_pos_ned_m: np.ndarray
    marker_ned_m: np.ndarray
    marker_rel_uav_ned_m: np.ndarray  # marker centre minus the UAV's reference point
    marker_px: tuple[float, float] | None  # where the marker centre is in the image (None: behind)


@dataclass(frozen=True, slots=True)
class SimFrame:
    seq: int
    capture_time_s: float  # simulation time = the UAV's boot time, like ATTITUDE.time_boot_ms
    image: np.ndarray | None  # greyscale uint8 (None in a snapshot not rendered yet)
    truth: FrameTruth
    latency_s: float  # capture -> out of the camera, this frame's (the world's latency and its jitter)


class DownwardCamera:
    """``imperfection_rng`` draws its mounting error, the lander's calibration and each frame's
    latency jitter (apart from ``rng``, the renderer's, so that ideal worlds render as before)."""

    def __init__(self, world: World, rng: np.random.Generator, imperfection_rng: np.random.Generator):
        self.world = world
        self.spec = world.config.camera
        self._imperfection_rng = imperfection_rng
        self.r_body_cam = misalignment(self.spec, imperfection_rng) @ R_BODY_FROM_CAM
        # what a careful calibration of this camera gives the lander (never used to render)
        self.lander_calibration: Calibration = lander_calibration(self.spec, imperfection_rng)
        u = world.config.ugv
        self.renderer = Renderer(self.spec, make_deck(u.shape, u.marker), make_ground(rng), rng)
        centred = {"nested": None, "offset_forward_m": 0.0, "offset_right_m": 0.0}  # a pad is all marker
        self.on_ground = [  # false markers, on the ground all flight
            (make_pad(u.marker.model_copy(update={"id": f.id, "size_m": f.size_m, **centred})),
             DeckPose(f.north_m, f.east_m, 0.0, 0.0))
            for f in world.config.faults
            if f.type == "false_marker"
        ]  # fmt: skip
        # truth for the report: per false marker, the frames that showed its centre, and the first one's time
        self.false_in_view = [{"in_view_frames": 0, "first_in_view_s": None} for _ in self.on_ground]
        self.mount_offset_m = np.array(self.spec.mount_offset_m)
        self.period_s = 1.0 / self.spec.rate_hz
        self._last_image: np.ndarray | None = None  # what a frozen camera sends again
        self._next_s = 0.0
        self._last_out_s = -math.inf  # when the last frame left the camera
        self._last_capture_s = -math.inf
        self.seq = 0

    def due(self, t_s: float) -> bool:
        """True once per camera period (on the tick at or after each multiple of the period)."""
        if t_s + 1e-9 < self._next_s:
            return False
        self._next_s += self.period_s * max(1, math.floor((t_s - self._next_s) / self.period_s) + 1)
        return not self.world.faults.active("camera_drop", t_s)  # a dropped stream: no frame at all

    def pose(self) -> CameraPose:
        tr = self.world.uav_body.truth
        return CameraPose(tr.pos_ned_m + tr.rot @ self.mount_offset_m, tr.rot @ self.r_body_cam)

    def capture(self) -> SimFrame:
        """A frame of the world as it is now."""
        frame, render = self.snapshot()
        return replace(frame, image=render())

    def snapshot(self) -> tuple[SimFrame, Callable[[], np.ndarray]]:
        """The world as the camera sees it now, and the rendering of it to call later (possibly on
        another thread: it reads only the snapshot; one rendering at a time)."""
        w = self.world
        tr = w.uav_body.truth
        b = w.ugv_body
        cam = self.pose()
        deck = DeckPose(b.north_m, b.east_m, -b.shape.height_m, b.heading_rad)
        marker = np.array(w.marker_ned_m())
        u, v, depth = self.renderer.project(cam, marker)
        motion = self._image_motion_px(cam, marker, depth)
        faults = w.faults
        black = faults.active("camera_black", w.time_s)
        frozen = faults.active("camera_freeze", w.time_s) and self._last_image is not None
        covered = max((f.fraction for f in faults.active("occlusion", w.time_s)), default=0.0)
        cover_box = self._marker_box_px(cam, covered) if covered else None
        if not (black or frozen):
            self._count_false_in_view(cam, w.time_s)

        def render() -> np.ndarray:
            if black:
                return np.zeros((self.spec.height_px, self.spec.width_px), np.uint8)
            if frozen:
                return self._last_image.copy()  # the same image again, its stamp fresh
            image = self.renderer.render(cam, deck, motion, self.on_ground)
            if cover_box is not None:
                x0, y0, x1, y1 = cover_box
                image[y0:y1, x0:x1] = OCCLUDER_GREY
            self._last_image = image
            return image

        truth = FrameTruth(
            uav_pos_ned_m=tr.pos_ned_m.copy(),
            uav_rot_ned_body=tr.rot.copy(),
            camera_pos_ned_m=cam.pos_ned_m,
            marker_ned_m=marker,
            marker_rel_uav_ned_m=marker - tr.pos_ned_m,
            marker_px=(u, v) if depth > 0 else None,
        )
        self.seq += 1
        return SimFrame(self.seq, w.uav_boot_time_s, None, truth, self._latency_s(w.uav_boot_time_s)), render

    def _latency_s(self, capture_s: float) -> float:
        """This frame's latency: the world's, jittering, never out before the frame before it (by at
        most a frame period more; a capture clock that steps back starts over)."""
        jitter = self.spec.latency_jitter_s
        latency = self.spec.latency_s
        if jitter:
            latency = max(latency + jitter * float(self._imperfection_rng.standard_normal()), 0.0)
        if capture_s < self._last_capture_s:
            self._last_out_s = -math.inf
        latency = max(latency, min(self._last_out_s - capture_s, latency + self.period_s))
        self._last_capture_s, self._last_out_s = capture_s, capture_s + latency
        return latency

    def _count_false_in_view(self, cam: CameraPose, t_s: float) -> None:
        for (_, pose), seen in zip(self.on_ground, self.false_in_view, strict=True):
            u, v, depth = self.renderer.project(cam, np.array((pose.north_m, pose.east_m, pose.down_m)))
            if depth > 0 and 0 <= u < self.spec.width_px and 0 <= v < self.spec.height_px:
                seen["in_view_frames"] += 1
                if seen["first_in_view_s"] is None:
                    seen["first_in_view_s"] = round(t_s, 3)

    def _marker_box_px(self, cam: CameraPose, fraction: float) -> tuple[int, int, int, int] | None:
        """The left ``fraction`` of the marker's on-screen box (x0, y0, x1, y1), clipped to the image;
        None when the marker is behind the lens."""
        w = self.world
        b = w.ugv_body
        m = w.config.ugv.marker
        half = m.size_m / 2
        corners = [
            (*b.deck_point_ned(m.offset_forward_m + f * half, m.offset_right_m + r * half), -b.shape.height_m)
            for f, r in ((1, 1), (1, -1), (-1, 1), (-1, -1))
        ]
        uvd = [self.renderer.project(cam, np.array(c)) for c in corners]
        if any(d <= 0.05 for _, _, d in uvd):
            return None
        us, vs = [u for u, _, _ in uvd], [v for _, v, _ in uvd]
        x0, x1 = min(us), max(us)
        box = (math.floor(x0), math.floor(min(vs)), math.ceil(x0 + fraction * (x1 - x0)), math.ceil(max(vs)))
        wd, ht = self.spec.width_px, self.spec.height_px
        return max(box[0], 0), max(box[1], 0), min(box[2], wd), min(box[3], ht)

    def _image_motion_px(self, cam: CameraPose, marker: np.ndarray, depth: float) -> tuple[float, float]:
        """How far the marker's image moves during the exposure (from the relative velocity and rates)."""
        exposure = self.spec.exposure_s
        if exposure <= 0 or depth <= 0.05:
            return 0.0, 0.0
        tr = self.world.uav_body.truth
        rel_vel = np.array(self.world.ugv_body.vel_ned_m_s) - tr.vel_ned_m_s
        omega_ned = tr.rot @ tr.rate_body_rad_s
        rel = marker - cam.pos_ned_m
        # the point's velocity in the camera frame: translation plus the camera's own rotation
        v_ned = rel_vel - cross3(omega_ned, rel)
        p_cam = cam.r_ned_cam.T @ rel
        v_cam = cam.r_ned_cam.T @ v_ned
        f = self.renderer.k[0, 0]
        du = f * (v_cam[0] * p_cam[2] - p_cam[0] * v_cam[2]) / p_cam[2] ** 2
        dv = f * (v_cam[1] * p_cam[2] - p_cam[1] * v_cam[2]) / p_cam[2] ** 2
        mu, mv = du * exposure, dv * exposure
        n = math.hypot(mu, mv)
        if n > MAX_BLUR_PX:  # a marker grazing the lens or far off-screen: bounded, not absurd
            mu, mv = mu * MAX_BLUR_PX / n, mv * MAX_BLUR_PX / n
        return float(mu), float(mv)
