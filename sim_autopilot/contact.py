"""Contact between the quadrotor and what is under it: a rigid body on compliant points, with friction.

The airframe touches at its four feet (its landing gear's corners) and, tipped far enough, at its
four motors. The vehicle's position is its centre of mass's, which rests at the surface's height
(every height in the simulator counts from there: a landed UAV is at the deck's): its feet press on
a contact plane ``cg_above_feet_m`` under the surface's top, so that the centre of mass stands that
high above them and tips as a real one does. Each point in contact pushes back along the surface's
normal as a stiff, damped spring (its static deflection under a quarter of the weight
``deflection_m``, damping ratio ``damping_ratio``) and rubs along it with Coulomb friction
(coefficient ``friction``): while it sticks, a stiff damped spring holds it to where it gripped
(the feet's own give, a fraction of a millimetre under a braking deck, recovered when the force
goes); once that spring would need more than friction allows, it slides, at friction's force.
Nothing is snapped: the vehicle can slide on the deck, bounce off it, rock on its feet and tip
over, and the attitude controller and thrust keep acting on it while it touches; a deck that moves,
brakes or turns carries it along only through the friction at its feet. The contact is evaluated
on 1 ms substeps; a disarmed vehicle at rest on a still surface stays put without them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .rotation import G_M_S2, Mat3, Vec3

SUBSTEP_S = 0.001
NEAR_M = 0.05  # a point this close above the contact plane: the contact's substeps begin
CLEAR_M = 0.002  # no point pushing and every one this far above the plane: off it (lift-off, or a hop)
# a sticking foot's give, per point: as stiff as its normal spring, and damped (soft enough for the
# substeps with the feet 0.15 m under the centre of mass, its rotational mode included)
GRIP_DAMPING_N_S_M = 100.0


@dataclass(frozen=True, slots=True)
class ContactParams:
    """The world file's uav.contact (its defaults there)."""

    friction: float = 0.6
    damping_ratio: float = 0.3
    deflection_m: float = 0.005


@dataclass(frozen=True, slots=True)
class ContactResult:
    force_ned_n: Vec3  # on the centre of mass, world NED
    torque_body_nm: Vec3  # about the centre of mass, body FRD
    touching: bool  # some point pushes on the surface
    clearance_m: float  # the lowest point's height above the contact plane (negative: pressed in)


class ContactModel:
    """The contact points of an airframe (body FRD, from its centre of mass), their forces, and
    where each sticking point gripped."""

    def __init__(self, points_body_m: list[Vec3], mass_kg: float, params: ContactParams):
        self.points = [tuple(p) for p in points_body_m]
        self.params = params
        feet = 4  # the weight rests on the feet
        self.k_n_m = mass_kg * G_M_S2 / feet / params.deflection_m
        self.c_n_s_m = 2.0 * params.damping_ratio * math.sqrt(self.k_n_m * mass_kg / feet)
        self.k_grip_n_m = self.k_n_m
        self.release()

    def release(self) -> None:
        """Every point let go (off the surface)."""
        self._grip = [(0.0, 0.0)] * len(self.points)  # each one's stretch from where it gripped (n, e)

    def lowest_m(self, rot: Mat3, cg_ned_m: Vec3, plane_down_m: float) -> float:
        """The lowest point's height above the contact plane."""
        r = rot
        return min(plane_down_m - (cg_ned_m[2] + r[6] * x + r[7] * y + r[8] * z) for x, y, z in self.points)

    def forces(
        self,
        rot: Mat3,
        cg_ned_m: Vec3,
        vel_ned_m_s: Vec3,
        rate_body_rad_s: Vec3,
        surface,
        pivot_ned_m: tuple[float, float],
        plane_down_m: float,
        dt: float,
    ) -> ContactResult:
        """The surface's push and friction on every point below the contact plane at
        ``plane_down_m``, over the next ``dt``. ``surface``: a multicopter.Surface (its velocity,
        and its yaw rate about ``pivot_ned_m``, where its centre is now)."""
        r = rot
        cn, ce, cd = cg_ned_m
        vn, ve, vd = vel_ned_m_s
        wx, wy, wz = rate_body_rad_s
        sn, se, sd = surface.vel_ned_m_s
        (qn, qe), yaw_rate = pivot_ned_m, surface.yaw_rate_rad_s
        mu, k, c, kg = self.params.friction, self.k_n_m, self.c_n_s_m, self.k_grip_n_m
        fn = fe = fd = 0.0
        tn = te = td = 0.0  # torque, world frame
        touching = False
        lowest = math.inf
        for i, (x, y, z) in enumerate(self.points):
            rn, re, rd = (
                r[0] * x + r[1] * y + r[2] * z,
                r[3] * x + r[4] * y + r[5] * z,
                r[6] * x + r[7] * y + r[8] * z,
            )
            depth = cd + rd - plane_down_m  # below the contact plane
            lowest = min(lowest, -depth)
            # the point's velocity: the body's, plus w x p (body), in world axes
            bx, by, bz = wy * z - wz * y, wz * x - wx * z, wx * y - wy * x
            pvd = vd + r[6] * bx + r[7] * by + r[8] * bz
            normal = k * depth + c * (pvd - sd)
            if depth <= 0.0 or normal <= 0.0:  # clear, or leaving faster than its spring extends
                self._grip[i] = (0.0, 0.0)
                continue
            touching = True
            pvn = vn + r[0] * bx + r[1] * by + r[2] * bz
            pve = ve + r[3] * bx + r[4] * by + r[5] * bz
            pn, pe = cn + rn, ce + re
            un, ue = sn - yaw_rate * (pe - qe), se + yaw_rate * (pn - qn)  # the surface under the point
            slip_n, slip_e = pvn - un, pve - ue
            gn, ge = self._grip[i]
            gn, ge = gn + slip_n * dt, ge + slip_e * dt
            f_n, f_e = -kg * gn - GRIP_DAMPING_N_S_M * slip_n, -kg * ge - GRIP_DAMPING_N_S_M * slip_e
            limit = mu * normal
            f = math.hypot(f_n, f_e)
            if f > limit:  # sliding: friction's force, the grip dragged along with the foot
                f_n, f_e = f_n * limit / f, f_e * limit / f
                g = math.hypot(gn, ge)
                if kg * g > limit:
                    gn, ge = gn * limit / (kg * g), ge * limit / (kg * g)
            self._grip[i] = (gn, ge)
            f_d = -normal
            fn, fe, fd = fn + f_n, fe + f_e, fd + f_d
            tn += re * f_d - rd * f_e
            te += rd * f_n - rn * f_d
            td += rn * f_e - re * f_n
        torque_body = (  # R^T tau_world
            r[0] * tn + r[3] * te + r[6] * td,
            r[1] * tn + r[4] * te + r[7] * td,
            r[2] * tn + r[5] * te + r[8] * td,
        )
        return ContactResult((fn, fe, fd), torque_body, touching, lowest)
