"""The frame conventions, checked against a reference that shares no code with the lander or the
simulator: rotations built from OpenCV's Rodrigues (``cv2.Rodrigues``), pixels from OpenCV's
``projectPoints`` and its ArUco detector, and pinned examples worked out by hand from the documented
conventions: NED world, FRD body, Euler angles ZYX (yaw about down, then pitch, then roll: PX4's
`src/lib/matrix/matrix/Euler.hpp`, MAVLink's ATTITUDE), a downward camera whose image top is the
nose (OpenCV camera axes: x right, y down, z out of the lens).

The lander's camera -> body -> NED transform (offboard_lander/vision/transform.py) and the
simulator's camera pose and renderer (sim_autopilot/camera/) are each checked; a sign error in either
copy fails (the last tests make one and see it caught)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from vision_helpers import camera_world, pose_uav

import offboard_lander.vision.transform as lander_transform
import sim_autopilot.camera.camera as sim_camera
from offboard_lander.vision.calibration import pinhole
from offboard_lander.vision.detector import MarkerDetection
from offboard_lander.vision.prediction import project_ned
from offboard_lander.vision.transform import CameraMount, VehiclePose, observe
from sim_autopilot.rotation import euler_to_matrix, matrix_to_euler, matrix_to_quaternion

HEIGHT_M = 5.0
TOL_PX = 0.5  # the detector on a rendered 0.4 m marker at 5 m: 0.12-0.26 px off the projection
TOL_M = 1e-9


def camera_matrix(spec) -> np.ndarray:
    """The pinhole of a camera given as width, height and horizontal field of view, from its
    definition: f = (width / 2) / tan(hfov / 2), the principal point at the image centre."""
    f = (spec.width_px / 2) / math.tan(math.radians(spec.hfov_deg) / 2)
    return np.array([[f, 0.0, spec.width_px / 2], [0.0, f, spec.height_px / 2], [0.0, 0.0, 1.0]])


def test_the_default_camera_matrix_is_pinned():
    """640 x 480 px, 82 deg across: f = 320 / tan(41 deg) = 368.12 px, the centre (320, 240)."""
    k = camera_matrix(camera_world().config.camera)
    assert np.allclose(k, [[368.118, 0, 320], [0, 368.118, 240], [0, 0, 1]], atol=1e-3)


def axis_rotation(axis: int, angle_rad: float) -> np.ndarray:
    """A right-handed rotation by ``angle_rad`` about one axis, from OpenCV's Rodrigues."""
    rvec = np.zeros(3)
    rvec[axis] = angle_rad
    return cv2.Rodrigues(rvec)[0]


def ned_from_body_reference(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Body FRD -> NED for ZYX Euler angles: yaw about z, then pitch about the new y, then roll."""
    return axis_rotation(2, yaw_rad) @ axis_rotation(1, pitch_rad) @ axis_rotation(0, roll_rad)


# the camera's axes written in the body frame, one column each: x (image right) is the body's right,
# y (image down) is the body's back, z (the optical axis) is the body's down
BODY_FROM_CAMERA_REFERENCE = np.column_stack([(0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)])

# (roll, pitch, yaw) in degrees, the marker's offset from below the camera (north, east, m), and where
# its centre must appear, as (du, dv) from the image centre in units of f * (1 m / height): pinned by hand
PINNED = [
    ((0, 0, 0), (1.0, 0.0), (0.0, -1.0)),  # ahead of a north-facing UAV: above the centre
    ((0, 0, 0), (0.0, 1.0), (1.0, 0.0)),  # to its right (east): right of the centre
    ((0, 0, 90), (0.0, 1.0), (0.0, -1.0)),  # nose east, the marker east: ahead, above the centre
    ((0, 0, 90), (1.0, 0.0), (-1.0, 0.0)),  # nose east, the marker north: on its left
    ((0, 0, 180), (1.0, 0.0), (0.0, 1.0)),  # nose south, the marker north: behind, below the centre
]


def pinned_pixel(k: np.ndarray, duv: tuple[float, float]):
    f = k[0, 0] / HEIGHT_M
    return k[0, 2] + duv[0] * f, k[1, 2] + duv[1] * f


def reference_pixel(k, cam_pos_ned, r_ned_body, point_ned) -> np.ndarray:
    """OpenCV's projectPoints with the pose built from first principles."""
    r_ned_cam = r_ned_body @ BODY_FROM_CAMERA_REFERENCE
    r_cam_ned = r_ned_cam.T
    rvec = cv2.Rodrigues(r_cam_ned)[0]
    tvec = -r_cam_ned @ np.asarray(cam_pos_ned, dtype=float)
    pts, _ = cv2.projectPoints(np.asarray([point_ned], dtype=float), rvec, tvec, k, None)
    return pts.reshape(2)


def rendered_marker_centre_px(roll_deg, pitch_deg, yaw_deg, offset_ne_m, **camera):
    """Render the simulator's frame with the marker at ``offset_ne_m`` from below the UAV; the
    marker's centre as OpenCV's ArUco detector finds it, and as projectPoints says it must be."""
    w = camera_world(**camera)
    marker = np.array(w.marker_ned_m())
    attitude = [math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg)]
    pose_uav(w, marker[0] - offset_ne_m[0], marker[1] - offset_ne_m[1], HEIGHT_M, *attitude)
    frame = w.camera.capture()
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters()).detectMarkers(
        frame.image
    )
    assert ids is not None and 16 in ids.ravel(), "the marker is not in the rendered frame"
    found = corners[list(ids.ravel()).index(16)].reshape(4, 2).mean(axis=0)
    truth = w.uav_body.truth
    r = ned_from_body_reference(*attitude)
    cam_pos = truth.pos_ned_m + r @ np.asarray(w.config.camera.mount_offset_m)
    k = camera_matrix(w.config.camera)
    return found, reference_pixel(k, cam_pos, r, marker), k


