"""LANDING_TARGET as the app encodes it, read back the way PX4 parses it.

PX4's parser semantics: src/modules/mavlink/mavlink_receiver.cpp (handle_message_landing_target),
src/modules/landing_target_estimator/LandingTargetEstimator.cpp (the angular form's geometry), as
ported in sim_autopilot (mavlink/endpoint.py, landing_target_estimator.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard_lander.vehicle.landing_target import (
    MAV_FRAME_LOCAL_NED,
    TargetForm,
    landing_target,
)
from offboard_lander.vision.transform import TagObservation, VehiclePose, ned_from_body
from sim_autopilot.landing_target_estimator import IrlockReport, LandingTargetEstimator
from sim_autopilot.params import Params

CAMERA_OFFSET_M = (0.05, 0.0, -0.10)


def _sighting(pose: VehiclePose, tag_ned_m, t_s: float = 12.345678) -> TagObservation:
    rel = tuple(np.asarray(tag_ned_m) - np.asarray(pose.pos_ned_m))
    return TagObservation(t_s, 16, rel, tuple(float(v) for v in tag_ned_m), 0.3, 40.0)


def test_local_ned_form_carries_the_tag_in_px4s_local_frame_and_the_capture_time():
    pose = VehiclePose(12.3, 0.02, -0.01, 0.7, (3.0, -2.0, -6.0))
    obs = _sighting(pose, (4.0, -1.5, -0.4))
    t = landing_target(obs, pose, TargetForm.LOCAL_NED, 0.4, CAMERA_OFFSET_M)
    assert (t.position_valid, t.frame) == (1, MAV_FRAME_LOCAL_NED)  # the only frame PX4 takes with a position
    assert (t.x_m, t.y_m, t.z_m) == pytest.approx((4.0, -1.5, -0.4))
    raised = landing_target(obs, pose, TargetForm.LOCAL_NED, 0.4, CAMERA_OFFSET_M, rest_height_m=0.15)
    assert raised.z_m == pytest.approx(-0.55)  # the reference point's height at contact
    assert t.time_usec == 12_345_678
    assert t.target_num == 16


def _camera_ray_ned(pose: VehiclePose, tag_ned_m) -> np.ndarray:
    r = ned_from_body(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    camera_ned = np.asarray(pose.pos_ned_m) + r @ np.asarray(CAMERA_OFFSET_M)
    return np.asarray(tag_ned_m) - camera_ned


@pytest.mark.parametrize(
    "attitude",
    [(0.0, 0.0, 0.0), (0.0, 0.0, 1.9), (0.15, -0.1, -2.5), (-0.2, 0.25, 0.6)],
)
def test_angular_form_is_what_px4s_estimator_turns_back_into_the_tags_offset(attitude):
    """PX4 reads angle_x/angle_y as tangents in its sensor frame (LTEST_SENS_ROT 2), rotates them by
    its attitude and scales them to its distance sensor: it must find the tag where it is."""
    pose = VehiclePose(5.0, *attitude, (1.0, 2.0, -5.0))
    tag = (2.2, 1.4, 0.0)
    t = landing_target(_sighting(pose, tag), pose, TargetForm.ANGULAR, 0.4, CAMERA_OFFSET_M)
    assert t.position_valid == 0  # the irlock_report path
    ray = _camera_ray_ned(pose, tag)
    lte = LandingTargetEstimator(Params())
    r_ned_body = ned_from_body(*attitude)
    measured = lte._measure(IrlockReport(5.0, t.angle_x, t.angle_y), r_ned_body, float(ray[2]))
    assert measured is not None
    assert measured[:2] == pytest.approx(tuple(ray[:2]), abs=1e-9)
    assert t.distance_m == pytest.approx(float(np.linalg.norm(ray)))
    assert t.size_x_rad == pytest.approx(2 * math.atan(0.2 / t.distance_m))


def test_angular_form_sends_tangents_not_angles():
    """Level, yaw 0: the tag 2 m ahead, 1 m right, 4 m below the camera: tan 1/4 right, 2/4 up the image."""
    pose = VehiclePose(0.0, 0.0, 0.0, 0.0, (0.0, 0.0, -4.0))
    tag = (2.05, 1.0, -0.1)  # the camera sits at (0.05, 0, -4.1)
    t = landing_target(_sighting(pose, tag), pose, TargetForm.ANGULAR, 0.4, CAMERA_OFFSET_M)
    assert (t.angle_x, t.angle_y) == pytest.approx((0.25, -0.5))
    assert (t.angle_x, t.angle_y) != pytest.approx((math.atan(0.25), math.atan(-0.5)), abs=1e-3)


def test_a_tag_not_below_the_camera_is_not_sent():
    pose = VehiclePose(0.0, 0.0, 0.0, 0.0, (0.0, 0.0, -4.0))
    above = _sighting(pose, (1.0, 0.0, -5.0))
    assert landing_target(above, pose, TargetForm.ANGULAR, 0.4, CAMERA_OFFSET_M) is None


def test_the_fields_are_mavlinks_and_survive_the_wire():
    pose = VehiclePose(1.0, 0.05, 0.0, 0.3, (0.0, 0.0, -3.0))
    t = landing_target(_sighting(pose, (0.5, 0.2, 0.0)), pose, TargetForm.LOCAL_NED, 0.4, CAMERA_OFFSET_M)
    fields = t.fields()
    assert set(fields) == set(mavlink.MAVLink_landing_target_message.fieldnames)
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
    raw = mavlink.MAVLink_landing_target_message(**fields).pack(mav)
    back = mavlink.MAVLink(None).decode(bytearray(raw))
    assert back.position_valid == 1 and back.frame == MAV_FRAME_LOCAL_NED
    assert (back.x, back.y, back.z) == pytest.approx((0.5, 0.2, 0.0), abs=1e-6)
    assert back.time_usec == t.time_usec and back.target_num == 16
