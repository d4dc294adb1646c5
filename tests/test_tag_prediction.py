"""The search region predicted from the UGV's reported position: right where the tag is, empty when
it is out of view, and never able to blind the lander (the periodic whole-frame scan)."""

from __future__ import annotations

import numpy as np
from vision_helpers import camera_world, detector, pose_uav

from offboard_lander.vision.calibration import pinhole
from offboard_lander.vision.frames import Frame, TimeBase
from offboard_lander.vision.pipeline import FULL_SCAN_PERIOD_S, OUT_OF_VIEW_REASON, VisionPipeline
from offboard_lander.vision.prediction import OUT_OF_VIEW, WHOLE_FRAME, TagPrediction, project_ned, search_box
from offboard_lander.vision.transform import CameraMount, PoseHistory, VehiclePose

CAL = pinhole()
MOUNT = CameraMount()


def _pose(n=0.0, e=0.0, d=-7.0, roll=0.0, pitch=0.0, yaw=0.0) -> VehiclePose:
    return VehiclePose(0.0, roll, pitch, yaw, (n, e, d))


def test_a_point_straight_below_projects_to_the_image_centre_and_north_is_image_up():
    uv = project_ned(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), _pose(d=-7.1), MOUNT, CAL)
    centre, north, east = uv
    assert np.allclose(centre, (320, 240), atol=1.0)  # the 0.1 m mount offset is below the reference
    assert north[1] < centre[1] and abs(north[0] - centre[0]) < 1e-6  # forward (north at yaw 0) is up
    assert east[0] > centre[0] and abs(east[1] - centre[1]) < 1e-6  # right is east


def test_the_box_holds_the_prediction_and_shrinks_with_the_radius():
    pose = _pose(n=-3.0, e=1.0, roll=0.05, pitch=-0.1, yaw=0.7)
    tag = (0.0, 0.0, 0.0)
    small = search_box(TagPrediction(tag, 1.0), pose, MOUNT, CAL)
    big = search_box(TagPrediction(tag, 2.5), pose, MOUNT, CAL)
    (u, v) = project_ned(np.array([tag]), pose, MOUNT, CAL)[0]
    for box in (small, big):
        assert box not in (WHOLE_FRAME, OUT_OF_VIEW)
        assert box[0] <= u <= box[2] and box[1] <= v <= box[3]
    assert (small[2] - small[0]) * (small[3] - small[1]) < (big[2] - big[0]) * (big[3] - big[1])


def test_a_ugv_far_outside_the_view_gives_an_empty_region_and_one_around_the_camera_the_whole_frame():
    assert search_box(TagPrediction((40.0, 0.0, 0.0), 3.0), _pose(), MOUNT, CAL) == OUT_OF_VIEW
    assert search_box(TagPrediction((0.0, 0.0, -20.0), 3.0), _pose(), MOUNT, CAL) == OUT_OF_VIEW  # above
    low = _pose(d=-0.5, pitch=-0.9)  # 0.5 m up and steeply tilted: part of the disc behind the lens
    assert search_box(TagPrediction((0.0, 0.0, 0.0), 3.0), low, MOUNT, CAL) is WHOLE_FRAME


async def test_a_wrong_prediction_delays_but_never_prevents_the_acquisition():
    """The UGV reports itself 40 m away while its tag is right below: the region is empty, so only the
    periodic whole-frame scans look, and the first of them finds the tag."""
    w = camera_world()
    pipeline = VisionPipeline(detector(), MOUNT, PoseHistory(), in_thread=False)
    pipeline.expect(TagPrediction((40.0, 0.0, 0.0), 3.0))
    frames_per_scan = round(FULL_SCAN_PERIOD_S * 30)
    reasons = await _reasons(w, pipeline, [(0.0, 0.0)] * (2 * frames_per_scan))
    first = reasons.index("tag")
    assert reasons[:first] == [OUT_OF_VIEW_REASON] * first and first == frames_per_scan
    assert set(reasons[first:]) == {"tag"}  # then the track carries it, whatever the prediction says
    assert pipeline.detector.stats["full_frame"] == 1


def test_a_steep_tilt_far_from_the_ugv_is_out_of_view_not_a_whole_frame_search():
    """Accelerating hard towards a UGV 25 m ahead, the camera looks back: part of the GPS disc is
    behind the lens, yet all of it is far outside the view, so nothing is searched."""
    pitched = _pose(pitch=-0.7)  # nose down 40 deg: the downward camera looks backwards
    for ahead_m in (25.0, 12.0, 8.0):
        assert search_box(TagPrediction((ahead_m, 0.0, 0.0), 3.0), pitched, MOUNT, CAL) == OUT_OF_VIEW
    below = search_box(TagPrediction((0.0, 0.0, 0.0), 3.0), pitched, MOUNT, CAL)
    assert below not in (OUT_OF_VIEW, WHOLE_FRAME) and below[1] == 0  # right below: the top of the frame
    nose_up = search_box(TagPrediction((12.0, 0.0, 0.0), 3.0), _pose(pitch=0.7), MOUNT, CAL)
    assert nose_up not in (OUT_OF_VIEW, WHOLE_FRAME)  # braking, it looks ahead: 12 m ahead is in view


async def test_a_track_that_misses_searches_the_predicted_region_not_the_whole_frame():
    """The UAV jumps 1.5 m between frames: the tag leaves the track's region, and the predicted region
    (a tenth of the cost of the whole frame) finds it again."""
    w = camera_world()
    pipeline = VisionPipeline(detector(), MOUNT, PoseHistory(), in_thread=False)
    pipeline.expect(TagPrediction(tuple(w.marker_ned_m()), 2.0))
    reasons = await _reasons(w, pipeline, [(0.0, 0.0), (0.0, 1.5)])
    stats = pipeline.detector.stats
    assert reasons == ["tag", "tag"]
    assert stats["roi_miss"] == 1 and stats["predicted_box"] == 2 and stats["full_frame"] == 0


async def _reasons(w, pipeline: VisionPipeline, positions_ne_m: list[tuple[float, float]]) -> list[str]:
    """Frames at 30 Hz from 5 m above the deck at these (north, east) positions, through the pipeline."""
    reasons = []
    for k, (north, east) in enumerate(positions_ne_m):
        t = 5.0 + k / 30
        pose_uav(w, north, east, 5.0, 0.0, 0.0, 0.0)
        w.tick = round(t * w.physics_hz)
        f = w.camera.capture()
        for dt in (-0.02, 0.0, 0.02):
            pipeline.poses.add(VehiclePose(t + dt, 0.0, 0.0, 0.0, tuple(f.truth.uav_pos_ned_m)))
        r = await pipeline.process(Frame(f.seq, f.capture_time_s, f.image, TimeBase.VEHICLE))
        reasons.append(r.reason)
    return reasons
