"""The vision pipeline a mission describes: its camera's geometry (or calibration file) and its
marker table. ``fly`` and ``trial`` both build it from here, so a trial checks the mission's camera
settings too."""

from __future__ import annotations

from collections.abc import Callable

from ..vision.calibration import CameraCalibration, load_calibration, pinhole
from ..vision.detector import MarkerDetector
from ..vision.markers import MarkerTable
from ..vision.pipeline import VisionPipeline
from ..vision.transform import CameraMount, PoseHistory
from .schema import Mission


def vision_pipeline(
    m: Mission,
    in_thread: bool = True,
    default_calibration: CameraCalibration | None = None,
    detect_time_s: Callable[[int], float] | None = None,
) -> VisionPipeline:
    """``in_thread=False`` and ``detect_time_s`` for virtual time (VisionPipeline). Without a
    calibration file in the mission, ``default_calibration`` (a trial's: the simulated camera's),
    else a pinhole of the mission's camera geometry."""
    cam, mk = m.uav.camera, m.marker
    if cam.calibration:
        cal = load_calibration(cam.calibration)
    else:
        cal = default_calibration or pinhole(cam.width_px, cam.height_px, cam.hfov_deg)
    sizes = {mk.id: mk.size_m} | ({mk.nested.id: mk.nested.size_m} if mk.nested else {})
    table = MarkerTable(mk.dictionary, sizes, {mk.nested.id: mk.id} if mk.nested else {})
    return VisionPipeline(
        MarkerDetector(table, cal),
        CameraMount(offset_body_m=cam.mount_offset_m),
        PoseHistory(),
        in_thread,
        detect_time_s=detect_time_s,
    )
