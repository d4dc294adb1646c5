"""Render then detect: the lander's tag positions against the simulator's ground truth.

Each frame is rendered by the simulator's camera (perspective at tilt, noise, motion blur) from a
random pose above the deck, then detected and transformed by the lander's vision code.
"""

import math

import numpy as np
import pytest
from vision_helpers import camera_world, detector, horizontal_error_m, pose_uav, random_view, sight

from offboard_lander.vision.detector import best_detection, reprojection_bound_px
from sim_autopilot.camera.renderer import R_BODY_FROM_CAM

SAMPLES = 40


@pytest.fixture(scope="module")
def sweep():
    w = camera_world(seed=11)
    rng = np.random.default_rng(11)
    det = detector(roi=False)
    out = {}
    for height in (0.3, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.0):
        hits, errors = 0, []
        for _ in range(SAMPLES):
            attitude = random_view(w, rng, height)
            frame = w.camera.capture()
            obs = sight(det, frame, attitude)
            if obs is not None:
                hits += 1
                errors.append(horizontal_error_m(obs, frame))
        out[height] = (hits / SAMPLES, float(np.median(errors)) if errors else math.inf)
    return out


def test_detection_rate_is_at_least_95_percent_up_to_7_m(sweep):
    for height, (rate, _) in sweep.items():
        assert rate >= 0.95, f"{height} m: {rate:.0%}"


def test_median_horizontal_error_3_cm_at_7_m_and_1_cm_below_2_m(sweep):
    assert sweep[7.0][1] <= 0.03
    for height in (0.3, 0.5, 1.0, 1.5):
        assert sweep[height][1] <= 0.01, f"{height} m: {sweep[height][1]:.4f} m"


@pytest.mark.parametrize("seed", [3, 4])
def test_through_a_real_lens_the_error_is_the_mountings_and_the_calibrations(seed):
    """The world's own camera (distorted, mounted off by its misalignment, the lander given a close
    calibration): every position within what the mounting's angle and the calibration's principal
    point (2 px, twice its sigma) make of the height, plus the pipeline's own error (3 cm)."""
    w = camera_world(seed=seed, ideal=False)
    angle = math.acos(min(1.0, (np.trace(w.camera.r_body_cam @ R_BODY_FROM_CAM.T) - 1) / 2))
    f_px = w.camera.lander_calibration.camera_matrix[0, 0]
    rng = np.random.default_rng(seed)
    calibrated = detector(roi=False, w=w)
    worst_excess = -math.inf
    for height in (0.5, 2.0, 5.0):
        for _ in range(15):
            attitude = random_view(w, rng, height, moving=False)
            frame = w.camera.capture()
            obs = sight(calibrated, frame, attitude)
            assert obs is not None, f"no detection at {height} m"
            bound_m = (height + 0.5) * (math.tan(angle) + 2.0 / f_px)
            worst_excess = max(worst_excess, horizontal_error_m(obs, frame) - bound_m)
    assert worst_excess <= 0.03


def test_attitude_compensation_beats_a_fixed_rotation_at_10_deg_roll():
    w = camera_world()
    det = detector(roi=False)
    with_att, level = [], []
    for east in np.linspace(-1.0, 1.0, 9):
        attitude = (math.radians(10.0), 0.0, 0.3)
        pose_uav(w, 0.2, east, 7.0, *attitude)
        frame = w.camera.capture()
        with_att.append(horizontal_error_m(sight(det, frame, attitude), frame))
        level.append(horizontal_error_m(sight(det, frame, attitude, level=True), frame))
    assert np.median(level) > 1.0  # 7 m x tan(10 deg): the paper's fixed rotation misses by ~1.2 m
    assert np.median(with_att) * 5 <= np.median(level)


