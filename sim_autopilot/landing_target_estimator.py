"""PX4's landing_target_estimator (the IRLock path), ported: angular reports -> landing_target_pose.

From src/modules/landing_target_estimator/LandingTargetEstimator.cpp and KalmanFilter.cpp
(PX4-Autopilot main, 2023-2025). MAVLink LANDING_TARGET without ``position_valid`` becomes an
``irlock_report`` stamped on receipt, ``pos_x``/``pos_y`` = ``angle_x``/``angle_y`` read as the
tangents of the target's offset in the sensor frame (src/modules/mavlink/mavlink_receiver.cpp,
handle_message_landing_target). The module runs at 50 Hz:

- the sensor ray [pos_x * LTEST_SCALE_X, pos_y * LTEST_SCALE_Y, 1] is turned into NED by
  LTEST_SENS_ROT (2, yaw 90 degrees: image right = body right, image down = body aft) and the
  attitude, scaled to the distance sensor's ``dist_bottom`` less LTEST_SENS_POS_Z, and offset by
  LTEST_SENS_POS_X/Y in NED (unrotated, as PX4 does). No range sensor: no measurement.
- two Kalman filters, one per horizontal axis, state (relative position, relative velocity),
  predicted every cycle with the vehicle's own horizontal acceleration, negated (LTEST_ACC_UNC);
  a measurement's noise is LTEST_MEAS_UNC * dist^2; an innovation with y^2 / S > 3.84 is refused.
  The first measurement (and the first after 2 s without a good one) only initialises:
  position measured, velocity minus the vehicle's, variances LTEST_POS_UNC_IN, LTEST_VEL_UNC_IN.
- published on a measurement both axes took: the relative position plus the vehicle's local
  position is the absolute one precland flies to, stamped with the report's receipt.
LTEST_MODE (0 moving, 1 static) only sets ``is_static``, which precland does not read.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .params import Params
from .precland import TargetPose

log = logging.getLogger(__name__)

CYCLE_S = 0.02  # px4_usleep(1e6 / 50)
TIMEOUT_S = 2.0  # without a good update: the filters start again
CHI2_1DOF_5PCT = 3.84
# LTEST_SENS_ROT's rotations the port knows (src/lib/conversion/rotation.h): 0 none, 2 yaw 90
SENSOR_ROTATIONS = {
    0: np.eye(3),
    2: np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
}


@dataclass(frozen=True, slots=True)
class IrlockReport:
    t_s: float  # its receipt (PX4's clock)
    pos_x: float  # tan of the target's offset along the sensor's x
    pos_y: float


class _AxisFilter:
    """KalmanFilter.cpp: a constant-velocity filter driven by an acceleration input."""

    def __init__(self, pos: float, vel: float, pos_var: float, vel_var: float):
        self.x = np.array([pos, vel])
        self.p = np.diag([pos_var, vel_var])

    def predict(self, dt: float, acc: float, acc_var: float) -> None:
        a = np.array([[1.0, dt], [0.0, 1.0]])
        g = np.array([0.5 * dt * dt, dt])
        self.x = a @ self.x + g * acc
        self.p = a @ self.p @ a.T + acc_var * np.outer(g, g)

    def update(self, z: float, r: float) -> bool:
        y = z - self.x[0]
        s = self.p[0, 0] + r
        if y * y / s > CHI2_1DOF_5PCT:
            return False
        k = self.p[:, 0] / s
        self.x = self.x + k * y
        self.p = self.p - np.outer(k, self.p[0, :])
        return True


class LandingTargetEstimator:
    def __init__(self, params: Params):
        self.params = params
        self._filters: tuple[_AxisFilter, _AxisFilter] | None = None
        self._last_update_s = -math.inf
        self._next_cycle_s = -math.inf
        self._last_cycle_s: float | None = None
        self._report: IrlockReport | None = None
        self._prev_vel_ne: tuple[float, float] | None = None
        self._warned = False

    @property
    def idle(self) -> bool:
        """No report waiting and no target tracked: a cycle would do nothing."""
        return self._report is None and self._filters is None

    def report(self, r: IrlockReport) -> None:
        """An irlock_report was published (the latest of a cycle is the one read)."""
        self._report = r

    def step(
        self,
        t_s: float,
        r_ned_body: np.ndarray,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        dist_bottom_m: float | None,
    ) -> TargetPose | None:
        """At the control rate; the module's cycle at 50 Hz. A pose when one is published."""
        if t_s + 1e-9 < self._next_cycle_s:
            return None
        self._next_cycle_s = t_s + CYCLE_S
        dt = CYCLE_S if self._last_cycle_s is None else t_s - self._last_cycle_s
        self._last_cycle_s = t_s
        vel_ne = (float(vel_ned_m_s[0]), float(vel_ned_m_s[1]))
        acc_ne = (0.0, 0.0) if self._prev_vel_ne is None or dt <= 0 else (
            (vel_ne[0] - self._prev_vel_ne[0]) / dt, (vel_ne[1] - self._prev_vel_ne[1]) / dt
        )  # fmt: skip
        self._prev_vel_ne = vel_ne
        p = self.params
        if self._filters is not None:
            if t_s - self._last_update_s > TIMEOUT_S:
                self._filters = None
            else:
                for f, a in zip(self._filters, acc_ne, strict=True):
                    f.predict(dt, -a, p["LTEST_ACC_UNC"])  # the target's relative acceleration
        report, self._report = self._report, None
        if report is None or dist_bottom_m is None:
            return None
        rel = self._measure(report, r_ned_body, dist_bottom_m)
        if rel is None:
            return None
        if self._filters is None:  # initialised, nothing published this cycle
            pos_var, vel_var = p["LTEST_POS_UNC_IN"], p["LTEST_VEL_UNC_IN"]
            self._filters = (
                _AxisFilter(rel[0], -vel_ne[0], pos_var, vel_var),
                _AxisFilter(rel[1], -vel_ne[1], pos_var, vel_var),
            )
            self._last_update_s = t_s
            return None
        r = p["LTEST_MEAS_UNC"] * rel[2] ** 2
        ok = [f.update(z, r) for f, z in zip(self._filters, rel[:2], strict=True)]
        if not all(ok):
            return None
        self._last_update_s = t_s
        fx, fy = self._filters
        abs_ned = (float(fx.x[0] + pos_ned_m[0]), float(fy.x[0] + pos_ned_m[1]), float(rel[2] + pos_ned_m[2]))
        return TargetPose(report.t_s, abs_ned)

    def _measure(
        self, r: IrlockReport, r_ned_body: np.ndarray, dist_bottom_m: float
    ) -> tuple[float, float, float] | None:
        p = self.params
        if not (math.isfinite(r.pos_x) and math.isfinite(r.pos_y)):
            return None
        sens_rot = int(p["LTEST_SENS_ROT"])
        rot = SENSOR_ROTATIONS.get(sens_rot)
        if rot is None:  # PX4 knows more rotations; the emulation measures nothing with the others
            if not self._warned:
                log.warning("LTEST_SENS_ROT %d is not emulated (0 or 2): no measurement", sens_rot)
                self._warned = True
            return None
        ray = r_ned_body @ rot @ np.array([r.pos_x * p["LTEST_SCALE_X"], r.pos_y * p["LTEST_SCALE_Y"], 1.0])
        if abs(ray[2]) < 1e-6:
            return None
        dist_z = dist_bottom_m - p["LTEST_SENS_POS_Z"]
        return (
            float(ray[0] / ray[2] * dist_z + p["LTEST_SENS_POS_X"]),
            float(ray[1] / ray[2] * dist_z + p["LTEST_SENS_POS_Y"]),
            float(dist_z),
        )
