"""Camera calibration files: OpenCV's format in and out, and clear errors for bad files."""

import numpy as np
import pytest

from offboard_lander.errors import VisionError
from offboard_lander.vision.calibration import load_calibration, pinhole, save_calibration
from offboard_lander.vision.markers import MarkerTable


def test_the_default_is_the_simulators_camera():
    cal = pinhole()
    assert cal.fx == pytest.approx(368.1, abs=0.05)  # 640 px, 82 deg: fx = fy = 368.1
    assert (cal.width_px, cal.height_px) == (640, 480)


def test_opencv_yaml_round_trip(tmp_path):
    cal = pinhole(1280, 720, 90.0)
    cal = type(cal)(cal.width_px, cal.height_px, cal.camera_matrix, np.array([0.1, -0.02, 0.001, 0.0, 0.003]))
    path = tmp_path / "cam.yaml"
    save_calibration(cal, path)
    loaded = load_calibration(path)
    assert np.allclose(loaded.camera_matrix, cal.camera_matrix)
    assert np.allclose(loaded.distortion, cal.distortion)
    assert (loaded.width_px, loaded.height_px) == (1280, 720)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n", "camera_matrix"),
        ("this is not yaml: [", "OpenCV"),
        (
            "%YAML:1.0\n---\nimage_width: 0\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
            "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 368., 0., 320., 0., 368., 240., 0., 0., 1. ]\n",
            "image_width",
        ),
    ],
)
def test_bad_calibration_files(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(VisionError, match=expected):
        load_calibration(path)


def test_missing_calibration_file(tmp_path):
    with pytest.raises(VisionError, match="no such calibration file"):
        load_calibration(tmp_path / "nope.yaml")


def test_marker_table_is_checked():
    with pytest.raises(VisionError, match="unknown ArUco dictionary"):
        MarkerTable(dictionary="DICT_9X9_9")
    with pytest.raises(VisionError, match="positive"):
        MarkerTable(sizes_m={16: 0.0})
    with pytest.raises(VisionError, match="both need a size"):
        MarkerTable(sizes_m={16: 0.4}, nested_in={3: 16})