@pytest.mark.parametrize(("attitude", "offset", "duv"), PINNED)
def test_the_reference_itself_gives_the_pinned_examples(attitude, offset, duv):
    w = camera_world()
    k = camera_matrix(w.config.camera)
    r = ned_from_body_reference(*[math.radians(a) for a in attitude])
    px = reference_pixel(k, (0.0, 0.0, -HEIGHT_M), r, (offset[0], offset[1], 0.0))
    assert np.allclose(px, pinned_pixel(k, duv), atol=1e-6)


def test_the_reference_rolls_right_wing_down_and_pitches_nose_up():
    """Pinned: roll +10 deg (right wing down) turns the lens to the left, so a point below the UAV is
    right of the centre by f tan(10 deg); pitch +10 deg (nose up) turns it forward, so the point is
    below the centre; yaw +90 deg turns the nose from north to east."""
    k = camera_matrix(camera_world().config.camera)
    f, cx, cy = k[0, 0], k[0, 2], k[1, 2]
    below = (0.0, 0.0, 0.0)
    rolled = reference_pixel(k, (0.0, 0.0, -HEIGHT_M), ned_from_body_reference(math.radians(10), 0, 0), below)
    assert np.allclose(rolled, (cx + f * math.tan(math.radians(10)), cy), atol=1e-6)
    pitched = reference_pixel(
        k, (0.0, 0.0, -HEIGHT_M), ned_from_body_reference(0, math.radians(10), 0), below
    )
    assert np.allclose(pitched, (cx, cy + f * math.tan(math.radians(10))), atol=1e-6)
    assert np.allclose(ned_from_body_reference(0, 0, math.pi / 2) @ (1, 0, 0), (0, 1, 0), atol=1e-12)


def simulator_error_px(cases) -> float:
    """The largest distance between the simulator's rendered marker centre and the reference."""
    worst = 0.0
    for attitude, offset in cases:
        found, expected, _ = rendered_marker_centre_px(*attitude, offset)
        worst = max(worst, float(np.hypot(*(found - expected))))
    return worst


SIM_CASES = [
    ((0, 0, 0), (1.0, 0.0)),
    ((0, 0, 90), (0.0, 1.0)),
    ((8, 0, 30), (0.5, -0.7)),
    ((0, -8, -120), (-0.6, 0.4)),
    ((5, 6, 200), (0.3, 0.9)),
]


@pytest.mark.parametrize(("attitude", "offset", "duv"), PINNED)
def test_the_simulator_renders_the_pinned_examples(attitude, offset, duv):
    found, _, k = rendered_marker_centre_px(*attitude, offset, mount_offset_m=[0.0, 0.0, 0.0])
    assert np.hypot(*(found - pinned_pixel(k, duv))) <= TOL_PX


def test_the_simulator_renders_where_opencv_projects_at_any_attitude():
    assert simulator_error_px(SIM_CASES) <= TOL_PX


def lander_error_m(cases) -> float:
    """The largest distance between where the lander puts a marker (from its camera-frame position,
    as solvePnP gives it) and the truth, over ``cases`` of attitude and offset."""
    worst = 0.0
    mount = CameraMount(offset_body_m=(0.05, -0.03, -0.10))  # as the app builds it (mission/vision.py)
    for (roll, pitch, yaw), (north, east) in cases:
        attitude = [math.radians(a) for a in (roll, pitch, yaw)]
        uav = np.array([3.0, -2.0, -HEIGHT_M])
        marker = uav + np.array([north, east, HEIGHT_M])
        r = ned_from_body_reference(*attitude)
        cam = uav + r @ np.asarray(mount.offset_body_m)
        in_camera = (r @ BODY_FROM_CAMERA_REFERENCE).T @ (marker - cam)
        detection = MarkerDetection(16, 0.4, np.zeros((4, 2)), in_camera, 0.1, 50.0, True)
        obs = observe(detection, VehiclePose(0.0, *attitude, tuple(uav)), mount, 0.0)
        worst = max(worst, float(np.linalg.norm(np.asarray(obs.local_ned_m) - marker)))
        worst = max(worst, float(np.linalg.norm(np.asarray(obs.rel_ned_m) - (marker - uav))))
    return worst


def test_the_lander_places_the_marker_where_it_is_at_any_attitude():
    assert lander_error_m([(a, o) for a, o, _ in PINNED] + SIM_CASES) <= TOL_M


