"""PX4's multicopter land detector: ground_contact -> maybe_landed -> landed, ported.

From src/modules/land_detector/MulticopterLandDetector.cpp and LandDetector.cpp: each stage's
conditions must hold for LNDMC_TRIG_TIME / 3 before it turns true (SIH's range finder reads down
to 0 m, SIH_DISTSNSR_MIN, so PX4's threefold hysteresis for an invalid distance never applies), and
any stage turns false the moment its conditions fail.

- ground_contact: the thrust setpoint at most MPC_THR_MIN + 0.6 x (hover - MPC_THR_MIN) (the hover
  thrust estimate's relaxed 60 %, MPC_USE_HTE 1), told to descend at least 1.1 x LNDMC_Z_VEL_MAX
  (every mode emulated here controls the climb rate; no longer needed once maybe_landed), the EKF's
  vertical speed at most LNDMC_Z_VEL_MAX (2.5 x once maybe_landed) and its horizontal speed at most
  LNDMC_XY_VEL_MAX (so on a deck moving faster it never fires).
- maybe_landed: the thrust at most MPC_THR_MIN + 0.1 x (hover - MPC_THR_MIN), roll and pitch rates
  under LNDMC_ROT_MAX (2.5 x once maybe_landed), and ground_contact.
- landed: maybe_landed.

mc_pos_control cuts the thrust to MPC_THR_MIN, level, at ground_contact, and to zero once landed
(px4_model.py). Measured on PX4 SITL under an OFFBOARD descent at 0.6 m/s
(scripts/px4_offboard_touchdown.py): the cut 0.64 s after the true touchdown, landed 0.67 s later.
Not ported: the free-fall state (a specific force under 2 m/s^2 for 0.3 s) and the wider
thresholds of the 2 s after landing.

Landed is judged again every cycle, so a landed vehicle that moves (a deck speeding up past
LNDMC_XY_VEL_MAX) is flying again. The takeoff is PX4's as its MAVLink side shows it: "Takeoff
detected" once the setpoint asks to climb, or the vehicle is truly off the ground for
AIRBORNE_CONFIRM_S. The hover thrust is the airframe's true one (PX4's estimate converges to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

AIRBORNE_CONFIRM_S = 0.3  # true liftoff -> not landed (when the thrust did not already say so)
HOVER_THRUST_LOW_FRACTION = 0.6  # ground contact: low thrust, the hover thrust estimate's 60 %
MIN_THRUST_FRACTION = 0.1  # maybe landed: minimal thrust
WIDER_ONCE_MAYBE_LANDED = 2.5
DESCENT_SETPOINT_FACTOR = 1.1  # x LNDMC_Z_VEL_MAX: a commanded descent


@dataclass(frozen=True, slots=True)
class DetectorInputs:
    """One update's inputs, in PX4's terms: its thrust setpoint, its EKF's velocity, its gyro."""

    armed: bool
    thrust: float  # the collective thrust setpoint, 0..1
    hover_thrust: float
    min_thrust: float  # MPC_THR_MIN
    vel_ned_m_s: tuple[float, float, float]  # the EKF's
    rate_xy_rad_s: float  # the norm of the roll and pitch rates
    setpoint_vz_m_s: float  # the trajectory setpoint's vertical velocity (NaN: none)
    truly_grounded: bool  # for the way back only
    wants_takeoff: bool


@dataclass
class _Hysteresis:
    """systemlib::Hysteresis with a delay only on the way to true."""

    state: bool = False
    _since_s: float | None = None

    def update(self, wanted: bool, t_s: float, delay_s: float) -> None:
        if not wanted:
            self.state, self._since_s = False, None
            return
        if self._since_s is None:
            self._since_s = t_s
        if t_s - self._since_s >= delay_s - 1e-9:
            self.state = True


@dataclass
class LandDetector:
    landed: bool = True
    ground_contact: bool = False
    maybe_landed: bool = False
    _gc: _Hysteresis | None = None
    _ml: _Hysteresis | None = None
    _ld: _Hysteresis | None = None
    _airborne_since_s: float | None = None

    def __post_init__(self) -> None:
        self._reset(landed=self.landed)

    def _reset(self, landed: bool) -> None:
        self._gc, self._ml, self._ld = _Hysteresis(landed), _Hysteresis(landed), _Hysteresis(landed)
        self._publish()

    def _publish(self) -> None:
        self.ground_contact, self.maybe_landed, self.landed = self._gc.state, self._ml.state, self._ld.state

    def update(self, t_s: float, x: DetectorInputs, p) -> str | None:
        """Advance with PX4's parameters ``p``; return "landed" or "takeoff" on a change, else None."""
        if not x.armed:
            changed = not self.landed
            self._reset(landed=True)
            self._airborne_since_s = None
            return "landed" if changed else None
        was_landed = self.landed
        if was_landed and self._takeoff(t_s, x):
            return "takeoff"
        if was_landed:  # its thrust is the takeoff's (above, timed as PX4's): judged on its motion
            x = replace(x, thrust=0.0)
        delay_s = p["LNDMC_TRIG_TIME"] / 3.0  # PX4's order: each stage on the one before, this cycle's
        self._gc.update(self._ground_contact_wanted(x, p), t_s, delay_s)
        self._ml.update(self._maybe_landed_wanted(x, p), t_s, delay_s)
        self._ld.update(self._ml.state, t_s, delay_s)
        self._publish()
        if was_landed and not self.landed:  # re-judged every cycle: moving (a deck speeding up), flying
            self._reset(landed=False)
            return "takeoff"
        return "landed" if self.landed and not was_landed else None

    def _ground_contact_wanted(self, x: DetectorInputs, p) -> bool:
        span = x.hover_thrust - x.min_thrust
        low = x.thrust <= x.min_thrust + span * HOVER_THRUST_LOW_FRACTION
        z_max = p["LNDMC_Z_VEL_MAX"] * (WIDER_ONCE_MAYBE_LANDED if self._ml.state else 1.0)
        still = abs(x.vel_ned_m_s[2]) <= z_max and math.hypot(*x.vel_ned_m_s[:2]) <= p["LNDMC_XY_VEL_MAX"]
        vz = x.setpoint_vz_m_s
        descending = not math.isnan(vz) and vz >= DESCENT_SETPOINT_FACTOR * p["LNDMC_Z_VEL_MAX"]
        return low and still and (descending or self._ml.state)

    def _maybe_landed_wanted(self, x: DetectorInputs, p) -> bool:
        minimal = x.thrust <= x.min_thrust + (x.hover_thrust - x.min_thrust) * MIN_THRUST_FRACTION
        rot_max = math.radians(p["LNDMC_ROT_MAX"]) * (WIDER_ONCE_MAYBE_LANDED if self._ml.state else 1.0)
        return minimal and x.rate_xy_rad_s <= rot_max and self._gc.state

    def _takeoff(self, t_s: float, x: DetectorInputs) -> bool:
        self._airborne_since_s = None if x.truly_grounded else (self._airborne_since_s or t_s)
        airborne = self._airborne_since_s is not None and t_s - self._airborne_since_s >= AIRBORNE_CONFIRM_S
        if x.wants_takeoff or airborne:
            self._reset(landed=False)
            return True
        return False
