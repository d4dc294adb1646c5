"""The world's realism, each imperfection against an independent reference, and each one's ideal
setting (sim_autopilot/world_file.py's IDEALISED) back to exact: the camera's lens distortion and
mounting misalignment (against OpenCV's projectPoints), the lander's calibration, the reported
attitude's error (and PX4 flying its estimate, not the truth), the UGV's GPS altitude, the
in-process camera's host stamps, and the ground in perspective."""

from __future__ import annotations

import asyncio
import math

import aiotools
import cv2
import numpy as np
import pytest
from sim_helpers import airborne, stream, world
from test_conventions import BODY_FROM_CAMERA_REFERENCE, camera_matrix, ned_from_body_reference
from vision_helpers import camera_world, pose_uav

from offboard_lander.vision.frames import TimeBase
from offboard_lander.vision.inprocess_source import InProcessCamera
from sim_autopilot.camera.lens import lander_calibration, misalignment
from sim_autopilot.modes import FlightMode
from sim_autopilot.rotation import matrix_to_euler
from sim_autopilot.setpoints import OffboardSetpoint, SetpointFrame
from sim_autopilot.world import World
from sim_autopilot.world_file import IDEALISED, CameraSpec, parse_world

HEIGHT_M = 5.0
DICTIONARY = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)


def _marker_centre_px(image: np.ndarray) -> np.ndarray:
    corners, ids, _ = cv2.aruco.ArucoDetector(DICTIONARY, cv2.aruco.DetectorParameters()).detectMarkers(image)
    assert ids is not None and 16 in ids.ravel(), "the marker is not in the rendered frame"
    return corners[list(ids.ravel()).index(16)].reshape(4, 2).mean(axis=0)


def _projected_px(w: World, r_ned_body: np.ndarray, distortion) -> np.ndarray:
    """OpenCV's projectPoints of the marker's centre, through the camera as mounted."""
    tr = w.uav_body.truth
    r_body_cam = w.camera.r_body_cam  # the misalignment, drawn from the seed
    cam_pos = tr.pos_ned_m + r_ned_body @ np.asarray(w.config.camera.mount_offset_m)
    r_cam_ned = (r_ned_body @ r_body_cam).T
    rvec = cv2.Rodrigues(r_cam_ned)[0]
    tvec = -r_cam_ned @ cam_pos
    marker = np.asarray([w.marker_ned_m()], dtype=float)
    k = camera_matrix(w.config.camera)
    pts, _ = cv2.projectPoints(marker, rvec, tvec, k, np.asarray(distortion, dtype=float))
    return pts.reshape(2)


@pytest.mark.parametrize(
    ("attitude_deg", "offset_ne_m"), [((0, 0, 0), (2.4, 2.8)), ((6, -4, 40), (-2.0, 2.5))]
)
def test_the_camera_renders_through_its_lens_and_its_mounting_where_opencv_projects(
    attitude_deg, offset_ne_m
):
    """Off-centre (a normalised radius of about 0.7), where the lens moves the marker about 12 px
    and the mounting (about 1 degree) about 6 px: both are rendered, as OpenCV's model has them."""
    w = camera_world(ideal=False)
    spec = w.config.camera
    assert any(spec.distortion) and spec.misalignment_sigma_deg > 0
    marker = np.array(w.marker_ned_m())
    attitude = [math.radians(a) for a in attitude_deg]
    pose_uav(w, marker[0] - offset_ne_m[0], marker[1] - offset_ne_m[1], HEIGHT_M, *attitude)
    r = ned_from_body_reference(*attitude)
    found = _marker_centre_px(w.camera.capture().image)
    expected = _projected_px(w, r, spec.distortion)
    assert np.hypot(*(found - expected)) <= 0.7
    # the reference can tell: without the distortion, or without the misalignment, it misses
    assert np.hypot(*(found - _projected_px(w, r, np.zeros(5)))) > 5.0
    k = camera_matrix(spec)
    r_aligned = (r @ BODY_FROM_CAMERA_REFERENCE).T
    tvec = -r_aligned @ (w.uav_body.truth.pos_ned_m + r @ np.asarray(spec.mount_offset_m))
    aligned, _ = cv2.projectPoints(
        marker[None], cv2.Rodrigues(r_aligned)[0], tvec, k, np.asarray(spec.distortion)
    )
    assert np.hypot(*(found - aligned.reshape(2))) > 2.0


