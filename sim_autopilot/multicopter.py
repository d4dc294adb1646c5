"""Quadrotor truth: rigid body, PX4's attitude and rate controllers, motor lag, drag, contact
(sim_autopilot/contact.py: on its feet, with friction).

The attitude cascade is PX4's (mc_att_control, mc_rate_control) with its MC_* gains, so the tilt
responds to an attitude setpoint as it does on PX4. Everything is in SI units; positions and
velocities in local NED, rates and torques in body FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .airframes import Airframe
from .contact import CLEAR_M, NEAR_M, SUBSTEP_S, ContactModel, ContactParams
from .params import Params
from .rotation import G_M_S2, Mat3, Vec3, exp_so3, exp_so3_flat, log_so3_flat, mat_mul, tilt_deg, transpose

REST_M_S = 1e-4  # a disarmed vehicle on a still surface moving slower than this (and turning): at rest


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
    """A touchdown: the vehicle's first contact with ``surface`` after being clear of it, moving at
    ``rel_vel_ned_m_s`` relative to the surface under its centre."""

    surface: Surface
    rel_vel_ned_m_s: tuple[float, float, float]
    tilt_deg: float = 0.0  # from level as it touched

    @property
    def rel_speed_m_s(self) -> float:
        return math.sqrt(sum(v * v for v in self.rel_vel_ned_m_s))


@dataclass(slots=True)
class AttitudeCommand:
    """What the position controller asks of the attitude loop: an attitude and a collective thrust."""

    attitude_flat: Mat3  # the attitude setpoint, body -> NED, row-major
    thrust_norm: float  # 0..1 of the airframe's total thrust
    yaw_rate_ff_rad_s: float = 0.0


@dataclass
class MulticopterTruth:
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_ned_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    rate_body_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    grounded: bool = True  # touching a surface (until every point is CLEAR_M above it)
    surface: Surface = field(default_factory=lambda: Surface(0.0))


def desaturate(thrust: float, torque: Vec3) -> tuple[float, Vec3]:
    """PX4's mixer without airmode (MC_AIRMODE 0, ControlAllocationSequentialDesaturation.cpp,
    mixAirmodeDisabled): a motor over full thrust lowers the collective (never raises it), one under
    zero lowers roll and pitch; yaw gets what room is left. A quadrotor's motors run at the collective
    plus or minus half the normalized torques, so at MPC_THR_MIN (0.12) roll and pitch together get
    0.24 of their full torque."""
    tx, ty, tz = torque
    rp = abs(tx) + abs(ty)
    thrust = min(thrust, 1.0 - 0.5 * rp)  # the highest motor at full
    room = 2.0 * max(thrust, 0.0)  # the lowest motor at zero
    if rp > room:
        k = room / rp
        tx, ty, rp = tx * k, ty * k, room
    yaw_room = max(min(room, 2.0 * (1.0 - thrust)) - rp, 0.0)
    return thrust, (tx, ty, min(max(tz, -yaw_room), yaw_room))


class Multicopter:
    """A quadrotor airframe flown by PX4's attitude and rate controllers."""

    def __init__(
        self,
        frame: Airframe,
        params: Params,
        pos_ned_m=(0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        contact: ContactParams | None = None,
    ):
        self.frame = frame
        self.contact = ContactModel(frame.contact_points_m(), frame.mass_kg, contact or ContactParams())
        self._settled = False  # at rest on its loaded springs after the last step
        self.params = params
        self.truth = MulticopterTruth(pos_ned_m=np.array(pos_ned_m, dtype=float))
        self.truth.rot = exp_so3(np.array([0.0, 0.0, yaw_rad]))
        self.truth.surface = Surface(float(pos_ned_m[2]))
        self._thrust_act = 0.0
        self._torque_act: Vec3 = (0.0, 0.0, 0.0)
        self._rate_int: Vec3 = (0.0, 0.0, 0.0)
        self._prev_rate: Vec3 = (0.0, 0.0, 0.0)
        self.reload_params()

    def reload_params(self) -> None:
        p = self.params
        self._att_gain = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self._rate_p = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self._rate_i = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self._rate_d = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], 0.0)
        self._rate_max = tuple(
            math.radians(p[k]) for k in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
        )

    # -- controllers (plain floats: numpy costs more than the arithmetic on 3-vectors) ----------
    def _rate_setpoint(self, rot: Mat3, cmd: AttitudeCommand) -> Vec3:
        """mc_att_control: rotation error -> body rate setpoint (tilt first, yaw weighted)."""
        ex, ey, ez = log_so3_flat(mat_mul(transpose(rot), cmd.attitude_flat))
        (kx, ky, kz), (mx, my, mz) = self._att_gain, self._rate_max
        return (
            min(max(kx * ex, -mx), mx),
            min(max(ky * ey, -my), my),
            min(max(kz * ez + cmd.yaw_rate_ff_rad_s, -mz), mz),
        )

    def _torque_command(self, rate: Vec3, rate_sp: Vec3, dt: float, airborne: bool) -> Vec3:
        """mc_rate_control: PID on body rates, output normalized torque in [-1, 1]."""
        out3, int3 = [0.0, 0.0, 0.0], list(self._rate_int)
        for i in (0, 1, 2):
            err = rate_sp[i] - rate[i]
            out = self._rate_p[i] * err + int3[i] - self._rate_d[i] * (rate[i] - self._prev_rate[i]) / dt
            # PX4 freezes the rate integrator while landed, and while saturated in the error's direction
            if airborne and (-1.0 < out < 1.0 or (err > 0) != (out > 0) or (err < 0) != (out < 0)):
                int3[i] = min(max(int3[i] + self._rate_i[i] * err * dt, -0.3), 0.3)
            out3[i] = min(max(out, -1.0), 1.0)
        self._prev_rate = rate
        self._rate_int = tuple(int3)
        return out3[0], out3[1], out3[2]

    # -- physics -----------------------------------------------------------------------------
    def step(
        self,
        dt: float,
        cmd: AttitudeCommand | None,
        wind_ned_m_s: tuple[float, float, float],
        surface: Surface,
    ) -> Contact | None:
        """Advance the truth by dt; a touchdown (the first contact after being clear of every
        surface) is returned. ``cmd`` None means disarmed (motors stopped)."""
        tr = self.truth
        fr = self.frame
        rot = tuple(tr.rot.ravel().tolist())
        rate = tuple(tr.rate_body_rad_s.tolist())
        alpha = dt / (fr.motor_time_constant_s + dt)
        if cmd is None:
            thrust_sp, (tx, ty, tz) = 0.0, (0.0, 0.0, 0.0)
            self._rate_int = (0.0, 0.0, 0.0)
        else:
            thrust_sp = min(max(cmd.thrust_norm, 0.0), 1.0)
            tx, ty, tz = self._torque_command(rate, self._rate_setpoint(rot, cmd), dt, not tr.grounded)
            thrust_sp, (tx, ty, tz) = desaturate(thrust_sp, (tx, ty, tz))
        self._thrust_act += alpha * (thrust_sp - self._thrust_act)
        ux, uy, uz = self._torque_act  # normalized torque, after the motors' lag
        ux, uy, uz = ux + alpha * (tx - ux), uy + alpha * (ty - uy), uz + alpha * (tz - uz)
        self._torque_act = (ux, uy, uz)

        if cmd is None and self._settled and self._at_rest(surface, wind_ned_m_s):
            tr.surface = surface
            return None  # disarmed, settled on a still surface, the wind well within its grip
        # the state is the centre of mass's, which rests at the surface's height (every height in
        # the simulator counts from there); the feet touch a plane cg_above_feet_m below it
        cg = tr.pos_ned_m.tolist()
        v = tr.vel_ned_m_s.tolist()
        wx, wy, wz = rate
        plane_m = surface.down_m + fr.cg_above_feet_m
        near = tr.grounded or self.contact.lowest_m(rot, cg, plane_m) < NEAR_M + max(v[2], 0.0) * dt
        substeps = max(1, math.ceil(dt / SUBSTEP_S - 1e-9)) if near else 1
        if not near:
            self.contact.release()
        sub = dt / substeps

        m = fr.mass_kg
        thrust_n = self._thrust_act * fr.thrust_max_n
        (ix, iy, iz), (qx, qy, qz) = fr.inertia_kg_m2, fr.torque_max_nm
        wn, we, wd = wind_ned_m_s
        touchdown: Contact | None = None
        acc = (0.0, 0.0, 0.0)
        (qn, qe), (sn, se, _) = surface.pivot_ned_m, surface.vel_ned_m_s
        touching = False
        for k in range(substeps):
            pivot = (qn + sn * (k + 0.5) * sub, qe + se * (k + 0.5) * sub)  # the deck's centre, mid-substep
            an, ae, ad = v[0] - wn, v[1] - we, v[2] - wd  # airspeed
            drag_k = fr.drag_linear_n_per_m_s + fr.drag_quadratic_n_per_m2_s2 * math.sqrt(
                an * an + ae * ae + ad * ad
            )
            fn, fe, fd = (
                -thrust_n * rot[2] - drag_k * an,
                -thrust_n * rot[5] - drag_k * ae,
                -thrust_n * rot[8] - drag_k * ad,
            )
            cx = cy = cz = 0.0
            if near:
                c = self.contact.forces(rot, cg, v, (wx, wy, wz), surface, pivot, plane_m, sub)
                touching = c.touching
                fn, fe, fd = fn + c.force_ned_n[0], fe + c.force_ned_n[1], fd + c.force_ned_n[2]
                cx, cy, cz = c.torque_body_nm
                if not tr.grounded and c.touching:
                    tr.grounded = True
                    touchdown = self._touchdown(rot, cg, v, surface, pivot)
                elif tr.grounded and not c.touching and c.clearance_m > CLEAR_M:
                    tr.grounded = False  # clear of it: lifted off, or hopped
            hx, hy, hz = ix * wx, iy * wy, iz * wz  # angular momentum; w x h is the gyroscopic torque
            gx, gy, gz = wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx
            wx = wx + (ux * qx + cx - gx) / ix * sub
            wy = wy + (uy * qy + cy - gy) / iy * sub
            wz = wz + (uz * qz + cz - gz) / iz * sub
            rot = mat_mul(rot, exp_so3_flat((wx * sub, wy * sub, wz * sub)))
            acc = (fn / m, fe / m, fd / m + G_M_S2)
            v = [v[0] + acc[0] * sub, v[1] + acc[1] * sub, v[2] + acc[2] * sub]
            cg = [cg[0] + v[0] * sub, cg[1] + v[1] * sub, cg[2] + v[2] * sub]
        tr.rate_body_rad_s = np.array((wx, wy, wz))
        tr.rot = np.array(rot).reshape(3, 3)
        tr.acc_ned_m_s2 = np.array(acc)
        tr.pos_ned_m = np.array(cg)
        tr.vel_ned_m_s = np.array(v)
        calm = max(map(abs, (*v, wx, wy, wz))) < REST_M_S
        self._settled = tr.grounded and touching and calm  # resting on its loaded springs
        tr.surface = surface
        return touchdown

    def _at_rest(self, surface: Surface, wind_ned_m_s) -> bool:
        """Nothing can move it: the motors still, the surface still, the wind's drag well within the
        friction that holds it."""
        fr, p = self.frame, self.contact.params
        if any(surface.vel_ned_m_s) or surface.yaw_rate_rad_s or self._thrust_act > 1e-6:
            return False
        if max(map(abs, self._torque_act)) > 1e-6:
            return False
        wind = math.hypot(wind_ned_m_s[0], wind_ned_m_s[1])
        drag_n = (fr.drag_linear_n_per_m_s + fr.drag_quadratic_n_per_m2_s2 * wind) * wind
        return drag_n < 0.25 * p.friction * fr.mass_kg * G_M_S2

    @staticmethod
    def _touchdown(rot: Mat3, cg: list[float], vel: list[float], surface: Surface, pivot) -> Contact:
        """The contact as it began: the vehicle's velocity relative to the surface under it (the
        deck's own, turning about its centre)."""
        pn, pe, pd = vel
        (vn, ve, sd), w = surface.vel_ned_m_s, surface.yaw_rate_rad_s
        sn, se = vn - w * (cg[1] - pivot[1]), ve + w * (cg[0] - pivot[0])
        return Contact(
            surface=surface, rel_vel_ned_m_s=(pn - sn, pe - se, pd - sd), tilt_deg=tilt_deg(rot[8])
        )