def test_nested_marker_gives_continuous_positions_from_7_m_to_15_cm():
    w = camera_world(noise_sigma=3.0)
    det = detector(roi=True)
    heights = np.concatenate([np.arange(7.0, 1.0, -0.05), np.arange(1.0, 0.149, -0.01)])
    ids, errors = [], []
    for h in heights:
        pose_uav(w, 0.03, -0.02, float(h), 0.02, -0.03, 0.4)
        frame = w.camera.capture()
        obs = sight(det, frame, (0.02, -0.03, 0.4))
        assert obs is not None, f"no position at {h:.2f} m"
        ids.append(obs.marker_id)
        errors.append(horizontal_error_m(obs, frame))
    assert ids[0] == 16 and ids[-1] == 3  # the big marker high up, the small one at the end
    switch = ids.index(3)
    assert 0.3 <= heights[switch] <= 1.5  # one handoff, where the big marker leaves the view
    assert all(i == 3 for i in ids[switch:])
    assert max(errors[switch - 3 : switch + 3]) < 0.01  # seamless: no jump at the handoff
    assert max(errors) < 0.08


def test_roi_tracking_finds_the_same_marker_as_a_full_search():
    w = camera_world()
    rng = np.random.default_rng(3)
    tracked, full = detector(roi=True), detector(roi=False)
    pose_uav(w, 0.3, 0.2, 4.0, 0.05, 0.02, 0.0)
    for _ in range(30):  # drift slowly so the ROI keeps finding it
        w.uav_body.truth.pos_ned_m[:2] += rng.uniform(-0.05, 0.05, 2)
        frame = w.camera.capture()
        a, b = best_detection(tracked.detect(frame.image)), best_detection(full.detect(frame.image))
        assert a is not None and a.marker_id == b.marker_id
        assert np.abs(a.corners_px - b.corners_px).max() < 0.05
    assert tracked.stats["roi_hit"] >= 28 and tracked.stats["full_frame"] <= 2


def test_a_big_tracked_marker_is_found_in_a_downscaled_region_as_precisely():
    w = camera_world()
    rng = np.random.default_rng(4)
    tracked, full = detector(roi=True), detector(roi=False)
    pose_uav(w, 0.1, -0.1, 0.8, 0.03, -0.02, 0.2)  # the outer marker about 150 px wide
    for _ in range(30):
        w.uav_body.truth.pos_ned_m[:2] += rng.uniform(-0.01, 0.01, 2)
        frame = w.camera.capture()
        a, b = best_detection(tracked.detect(frame.image)), best_detection(full.detect(frame.image))
        assert a is not None and a.marker_id == b.marker_id == 16 and a.side_px > 100
        assert np.abs(a.corners_px - b.corners_px).max() < 0.3
    assert tracked.stats["roi_same_size"] >= 29  # no nested second pass, no full-resolution search
    assert tracked.stats["nested_second_pass"] <= 1  # the first frame's, from its whole-image search


def test_a_quad_with_a_misplaced_corner_is_refused_and_the_sound_marker_used():
    w = camera_world()
    det = detector(roi=False)
    pose_uav(w, 0.1, -0.1, 1.0, 0.03, -0.02, 0.2)  # both markers of the nested pair in view
    frame = w.camera.capture()
    found = {d.marker_id: d for d in det.detect(frame.image)}
    big, small = found[16], found[3]
    assert all(d.reprojection_error_px < reprojection_bound_px(d.side_px) / 3 for d in (big, small))
    assert best_detection([big, small]) is big  # the bigger: the more precise
    corners = big.corners_px.copy()
    corners[2] += 0.15 * big.side_px  # one corner pulled off (a wrong edge): no square's image now
    bent = det.pose(16, corners, frame.image.shape)
    assert bent.reprojection_error_px > 1.5 * reprojection_bound_px(bent.side_px)
    assert best_detection([bent, small]) is small  # the sound inner marker instead
    assert best_detection([bent]) is None


@pytest.mark.parametrize("size", [(1280, 720), (320, 240), (1920, 1080)])
def test_any_camera_size_renders_everywhere(size):
    w = camera_world(width_px=size[0], height_px=size[1])
    for north, east in ((0.0, 0.0), (13.7, -4.2), (-250.0, 999.0)):
        pose_uav(w, north, east, 5.0, 0.0, 0.0, 0.0)
        assert w.camera.capture().image.shape == (size[1], size[0])