def test_the_mounting_is_about_a_degree_off_and_the_calibration_close_to_the_truth():
    spec = CameraSpec()
    rng = np.random.default_rng(5)
    angles, focal, centre, k1 = [], [], [], []
    k_true = camera_matrix(spec)
    for _ in range(400):
        rot = misalignment(spec, rng)
        angles.append(math.degrees(math.acos(min(1.0, (np.trace(rot) - 1) / 2))))
        cal = lander_calibration(spec, rng)
        focal.append(cal.camera_matrix[0, 0] / k_true[0, 0] - 1)
        centre.append(cal.camera_matrix[0, 2] - k_true[0, 2])
        k1.append(cal.distortion[0] - spec.distortion[0])
    assert 0.8 <= math.sqrt(np.mean(np.square(angles))) <= 1.3  # about 1 degree in all
    assert 0.004 <= np.std(focal) <= 0.006 and abs(np.mean(focal)) < 0.001
    assert 0.8 <= np.std(centre) <= 1.2
    assert 0.003 <= np.std(k1) <= 0.005
    ideal = CameraSpec.model_validate(IDEALISED["camera"])
    cal = lander_calibration(ideal, rng)
    assert np.array_equal(cal.camera_matrix, k_true) and not cal.distortion.any()
    assert np.array_equal(misalignment(ideal, rng), np.eye(3))


def test_px4_reports_its_attitude_a_few_tenths_of_a_degree_off_and_flies_its_estimate():
    """Reported minus true: within about 3 sigma of the 0.3-0.5 deg biases; and PX4 holds the yaw
    it estimates, so the truth stays put (a controller on the truth, steered by the estimate, would
    walk the heading by the bias every tick)."""
    w = airborne(world(uav={"start": {"on_ugv": False, "yaw_deg": 90.0}}))
    stream(w, 1.0)
    w.uav.set_mode(FlightMode.OFFBOARD)
    errors = []
    for _ in range(1000):
        sp = OffboardSetpoint(SetpointFrame.BODY_NED, vel_m_s=(1.0, 0.0, 0.0), yaw_rate_rad_s=0.0)
        w.uav.offboard_setpoint(sp)
        w.run_for(0.01)
        true = matrix_to_euler(w.uav_body.truth.rot)
        est = w.uav.est
        errors.append([est.roll_rad - true[0], est.pitch_rad - true[1], est.yaw_rad - true[2]])
    err_deg = np.degrees(np.array(errors))
    assert np.abs(err_deg).max() < 2.0 and np.abs(err_deg).mean() > 0.02  # off, a little
    assert np.degrees(matrix_to_euler(w.uav_body.truth.rot)[2]) == pytest.approx(90.0, abs=2.0)
    ideal = airborne(world(uav={"start": {"on_ugv": False}, "attitude_error": {"enabled": False}}))
    true = matrix_to_euler(ideal.uav_body.truth.rot)
    assert (ideal.uav.est.roll_rad, ideal.uav.est.pitch_rad, ideal.uav.est.yaw_rad) == true


def test_the_attitude_bias_over_many_worlds_is_a_few_tenths_of_a_degree():
    rolls = []
    for seed in range(60):
        w = World(parse_world({"seed": seed}))
        w.run_for(0.05)
        rolls.append(math.degrees(w.uav.attitude_error.error_rad[0]))
    assert 0.2 <= np.std(rolls) <= 0.45


def test_the_ugvs_gps_altitude_is_off_as_a_gpss_is_and_exact_when_ideal():
    off = []
    for seed in range(60):
        w = World(parse_world({"seed": seed, "ugv": {"gps": {"sigma_m": 0.0, "vel_sigma_m_s": 0.0}}}))
        w.run_for(0.05)
        off.append(float(w.ugv.est.pos_ned_m[2] + w.ugv.origin_ned_m[2]))  # reported down - true (0)
    assert 1.1 <= np.std(off) <= 1.9
    exact = World(parse_world({"ugv": {"gps": {"alt_sigma_m": 0.0}}}))
    exact.run_for(0.05)
    assert exact.ugv.est.pos_ned_m[2] + exact.ugv.origin_ned_m[2] == 0.0