def test_the_lander_reads_a_pinned_image_position_as_the_pinned_offset():
    """Above the image centre by 1/5 of the depth, seen from a UAV facing east: 1 m east of it."""
    detection = MarkerDetection(16, 0.4, np.zeros((4, 2)), np.array([0.0, -1.0, HEIGHT_M]), 0.1, 50.0, True)
    pose = VehiclePose(0.0, 0.0, 0.0, math.pi / 2, (0.0, 0.0, -HEIGHT_M))
    obs = observe(detection, pose, CameraMount(offset_body_m=(0.0, 0.0, 0.0)), 0.0)
    assert np.allclose(obs.rel_ned_m, (0.0, 1.0, HEIGHT_M), atol=1e-9)


def test_the_simulators_euler_code_and_quaternions_are_the_references():
    for roll, pitch, yaw in [(10, 0, 0), (0, 10, 0), (0, 0, 100), (5, -7, -150), (-20, 15, 60)]:
        angles = [math.radians(a) for a in (roll, pitch, yaw)]
        r = ned_from_body_reference(*angles)
        assert np.allclose(euler_to_matrix(*angles), r, atol=1e-12)
        assert np.allclose(matrix_to_euler(r), angles, atol=1e-12)
        rvec = cv2.Rodrigues(r)[0].ravel()  # the quaternion of the same rotation, from its axis-angle
        angle = float(np.linalg.norm(rvec))
        expected = (math.cos(angle / 2), *(math.sin(angle / 2) * rvec / angle))
        q = np.asarray(matrix_to_quaternion(r))
        assert np.allclose(q * np.sign(q[0]), expected, atol=1e-12)  # q and -q: the same rotation


def lander_prediction_error_px(cases) -> float:
    """The largest distance between where the lander's search region puts a point in the image
    (vision/prediction.py, its own NED -> pixel path) and where OpenCV projects it."""
    worst = 0.0
    cal = pinhole()
    k = camera_matrix(camera_world().config.camera)
    mount = CameraMount(offset_body_m=(0.05, -0.03, -0.10))
    for (roll, pitch, yaw), (north, east) in cases:
        attitude = [math.radians(a) for a in (roll, pitch, yaw)]
        uav = np.array([3.0, -2.0, -HEIGHT_M])
        point = uav + np.array([north, east, HEIGHT_M])
        r = ned_from_body_reference(*attitude)
        expected = reference_pixel(k, uav + r @ np.asarray(mount.offset_body_m), r, point)
        got = project_ned(np.array([point]), VehiclePose(0.0, *attitude, tuple(uav)), mount, cal)[0]
        worst = max(worst, float(np.hypot(*(got - expected))))
    return worst


def test_the_landers_search_region_projects_where_opencv_does():
    assert lander_prediction_error_px([(a, o) for a, o, _ in PINNED] + SIM_CASES) <= 1e-6


# two convention errors a camera rotation can carry that are still rotations (an image still
# decodes): turned 180 deg about the lens (image top = the tail), and the inverse rotation
WRONG_CAMERA_ROTATIONS = {
    "turned 180 deg": lambda r: np.diag([-1.0, -1.0, 1.0]) @ r,
    "inverted": lambda r: r.T,
}


@pytest.mark.parametrize("error", WRONG_CAMERA_ROTATIONS)
def test_a_sign_error_in_the_simulators_camera_rotation_is_caught(monkeypatch, error):
    monkeypatch.setattr(
        sim_camera, "R_BODY_FROM_CAM", WRONG_CAMERA_ROTATIONS[error](sim_camera.R_BODY_FROM_CAM)
    )
    assert simulator_error_px(SIM_CASES) > 20 * TOL_PX


@pytest.mark.parametrize("which", ["roll", "pitch", "yaw"])
def test_a_sign_error_in_the_landers_euler_code_is_caught(monkeypatch, which):
    real = lander_transform.ned_from_body

    def wrong(roll_rad, pitch_rad, yaw_rad):
        flip = {"roll": (-1, 1, 1), "pitch": (1, -1, 1), "yaw": (1, 1, -1)}[which]
        return real(roll_rad * flip[0], pitch_rad * flip[1], yaw_rad * flip[2])

    monkeypatch.setattr(lander_transform, "ned_from_body", wrong)
    monkeypatch.setattr("offboard_lander.vision.prediction.ned_from_body", wrong)
    assert lander_error_m(SIM_CASES) > 0.05
    assert lander_prediction_error_px(SIM_CASES) > 20 * TOL_PX


@pytest.mark.parametrize("error", WRONG_CAMERA_ROTATIONS)
def test_a_sign_error_in_the_landers_camera_rotation_is_caught(monkeypatch, error):
    wrong = WRONG_CAMERA_ROTATIONS[error](lander_transform.R_BODY_FROM_CAM_DOWN)
    monkeypatch.setattr(lander_transform, "R_BODY_FROM_CAM_DOWN", wrong)
    assert lander_error_m(SIM_CASES) > 0.05
    assert lander_prediction_error_px(SIM_CASES) > 20 * TOL_PX
