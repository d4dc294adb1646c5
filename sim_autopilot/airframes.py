"""Airframe profiles: the physical vehicle the PX4 model flies.

``sih-quadx`` is PX4's SIH airframe 10040 with the SIH_* parameters PX4 SITL reported (tests/data/px4_sih);
``x500`` is the Holybro X500 of PX4's Gazebo model (the paper's vehicle).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .errors import SimError


class AirframeName(enum.StrEnum):
    X500 = "x500"
    SIH_QUADX = "sih-quadx"


@dataclass(frozen=True, slots=True)
class Airframe:
    """Rigid-body and actuator figures of a quadrotor (SI units, body FRD axes)."""

    name: AirframeName
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    thrust_max_n: float  # all rotors together
    torque_max_nm: tuple[float, float, float]  # body torque at normalized command 1 (roll, pitch, yaw)
    motor_time_constant_s: float
    drag_linear_n_per_m_s: float
    drag_quadratic_n_per_m2_s2: float
    size_m: float  # rotor tip to tip, for the report and contact footprint
    motor_offset_m: float  # each motor this far from the centre along both body axes (its arms' span)
    # a downward distance sensor: PX4's AUTO.LAND then crawls the last MPC_LAND_ALT3 (SIH simulates
    # one, src/modules/simulation/simulator_sih/sih.cpp; Gazebo's x500 has none, x500_lidar_down has)
    range_sensor: bool
    feet_half_span_m: float  # the landing gear's four feet, this far from the centre along both axes ...
    cg_above_feet_m: float  # ... and this far below the centre of mass (the motors at its height)

    def contact_points_m(self) -> list[tuple[float, float, float]]:
        """Where the airframe can touch (body FRD, from its centre of mass): its feet, then its motors."""
        a, m, h = self.feet_half_span_m, self.motor_offset_m, self.cg_above_feet_m
        return [(x * a, y * a, h) for x in (1, -1) for y in (1, -1)] + [
            (x * m, y * m, 0.0) for x in (1, -1) for y in (1, -1)
        ]

    @property
    def hover_thrust(self) -> float:
        """Normalized collective thrust that balances gravity (what PX4's hover estimator finds)."""
        return self.mass_kg * 9.80665 / self.thrust_max_n


AIRFRAMES: dict[AirframeName, Airframe] = {
    AirframeName.SIH_QUADX: Airframe(
        name=AirframeName.SIH_QUADX,
        mass_kg=1.0,
        inertia_kg_m2=(0.025, 0.025, 0.030),
        thrust_max_n=4 * 5.0,
        # SIH: L_ROLL = L_PITCH = 0.2 m, T_MAX 5 N, Q_MAX 0.1 Nm. Full normalized torque is taken as
        # +-0.75 per rotor: the figure that reproduces the reference tilt responses
        # (tests/data/px4_sih/summary.md).
        torque_max_nm=(0.2 * 5.0 * 3, 0.2 * 5.0 * 3, 0.1 * 3),
        motor_time_constant_s=0.05,
        drag_linear_n_per_m_s=1.0,
        drag_quadratic_n_per_m2_s2=0.0,
        size_m=0.5,
        motor_offset_m=0.2,  # SIH's L_ROLL = L_PITCH
        range_sensor=True,
        feet_half_span_m=0.15,  # SIH has no landing gear: a small quadrotor's
        cg_above_feet_m=0.10,
    ),
    AirframeName.X500: Airframe(
        name=AirframeName.X500,
        mass_kg=2.0,
        inertia_kg_m2=(0.0217, 0.0217, 0.040),
        thrust_max_n=4 * 8.55,
        torque_max_nm=(0.174 * 8.55 * 2, 0.174 * 8.55 * 2, 0.12 * 2),
        motor_time_constant_s=0.03,
        drag_linear_n_per_m_s=0.25,
        drag_quadratic_n_per_m2_s2=0.05,
        size_m=0.75,  # arms 0.174 m per axis (0.246 m to each motor) and 10-inch props: 2 x (0.246 + 0.127)
        motor_offset_m=0.174,
        range_sensor=False,
        feet_half_span_m=0.14,  # the X500 V2's two skids, about 0.28 m apart and long
        cg_above_feet_m=0.15,
    ),
}


def airframe(name: str) -> Airframe:
    try:
        return AIRFRAMES[AirframeName(name)]
    except ValueError:
        known = ", ".join(a.value for a in AirframeName)
        raise SimError(f"unknown airframe {name!r}; known: {known}") from None