def test_the_ugvs_reported_velocity_carries_white_noise_on_each_report_and_none_when_ideal():
    gps = {"sigma_m": 0.0, "alt_sigma_m": 0.0, "vel_sigma_m_s": 0.0}
    w = World(parse_world({"seed": 3, "ugv": {"gps": gps, "motion": None}}))  # standing still
    reports = []
    for _ in range(400):
        w.run_for(0.01)
        reports.append(w.ugv.est.vel_ned_m_s[:2].copy())
    v = np.array(reports)
    assert 0.04 <= v.std() <= 0.06  # 5 cm/s per axis ...
    assert abs(np.corrcoef(v[:-1, 0], v[1:, 0])[0, 1]) < 0.2  # ... drawn afresh on each report
    still = World(parse_world({"ugv": {"gps": {**gps, "vel_noise_sigma_m_s": 0.0}, "motion": None}}))
    still.run_for(1.0)
    assert not still.ugv.est.vel_ned_m_s.any()


async def _frames(w: World, n: int, configured_latency_s: float):
    """``n`` frames of the in-process camera, the world stepped on the virtual clock."""
    camera = InProcessCamera(w, configured_latency_s)
    out = []
    with aiotools.VirtualClock().patch_loop():

        async def step() -> None:
            while True:
                await asyncio.sleep(0.01)
                w.run_for(0.01)
                camera.capture_if_due()

        stepper = asyncio.create_task(step())
        await camera.open()
        for _ in range(n):
            frame = await camera.read(1.0)
            out.append((frame, w.camera.seq))
        stepper.cancel()
    return out


async def test_in_lockstep_frames_are_stamped_on_arrival_less_the_configured_latency():
    """The world's latency is 38 ms with 3 ms of jitter, the mission says 30 ms: the stamps come out
    about 8 ms late and jittering. With the world's true stamps, exact."""
    w = World(parse_world({"ugv": {"motion": None}}))
    pose_uav(w, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0)
    captured = {}
    snapshot = w.camera.snapshot

    def recording_snapshot():
        frame, render = snapshot()
        captured[frame.seq] = frame.capture_time_s
        return frame, render

    w.camera.snapshot = recording_snapshot
    frames = await _frames(w, 40, 0.03)
    late_s = np.array([f.capture_time_s - captured[f.seq] for f, _ in frames])
    assert all(f.time_base is TimeBase.HOST for f, _ in frames)
    assert 0.006 <= late_s.mean() <= 0.010 and 0.002 <= late_s.std() <= 0.0045
    w = World(parse_world({"ugv": {"motion": None}, "camera": {"stamps_capture_time": True}}))
    pose_uav(w, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0)
    frames = await _frames(w, 5, 0.03)
    assert all(f.time_base is TimeBase.VEHICLE for f, _ in frames)
    assert all(abs(f.capture_time_s - round(f.capture_time_s / 0.01) * 0.01) < 1e-9 for f, _ in frames)


def _ground(w: World, yaw_rad: float) -> np.ndarray:
    """The centre of a frame of bare ground (the UGV far away) from 4 m, level, facing ``yaw_rad``;
    blurred, to compare the ground's shapes, not its pixels."""
    pose_uav(w, 200.0, 200.0, 4.0, 0.0, 0.0, yaw_rad)
    image = cv2.GaussianBlur(w.camera.capture().image.astype(np.float32), (0, 0), 3.0)
    h, w_ = image.shape
    return image[h // 2 - 200 : h // 2 + 200, w_ // 2 - 200 : w_ // 2 + 200]


@pytest.mark.parametrize("perspective", [True, False])
def test_the_ground_turns_with_the_camera_in_perspective_and_slides_when_flat(perspective):
    w = camera_world(noise_sigma=0.0, perspective_ground=perspective)
    facing_north, facing_east = _ground(w, 0.0), _ground(w, math.pi / 2)
    # facing east, the image's up is east: the north-facing image turned a quarter anticlockwise
    corr = float(np.corrcoef(np.rot90(facing_north).ravel(), facing_east.ravel())[0, 1])
    if perspective:
        assert corr > 0.9
    else:
        assert corr < 0.5  # the flat ground never turns: the old kindness, kept for IDEALISED
