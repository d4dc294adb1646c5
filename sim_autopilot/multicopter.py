"""Quadrotor truth: rigid body, PX4's attitude and rate controllers, motor lag, drag, contact.

The attitude cascade is PX4's (mc_att_control, mc_rate_control) with its MC_* gains, so the tilt
responds to an attitude setpoint as it does on PX4. Everything is in SI units; positions and
velocities in local NED, rates and torques in body FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .airframes import Airframe
from .params import Params
from .rotation import G_M_S2, cross3, exp_so3, log_so3


@dataclass(frozen=True, slots=True)
class Surface:
    """What is under the vehicle: the height of its top (NED down, m) and how it moves."""

    down_m: float
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate_rad_s: float = 0.0
    pivot_ned_m: tuple[float, float] = (0.0, 0.0)  # the point it turns about (the UGV's centre)
    name: str = "ground"


@dataclass(frozen=True, slots=True)
class Contact:
    """A touchdown: the vehicle came to rest on ``surface`` with ``rel_speed_m_s``."""

    surface: Surface
    rel_vel_ned_m_s: tuple[float, float, float]

    @property
    def rel_speed_m_s(self) -> float:
        return math.sqrt(sum(v * v for v in self.rel_vel_ned_m_s))


@dataclass(slots=True)
class AttitudeCommand:
    """What the position controller asks of the attitude loop: an attitude and a collective thrust."""

    attitude_sp: np.ndarray  # 3x3, body -> NED
    thrust_norm: float  # 0..1 of the airframe's total thrust
    yaw_rate_ff_rad_s: float = 0.0


@dataclass
class MulticopterTruth:
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_ned_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    rate_body_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    grounded: bool = True
    surface: Surface = field(default_factory=lambda: Surface(0.0))


class Multicopter:
    """A quadrotor airframe flown by PX4's attitude and rate controllers."""

    def __init__(self, frame: Airframe, params: Params, pos_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0):
        self.frame = frame
        self.params = params
        self.truth = MulticopterTruth(pos_ned_m=np.array(pos_ned_m, dtype=float))
        self.truth.rot = exp_so3(np.array([0.0, 0.0, yaw_rad]))
        self.truth.surface = Surface(float(pos_ned_m[2]))
        self._inertia = np.array(frame.inertia_kg_m2)
        self._torque_max = np.array(frame.torque_max_nm)
        self._thrust_act = 0.0
        self._torque_act = np.zeros(3)
        self._rate_int = np.zeros(3)
        self._prev_rate = np.zeros(3)
        self._att_gain = np.zeros(3)
        self._rate_p = np.zeros(3)
        self._rate_i = np.zeros(3)
        self._rate_d = np.zeros(3)
        self._rate_max = np.zeros(3)
        self.reload_params()

    def reload_params(self) -> None:
        p = self.params
        self._att_gain = np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]])
        self._rate_p = np.array([p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]])
        self._rate_i = np.array([p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]])
        self._rate_d = np.array([p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], 0.0])
        self._rate_max = np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])

    # -- controllers -------------------------------------------------------------------------
    def _rate_setpoint(self, cmd: AttitudeCommand) -> np.ndarray:
        """mc_att_control: rotation error -> body rate setpoint (tilt first, yaw weighted)."""
        err = log_so3(self.truth.rot.T @ cmd.attitude_sp)
        rate_sp = self._att_gain * err
        rate_sp[2] += cmd.yaw_rate_ff_rad_s
        return np.minimum(np.maximum(rate_sp, -self._rate_max), self._rate_max)  # np.clip: 2x slower

    def _torque_command(self, rate_sp: np.ndarray, dt: float, airborne: bool) -> np.ndarray:
        """mc_rate_control: PID on body rates, output normalized torque in [-1, 1]."""
        rate = self.truth.rate_body_rad_s
        rate_dot = (rate - self._prev_rate) / dt
        self._prev_rate = rate.copy()
        err = rate_sp - rate
        out = self._rate_p * err + self._rate_int - self._rate_d * rate_dot
        saturated = np.abs(out) >= 1.0
        if airborne:  # PX4 freezes the rate integrator while landed
            grow = ~saturated | (np.sign(err) != np.sign(out))
            self._rate_int = np.minimum(
                np.maximum(self._rate_int + np.where(grow, self._rate_i * err * dt, 0.0), -0.3), 0.3
            )
        return np.minimum(np.maximum(out, -1.0), 1.0)

    # -- physics -----------------------------------------------------------------------------
    def step(
        self,
        dt: float,
        cmd: AttitudeCommand | None,
        wind_ned_m_s: np.ndarray,
        surface: Surface,
    ) -> Contact | None:
        """Advance the truth by dt. ``cmd`` None means disarmed (motors stopped)."""
        tr = self.truth
        tau = self.frame.motor_time_constant_s
        alpha = dt / (tau + dt)
        if cmd is None:
            thrust_sp, torque_sp = 0.0, np.zeros(3)
            self._rate_int[:] = 0.0
        else:
            thrust_sp = min(max(cmd.thrust_norm, 0.0), 1.0)
            torque_sp = self._torque_command(self._rate_setpoint(cmd), dt, not tr.grounded)
        self._thrust_act += alpha * (thrust_sp - self._thrust_act)
        self._torque_act += alpha * (torque_sp - self._torque_act)

        m = self.frame.mass_kg
        body_z = tr.rot[:, 2]
        thrust_n = self._thrust_act * self.frame.thrust_max_n
        v_air = tr.vel_ned_m_s - wind_ned_m_s
        speed_air = math.sqrt(float(v_air @ v_air))
        drag = -(self.frame.drag_linear_n_per_m_s + self.frame.drag_quadratic_n_per_m2_s2 * speed_air) * v_air
        force = -thrust_n * body_z + drag + np.array([0.0, 0.0, m * G_M_S2])
        acc = force / m

        if tr.grounded and surface.down_m > tr.pos_ned_m[2] + 0.02:
            tr.grounded = False  # the surface went away from under the vehicle (off the deck's edge)
        if tr.grounded:
            return self._step_grounded(dt, acc, surface)
        torque = self._torque_act * self._torque_max
        w = tr.rate_body_rad_s
        w_dot = (torque - cross3(w, self._inertia * w)) / self._inertia
        tr.rate_body_rad_s = w + w_dot * dt
        tr.rot = tr.rot @ exp_so3(tr.rate_body_rad_s * dt)
        tr.acc_ned_m_s2 = acc
        tr.vel_ned_m_s = tr.vel_ned_m_s + acc * dt
        tr.pos_ned_m = tr.pos_ned_m + tr.vel_ned_m_s * dt
        if tr.pos_ned_m[2] >= surface.down_m and tr.vel_ned_m_s[2] >= 0.0:
            rel = tuple(float(v) for v in tr.vel_ned_m_s - np.array(surface.vel_ned_m_s))
            self._settle_on(surface)
            return Contact(surface=surface, rel_vel_ned_m_s=rel)
        tr.surface = surface
        return None

    def _settle_on(self, surface: Surface) -> None:
        tr = self.truth
        tr.grounded = True
        tr.surface = surface
        tr.pos_ned_m[2] = surface.down_m
        tr.vel_ned_m_s = np.array(surface.vel_ned_m_s, dtype=float)
        tr.acc_ned_m_s2 = np.zeros(3)
        yaw = math.atan2(tr.rot[1, 0], tr.rot[0, 0])
        tr.rot = exp_so3(np.array([0.0, 0.0, yaw]))
        tr.rate_body_rad_s = np.zeros(3)

    def _step_grounded(self, dt: float, acc: np.ndarray, surface: Surface) -> None:
        """Resting on a surface: carried along by it until the thrust lifts the vehicle off."""
        tr = self.truth
        if acc[2] < -1e-3:  # net upward force: lift off with the surface's velocity
            tr.grounded = False
            tr.vel_ned_m_s = np.array(surface.vel_ned_m_s, dtype=float) + acc * dt
            tr.pos_ned_m = tr.pos_ned_m + tr.vel_ned_m_s * dt
            tr.surface = surface
            return
        # ride the surface: translate with it and turn about its pivot
        sv = np.array(surface.vel_ned_m_s, dtype=float)
        rel_n = tr.pos_ned_m[0] - surface.pivot_ned_m[0]
        rel_e = tr.pos_ned_m[1] - surface.pivot_ned_m[1]
        dpsi = surface.yaw_rate_rad_s * dt
        c, s = math.cos(dpsi), math.sin(dpsi)
        tr.pos_ned_m[0] = surface.pivot_ned_m[0] + c * rel_n - s * rel_e + sv[0] * dt
        tr.pos_ned_m[1] = surface.pivot_ned_m[1] + s * rel_n + c * rel_e + sv[1] * dt
        tr.pos_ned_m[2] = surface.down_m
        tr.vel_ned_m_s = sv + surface.yaw_rate_rad_s * np.array([-rel_e, rel_n, 0.0])
        tr.vel_ned_m_s[2] = sv[2]
        if dpsi:
            tr.rot = exp_so3(np.array([0.0, 0.0, dpsi])) @ tr.rot
        tr.acc_ned_m_s2 = np.zeros(3)
        tr.surface = surface
        return None

    @property
    def thrust_actual(self) -> float:
        return self._thrust_act
