"""PX4's multicopter position and velocity controller (PositionControl.cpp), ported.

Setpoints use NaN for "not set" per axis, exactly as PX4's trajectory_setpoint does. The
controller closes its loops on the *estimated* state (what PX4's EKF says), not the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .multicopter import AttitudeCommand
from .params import Params
from .rotation import G_M_S2, Vec3, body_z_to_flat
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


def _nz(x: float) -> float:
    return 0.0 if math.isnan(x) else x


@dataclass
class PositionController:
    """On plain floats per axis: numpy's per-call cost on 3-vectors is more than the arithmetic."""

    params: Params
    hover_thrust: float
    vel_int: Vec3 = (0.0, 0.0, 0.0)
    vel_dot_filt: Vec3 = (0.0, 0.0, 0.0)
    _prev_vel: Vec3 | None = None
    last_vel_sp: Vec3 = (0.0, 0.0, 0.0)
    last_acc_sp: Vec3 = (0.0, 0.0, 0.0)
    _gains_version: int = -1
    _gain_cache: tuple = ()

    def _gains(self) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """Position P and velocity P, I, D per axis, rebuilt only when a parameter changed."""
        p = self.params
        if self._gains_version != p.version:
            self._gains_version = p.version
            self._gain_cache = tuple(
                (p[f"MPC_XY_{k}"], p[f"MPC_XY_{k}"], p[f"MPC_Z_{k}"])
                for k in ("P", "VEL_P_ACC", "VEL_I_ACC", "VEL_D_ACC")
            )
        return self._gain_cache

    def reset(self) -> None:
        self.vel_int = (0.0, 0.0, 0.0)
        self.vel_dot_filt = (0.0, 0.0, 0.0)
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
        pos, vel = pos_ned_m.tolist(), vel_ned_m_s.tolist()
        if self._prev_vel is not None:  # velocity derivative, low-passed at MPC_VELD_LP
            a = dt / (dt + 1.0 / (2 * math.pi * p["MPC_VELD_LP"]))
            self.vel_dot_filt = tuple(
                f + a * ((v - v0) / dt - f)
                for f, v, v0 in zip(self.vel_dot_filt, vel, self._prev_vel, strict=True)
            )
        self._prev_vel = tuple(vel)

        gain_pos, gain_p, gain_i, gain_d = self._gains()
        # position loop -> velocity setpoint (feedforward added per axis where set)
        vel_sp = [
            ff if math.isnan(ps) else k * (ps - x) + _nz(ff)
            for ps, ff, k, x in zip(sp.pos_ned_m, sp.vel_ned_m_s, gain_pos, pos, strict=True)
        ]
        # constrain: horizontal norm, then vertical up/down
        n = math.hypot(vel_sp[0], vel_sp[1])  # NaN when either is NaN
        if n > limits.xy_m_s:
            vel_sp[0] *= limits.xy_m_s / n
            vel_sp[1] *= limits.xy_m_s / n
        if not math.isnan(vel_sp[2]):
            vel_sp[2] = min(max(vel_sp[2], -limits.up_m_s), limits.down_m_s)

        # velocity loop -> acceleration setpoint
        vel_err = [s - v for s, v in zip(vel_sp, vel, strict=True)]
        acc_sp = [
            _nz(ff) if math.isnan(e) else kp * e + i - kd * f + _nz(ff)
            for e, ff, kp, i, kd, f in zip(
                vel_err, sp.acc_ned_m_s2, gain_p, self.vel_int, gain_d, self.vel_dot_filt, strict=True
            )
        ]

        # acceleration -> thrust vector (MPC_ACC_DECOUPLE: tilt from horizontal acceleration only)
        tilt_max = tilt_max_rad if tilt_max_rad is not None else math.radians(p["MPC_TILTMAX_AIR"])
        norm = math.sqrt(acc_sp[0] ** 2 + acc_sp[1] ** 2 + G_M_S2**2)
        body_z = _limit_tilt((-acc_sp[0] / norm, -acc_sp[1] / norm, G_M_S2 / norm), tilt_max)
        thr_min, thr_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        thrust_ned_z = acc_sp[2] * (self.hover_thrust / G_M_S2) - self.hover_thrust
        collective = min(thrust_ned_z / body_z[2], -thr_min)
        thr = [z * collective for z in body_z]

        # anti-windup, vertical
        vel_err = [_nz(e) for e in vel_err]
        if (thr[2] >= -thr_min and vel_err[2] >= 0) or (thr[2] <= -thr_max and vel_err[2] <= 0):
            vel_err[2] = 0.0
        # vertical priority with a horizontal margin, then horizontal saturation
        xy_norm = math.hypot(thr[0], thr[1])
        allocated_xy = min(xy_norm, p["MPC_THR_XY_MARG"])
        thr[2] = max(thr[2], -math.sqrt(max(thr_max**2 - allocated_xy**2, 0.0)))
        thr_xy_max = math.sqrt(max(thr_max**2 - thr[2] ** 2, 0.0))
        if xy_norm > thr_xy_max:
            thr[0] = thr[0] / xy_norm * thr_xy_max
            thr[1] = thr[1] / xy_norm * thr_xy_max
        # tracking anti-windup, horizontal
        k = G_M_S2 / self.hover_thrust
        produced = (thr[0] * k, thr[1] * k)
        if acc_sp[0] ** 2 + acc_sp[1] ** 2 > produced[0] ** 2 + produced[1] ** 2:
            for i in (0, 1):
                vel_err[i] -= (2.0 / gain_p[0]) * (acc_sp[i] - produced[i])
        vi = [v + e * g * dt for v, e, g in zip(self.vel_int, vel_err, gain_i, strict=True)]
        # PX4 keeps the vertical integrator within hover thrust terms
        vi[2] = min(abs(vi[2]), G_M_S2) * math.copysign(1.0, vi[2])
        self.vel_int = tuple(vi)

        self.last_vel_sp = tuple(vel_sp)
        self.last_acc_sp = tuple(acc_sp)
        thrust = math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2)
        yaw_sp = yaw_rad if math.isnan(sp.yaw_rad) else sp.yaw_rad
        yaw_rate_ff = 0.0 if math.isnan(sp.yaw_rate_rad_s) else sp.yaw_rate_rad_s
        body_z_sp = (
            (-thr[0] / thrust, -thr[1] / thrust, -thr[2] / thrust) if thrust > 1e-6 else (0.0, 0.0, 1.0)
        )
        return AttitudeCommand(body_z_to_flat(body_z_sp, yaw_sp), thrust, yaw_rate_ff)


def _limit_tilt(body_z: Vec3, tilt_max_rad: float) -> Vec3:
    """ControlMath::limitTilt: rotate body_z towards vertical so its tilt is at most tilt_max."""
    if body_z[2] >= math.cos(tilt_max_rad):
        return body_z
    xy = math.hypot(body_z[0], body_z[1])
    if xy < 1e-9:
        return (0.0, 0.0, 1.0)
    s = math.sin(tilt_max_rad)
    return (body_z[0] / xy * s, body_z[1] / xy * s, math.cos(tilt_max_rad))
