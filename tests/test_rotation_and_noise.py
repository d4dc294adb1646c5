"""The physics' plain-float helpers against their numpy definitions, and the batched noise stream."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_autopilot.noise import BATCH_ROWS, Normals
from sim_autopilot.rotation import (
    body_z_to_flat,
    euler_to_matrix,
    exp_so3,
    exp_so3_flat,
    log_so3_flat,
    mat_mul,
    transpose,
)

RNG = np.random.default_rng(7)
ROTATIONS = [euler_to_matrix(*RNG.uniform(-3, 3, 3)) for _ in range(20)]


def _flat(m: np.ndarray) -> tuple:
    return tuple(m.ravel().tolist())


@pytest.mark.parametrize("k", range(0, 20, 2))
def test_products_match_numpy(k):
    a, b = ROTATIONS[k], ROTATIONS[k + 1]
    np.testing.assert_allclose(mat_mul(_flat(a), _flat(b)), (a @ b).ravel(), atol=1e-15)
    np.testing.assert_allclose(mat_mul(transpose(_flat(a)), _flat(b)), (a.T @ b).ravel(), atol=1e-15)


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-3, 0.5, 3.0])
def test_exp_and_log_match_numpy_from_zero_to_large_angles(scale):
    w = RNG.normal(size=3)
    w = w / np.linalg.norm(w) * scale
    np.testing.assert_allclose(exp_so3_flat(tuple(w)), exp_so3(w).ravel(), atol=1e-14)
    r = exp_so3(w)
    np.testing.assert_allclose(log_so3_flat(_flat(r)), w, atol=1e-7)


@pytest.mark.parametrize("yaw_deg", [-170.0, -45.0, 0.0, 30.0, 120.0])
def test_body_z_to_flat_is_a_rotation_with_that_z_axis_and_heading(yaw_deg):
    z = np.array([0.2, -0.1, 1.0])
    r = np.array(body_z_to_flat(tuple(z), math.radians(yaw_deg))).reshape(3, 3)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r[:, 2], z / np.linalg.norm(z), atol=1e-12)
    x = r[:, 0]  # the body's forward axis points along the yaw (to within the tilt)
    assert math.degrees(math.atan2(x[1], x[0])) == pytest.approx(yaw_deg, abs=5.0)


def test_batched_normals_are_the_stream_of_one_draw_per_step():
    one_by_one = np.random.default_rng(3)
    batched = Normals(np.random.default_rng(3), 6)
    for _ in range(BATCH_ROWS + 10):  # across a batch boundary
        assert batched.next() == one_by_one.normal(0.0, 1.0, 6).tolist()
