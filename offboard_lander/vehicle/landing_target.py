"""A tag sighting as MAVLink's LANDING_TARGET, the way PX4 reads it.

PX4's receiver (src/modules/mavlink/mavlink_receiver.cpp, handle_message_landing_target) takes two
forms, and the mission chooses (``landing.target_form``):

- ``local_ned``: ``position_valid`` 1, MAV_FRAME_LOCAL_NED (any other frame is refused): x, y, z
  become ``landing_target_pose``'s absolute position at once, precision landing's target, with no
  filter. The tag's centre in PX4's own local frame, as the app measured it.
- ``angular``: ``position_valid`` 0: ``angle_x``/``angle_y`` are copied into an ``irlock_report``
  that PX4's landing_target_estimator filters (src/modules/landing_target_estimator/). It reads
  them as the *tangents* of the target's offset in its sensor frame, which LTEST_SENS_ROT's default
  (2, yaw 90 degrees) puts as a downward camera whose image top faces forward: x to the right of
  the image, y down it. So the app sends tan, not the angle MAVLink's text names: at 20 degrees
  off the axis an angle would put the target 4 % short. PX4 scales them by its own distance sensor
  (no range sensor, no estimate), so ``distance`` is informative only.

Either form carries the marker's id (``target_num``), its angular size and the capture time on the
app's clock (``time_usec``; PX4 uses it only once its timesync with the link's peer has converged:
MAVSDK 4 does not answer PX4's TIMESYNC, so PX4 stamps the target on receipt).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from ..vision.transform import TagObservation, VehiclePose, ned_from_body

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 3
# LTEST_SENS_ROT 2 (yaw 90 degrees): the sensor's axes in body FRD (src/lib/conversion/rotation.h)
R_BODY_FROM_SENSOR = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class TargetForm(enum.StrEnum):
    LOCAL_NED = "local_ned"
    ANGULAR = "angular"


@dataclass(frozen=True, slots=True)
class LandingTarget:
    """The LANDING_TARGET fields the app fills (MAVLink common.xml, message 149)."""

    time_usec: int
    target_num: int
    frame: int
    angle_x: float  # tan of the offset along the sensor's x (see the module's note)
    angle_y: float
    distance_m: float
    size_x_rad: float
    size_y_rad: float
    x_m: float
    y_m: float
    z_m: float
    position_valid: int

    def fields(self) -> dict:
        """The message's fields by MAVLink's names (MAVSDK's MavlinkDirect, pymavlink); it has no
        target system: PX4 takes one from any peer on the link."""
        return {
            "time_usec": self.time_usec, "target_num": self.target_num, "frame": self.frame,
            "angle_x": self.angle_x, "angle_y": self.angle_y, "distance": self.distance_m,
            "size_x": self.size_x_rad, "size_y": self.size_y_rad,
            "x": self.x_m, "y": self.y_m, "z": self.z_m, "q": [1.0, 0.0, 0.0, 0.0],
            "type": LANDING_TARGET_TYPE_VISION_FIDUCIAL, "position_valid": self.position_valid,
        }  # fmt: skip


def landing_target(
    obs: TagObservation,
    pose: VehiclePose,
    form: TargetForm,
    marker_size_m: float,
    camera_offset_body_m,
    rest_height_m: float = 0.0,
) -> LandingTarget | None:
    """``obs`` as LANDING_TARGET in ``form``. ``pose``: the UAV's attitude as PX4 will rotate the
    angles (its latest); the ray is the camera's (``obs`` is measured from the UAV's reference
    point, the camera sits ``camera_offset_body_m`` from it: PX4's LTEST_SENS_POS_*). The local
    form's z is where the reference point stands on the deck (``rest_height_m`` over the tag), so
    that PX4's height over the target is 0 at contact (its FinalApproach needs it under
    PLD_FAPPR_ALT). None: the tag is not below the sensor's plane, or a value is not finite."""
    if not all(math.isfinite(v) for v in (*obs.rel_ned_m, *obs.local_ned_m, pose.roll_rad, pose.pitch_rad)):
        return None
    r = ned_from_body(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    ray_body = r.T @ np.asarray(obs.rel_ned_m) - np.asarray(camera_offset_body_m)
    ray_sensor = R_BODY_FROM_SENSOR.T @ ray_body
    if ray_sensor[2] <= 1e-6:
        return None
    distance_m = float(np.linalg.norm(ray_sensor))
    size_rad = 2.0 * math.atan2(marker_size_m / 2.0, distance_m)
    local = form is TargetForm.LOCAL_NED
    n, e, d = obs.local_ned_m
    x, y, z = (n, e, d - rest_height_m) if local else (0.0, 0.0, 0.0)
    return LandingTarget(
        time_usec=round(obs.capture_time_s * 1e6),
        target_num=obs.marker_id,
        frame=MAV_FRAME_LOCAL_NED if local else MAV_FRAME_BODY_FRD,
        angle_x=float(ray_sensor[0] / ray_sensor[2]),
        angle_y=float(ray_sensor[1] / ray_sensor[2]),
        distance_m=distance_m,
        size_x_rad=size_rad,
        size_y_rad=size_rad,
        x_m=float(x),
        y_m=float(y),
        z_m=float(z),
        position_valid=int(local),
    )
