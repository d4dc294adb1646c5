"""Place the UAV over the deck for camera tests and benchmarks (truth only, no flight)."""

from __future__ import annotations

import math

import numpy as np

from ..rotation import euler_to_matrix
from ..world import World

MARGIN_PX = 40


def pose_uav(
    w: World, north: float, east: float, height_above_deck: float, roll: float, pitch: float, yaw: float,
    vel=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
) -> None:  # fmt: skip
    """Put the UAV's reference point at (north, east) and this height above the deck (truth)."""
    tr = w.uav_body.truth
    tr.grounded = False
    tr.rot = euler_to_matrix(roll, pitch, yaw)
    tr.pos_ned_m = np.array([north, east, -w.ugv_body.shape.height_m - height_above_deck])
    tr.vel_ned_m_s = np.array(vel, dtype=float)
    tr.rate_body_rad_s = np.array(rates, dtype=float)


def random_view(
    w: World, rng: np.random.Generator, height: float, max_tilt_deg: float = 15.0, moving: bool = True
):
    """A random pose with the marker's centre in view; returns the attitude used."""
    for _ in range(200):
        w.ugv_body.heading_rad = rng.uniform(-math.pi, math.pi)
        tilt = math.radians(rng.uniform(0, max_tilt_deg))
        az = rng.uniform(0, 2 * math.pi)
        roll, pitch, yaw = tilt * math.cos(az), tilt * math.sin(az), rng.uniform(-math.pi, math.pi)
        off = rng.uniform(-0.3, 0.3, 2) * (height + 0.3)  # the marker within ~17 deg of the optical axis
        # the relative motion of a landing: following the UGV, descending, correcting
        vel = (*rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.5, 0.5)) if moving else (0.0, 0.0, 0.0)
        rates = tuple(rng.uniform(-0.2, 0.2, 3)) if moving else (0.0, 0.0, 0.0)
        pose_uav(w, off[0], off[1], height, roll, pitch, yaw, vel, rates)
        px = w.camera.capture().truth.marker_px
        spec = w.config.camera
        if (
            px
            and MARGIN_PX < px[0] < spec.width_px - MARGIN_PX
            and MARGIN_PX < px[1] < spec.height_px - MARGIN_PX
        ):
            return roll, pitch, yaw
    raise AssertionError("no pose with the marker in view")
