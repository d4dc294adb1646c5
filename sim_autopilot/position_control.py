"""PX4's multicopter position and velocity controller (PositionControl.cpp), ported.

Setpoints use NaN for "not set" per axis, exactly as PX4's trajectory_setpoint does. The
controller closes its loops on the *estimated* state (what PX4's EKF says), not the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .multicopter import AttitudeCommand
from .params import Params
from .rotation import G_M_S2, body_z_to_matrix
from .setpoints import NAN3


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """PX4 trajectory_setpoint: local NED position, velocity, acceleration feedforward, yaw."""

    pos_ned_m: tuple[float, float, float] = NAN3
    vel_ned_m_s: tuple[float, float, float] = NAN3
    acc_ned_m_s2: tuple[float, float, float] = NAN3
    yaw_rad: float = math.nan
    yaw_rate_rad_s: float = math.nan


@dataclass
class VelocityLimits:
    xy_m_s: float
    up_m_s: float
    down_m_s: float


def _nan_to_zero(v: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(v), 0.0, v)


@dataclass
class PositionController:
    params: Params
    hover_thrust: float
    vel_int: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_dot_filt: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _prev_vel: np.ndarray | None = None
    last_vel_sp: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_acc_sp: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _gains_version: int = -1
    _gain_cache: tuple = ()

    def _gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position P and velocity P, I, D per axis, rebuilt only when a parameter changed."""
        p = self.params
        if self._gains_version != p.version:
            self._gains_version = p.version
            self._gain_cache = tuple(
                np.array([p[f"MPC_XY_{k}"], p[f"MPC_XY_{k}"], p[f"MPC_Z_{k}"]])
                for k in ("P", "VEL_P_ACC", "VEL_I_ACC", "VEL_D_ACC")
            )
        return self._gain_cache

    def reset(self) -> None:
        self.vel_int[:] = 0.0
        self.vel_dot_filt[:] = 0.0
        self._prev_vel = None

    def update(
        self,
        sp: TrajectorySetpoint,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        yaw_rad: float,
        dt: float,
        limits: VelocityLimits,
        tilt_max_rad: float | None = None,
    ) -> AttitudeCommand:
        p = self.params
        if self._prev_vel is not None:  # velocity derivative, low-passed at MPC_VELD_LP
            raw = (vel_ned_m_s - self._prev_vel) / dt
            a = dt / (dt + 1.0 / (2 * math.pi * p["MPC_VELD_LP"]))
            self.vel_dot_filt += a * (raw - self.vel_dot_filt)
        self._prev_vel = vel_ned_m_s.copy()

        gain_pos, gain_p, gain_i, gain_d = self._gains()
        # position loop -> velocity setpoint (feedforward added per axis where set)
        pos_sp = np.array(sp.pos_ned_m, dtype=float)
        vel_ff = np.array(sp.vel_ned_m_s, dtype=float)
        vel_sp = np.where(np.isnan(pos_sp), vel_ff, gain_pos * (pos_sp - pos_ned_m) + _nan_to_zero(vel_ff))
        # constrain: horizontal norm, then vertical up/down
        xy = vel_sp[:2]
        if not np.isnan(xy).any():
            n = math.hypot(xy[0], xy[1])
            if n > limits.xy_m_s:
                vel_sp[:2] = xy / n * limits.xy_m_s
        if not math.isnan(vel_sp[2]):
            vel_sp[2] = min(max(vel_sp[2], -limits.up_m_s), limits.down_m_s)

        # velocity loop -> acceleration setpoint
        vel_err = vel_sp - vel_ned_m_s
        acc_sp = gain_p * vel_err + self.vel_int - gain_d * self.vel_dot_filt
        acc_ff = np.array(sp.acc_ned_m_s2, dtype=float)
        acc_sp = np.where(np.isnan(vel_err), _nan_to_zero(acc_ff), acc_sp + _nan_to_zero(acc_ff))

        # acceleration -> thrust vector (MPC_ACC_DECOUPLE: tilt from horizontal acceleration only)
        tilt_max = tilt_max_rad if tilt_max_rad is not None else math.radians(p["MPC_TILTMAX_AIR"])
        body_z = np.array([-acc_sp[0], -acc_sp[1], G_M_S2])
        body_z /= np.linalg.norm(body_z)
        body_z = _limit_tilt(body_z, tilt_max)
        thr_min, thr_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        thrust_ned_z = acc_sp[2] * (self.hover_thrust / G_M_S2) - self.hover_thrust
        collective = min(thrust_ned_z / body_z[2], -thr_min)
        thr_sp = body_z * collective

        # anti-windup, vertical
        vel_err = _nan_to_zero(vel_err)
        if (thr_sp[2] >= -thr_min and vel_err[2] >= 0) or (thr_sp[2] <= -thr_max and vel_err[2] <= 0):
            vel_err[2] = 0.0
        # vertical priority with a horizontal margin, then horizontal saturation
        xy_norm = math.hypot(thr_sp[0], thr_sp[1])
        allocated_xy = min(xy_norm, p["MPC_THR_XY_MARG"])
        thr_sp[2] = max(thr_sp[2], -math.sqrt(max(thr_max**2 - allocated_xy**2, 0.0)))
        thr_xy_max = math.sqrt(max(thr_max**2 - thr_sp[2] ** 2, 0.0))
        if xy_norm > thr_xy_max:
            thr_sp[:2] = thr_sp[:2] / xy_norm * thr_xy_max
        # tracking anti-windup, horizontal
        acc_xy_produced = thr_sp[:2] * (G_M_S2 / self.hover_thrust)
        acc_xy = acc_sp[:2]
        acc_limited = acc_xy_produced if acc_xy @ acc_xy > acc_xy_produced @ acc_xy_produced else acc_xy
        vel_err[:2] = vel_err[:2] - (2.0 / gain_p[0]) * (acc_xy - acc_limited)
        self.vel_int += vel_err * gain_i * dt
        # PX4 keeps the vertical integrator within hover thrust terms
        self.vel_int[2] = min(abs(self.vel_int[2]), G_M_S2) * math.copysign(1.0, self.vel_int[2])

        self.last_vel_sp = vel_sp
        self.last_acc_sp = acc_sp
        thrust = float(np.linalg.norm(thr_sp))
        yaw_sp = yaw_rad if math.isnan(sp.yaw_rad) else sp.yaw_rad
        yaw_rate_ff = 0.0 if math.isnan(sp.yaw_rate_rad_s) else sp.yaw_rate_rad_s
        body_z_sp = -thr_sp / thrust if thrust > 1e-6 else np.array([0.0, 0.0, 1.0])
        return AttitudeCommand(body_z_to_matrix(body_z_sp, yaw_sp), thrust, yaw_rate_ff)


def _limit_tilt(body_z: np.ndarray, tilt_max_rad: float) -> np.ndarray:
    """ControlMath::limitTilt: rotate body_z towards vertical so its tilt is at most tilt_max."""
    cos_tilt = body_z[2]
    if cos_tilt >= math.cos(tilt_max_rad):
        return body_z
    xy = math.hypot(body_z[0], body_z[1])
    if xy < 1e-9:
        return np.array([0.0, 0.0, 1.0])
    s = math.sin(tilt_max_rad)
    return np.array([body_z[0] / xy * s, body_z[1] / xy * s, math.cos(tilt_max_rad)])
