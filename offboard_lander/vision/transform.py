"""Camera -> body -> NED, with the vehicle's attitude at the frame's capture time (paper, eq. 1).

x_tag^NED = R_body^NED(t_capture) (R_cam^body x_tag^cam + x_cam^body) + x_uav^NED(t_capture)

Unlike the paper, R_body^NED is not fixed: it is interpolated from the 100 Hz attitude at the
instant the frame was exposed, so a tilted vehicle still sees the tag where it is.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .detector import MarkerDetection

# a downward camera, image up = body forward: OpenCV camera axes expressed in body FRD
R_BODY_FROM_CAM_DOWN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
MAX_EXTRAPOLATION_S = 0.05


@dataclass(frozen=True)
class CameraMount:
    """How the camera sits on the vehicle: its rotation and its offset (body FRD, m)."""

    r_body_cam: np.ndarray = field(default_factory=lambda: R_BODY_FROM_CAM_DOWN.copy())  # noqa: PLW0108 (the constant as it is when made)
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, -0.10)


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """The vehicle's attitude (rad) and local NED position (m) at ``t_s``."""

    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    pos_ned_m: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class TagObservation:
    """One sighting of the landing tag, stamped with the frame's capture time."""

    capture_time_s: float
    marker_id: int
    rel_ned_m: tuple[float, float, float]  # tag centre minus the UAV's reference point, NED
    local_ned_m: tuple[float, float, float]  # tag centre in the UAV's local NED frame
    reprojection_error_px: float
    side_px: float

    @property
    def horizontal_distance_m(self) -> float:
        return math.hypot(self.rel_ned_m[0], self.rel_ned_m[1])


def ned_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _lerp_angle(a: float, b: float, f: float) -> float:
    d = (b - a + math.pi) % (2 * math.pi) - math.pi
    return a + f * d


class PoseHistory:
    """The last few seconds of vehicle poses, interpolated at any instant inside them."""

    def __init__(self, horizon_s: float = 3.0):
        self.horizon_s = horizon_s
        self._t: deque[float] = deque()
        self._poses: deque[VehiclePose] = deque()

    def add(self, pose: VehiclePose) -> None:
        if self._t and pose.t_s <= self._t[-1]:
            return  # out of order or repeated: keep the stream monotonic
        self._t.append(pose.t_s)
        self._poses.append(pose)
        while self._t and self._t[0] < pose.t_s - self.horizon_s:
            self._t.popleft()
            self._poses.popleft()

    def latest(self) -> VehiclePose | None:
        return self._poses[-1] if self._poses else None

    def at(self, t_s: float) -> VehiclePose | None:
        """The pose at ``t_s`` (linear, yaw on the circle); None when ``t_s`` is outside the history."""
        if not self._t or t_s < self._t[0] - MAX_EXTRAPOLATION_S or t_s > self._t[-1] + MAX_EXTRAPOLATION_S:
            return None
        i = bisect.bisect_left(self._t, t_s)
        if i <= 0:
            return self._poses[0]
        if i >= len(self._t):
            return self._poses[-1]
        a, b = self._poses[i - 1], self._poses[i]
        f = (t_s - a.t_s) / (b.t_s - a.t_s)
        pos = tuple(pa + f * (pb - pa) for pa, pb in zip(a.pos_ned_m, b.pos_ned_m, strict=True))
        return VehiclePose(
            t_s,
            _lerp_angle(a.roll_rad, b.roll_rad, f),
            _lerp_angle(a.pitch_rad, b.pitch_rad, f),
            _lerp_angle(a.yaw_rad, b.yaw_rad, f),
            pos,
        )


def observe(
    detection: MarkerDetection, pose: VehiclePose, mount: CameraMount, capture_time_s: float
) -> TagObservation:
    """A detection in the camera frame -> the tag relative to the UAV and in local NED."""
    r = ned_from_body(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    rel = r @ (mount.r_body_cam @ detection.tag_in_camera_m + np.asarray(mount.offset_body_m))
    local = rel + np.asarray(pose.pos_ned_m)
    return TagObservation(
        capture_time_s=capture_time_s,
        marker_id=detection.marker_id,
        rel_ned_m=tuple(float(v) for v in rel),
        local_ned_m=tuple(float(v) for v in local),
        reprojection_error_px=detection.reprojection_error_px,
        side_px=detection.side_px,
    )
