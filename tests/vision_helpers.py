"""Render-then-detect helpers: pose the UAV over the deck, capture a frame, see what the lander sees."""

from __future__ import annotations

import math

import numpy as np
from sim_helpers import world

from offboard_lander.trial import simulated_camera_calibration
from offboard_lander.vision.calibration import pinhole
from offboard_lander.vision.detector import MarkerDetector, best_detection
from offboard_lander.vision.markers import MarkerTable
from offboard_lander.vision.transform import CameraMount, TagObservation, VehiclePose, observe
from sim_autopilot.camera.camera import SimFrame
from sim_autopilot.camera.views import pose_uav, random_view  # noqa: F401 (re-exported for the tests)
from sim_autopilot.world import World
from sim_autopilot.world_file import IDEALISED


def camera_world(seed: int = 1, ideal: bool = True, **camera) -> World:
    """The UGV standing at the origin; the camera ideal (a pinhole, aligned, no distortion: for the
    conventions and the pipeline's own accuracy) unless ``ideal=False`` (the world's default camera)."""
    cam = {**IDEALISED["camera"], **camera} if ideal else camera
    return world(seed=seed, ugv={"motion": None, "start": {"north_m": 0.0}}, camera=cam)


def detector(roi: bool = True, w: World | None = None) -> MarkerDetector:
    """The lander's detector with a pinhole, or with ``w``'s camera's calibration (its lens as a
    careful calibration measures it, what a trial gives the lander)."""
    if w is None:
        return MarkerDetector(MarkerTable(), pinhole(), roi_tracking=roi)
    return MarkerDetector(MarkerTable(), simulated_camera_calibration(w), roi_tracking=roi)


def sight(det: MarkerDetector, frame: SimFrame, attitude: tuple[float, float, float], level: bool = False
          ) -> TagObservation | None:  # fmt: skip
    """What the lander computes from this frame, given the attitude it knows (or a level camera)."""
    best = best_detection(det.detect(frame.image))
    if best is None:
        return None
    roll, pitch, yaw = attitude
    if level:
        roll = pitch = 0.0
    pose = VehiclePose(frame.capture_time_s, roll, pitch, yaw, tuple(frame.truth.uav_pos_ned_m))
    return observe(best, pose, CameraMount(), frame.capture_time_s)


def horizontal_error_m(obs: TagObservation, frame: SimFrame) -> float:
    e = np.array(obs.rel_ned_m) - frame.truth.marker_rel_uav_ned_m
    return float(math.hypot(e[0], e[1]))
