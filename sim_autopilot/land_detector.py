"""PX4's multicopter land detector, reduced to the delays measured on real PX4.

PX4 goes ground_contact -> maybe_landed -> landed in 1 s steps after the vertical motion stops;
measured from the true touchdown to "Landing detected" that is 4.3-4.6 s on PX4 SITL. Contact only
counts while PX4's own conditions for it hold (src/modules/land_detector/MulticopterLandDetector.cpp,
_get_ground_contact_state): the EKF's horizontal speed at most LNDMC_XY_VEL_MAX (so on a deck moving
faster it never fires), its vertical speed at most LNDMC_Z_VEL_MAX, and, where PX4 controls the
climb rate, a commanded descent of at least 1.1 x LNDMC_Z_VEL_MAX. (PX4 drops the last condition
once maybe_landed; here it holds to the end, which matters only for a descent stopped in the last
second or two.)
"""

from __future__ import annotations

from dataclasses import dataclass

LAND_DETECT_DELAY_S = 4.4  # true touchdown -> landed
AIRBORNE_CONFIRM_S = 0.3  # true liftoff -> not landed (when the thrust did not already say so)


@dataclass
class LandDetector:
    landed: bool = True
    delay_s: float = LAND_DETECT_DELAY_S
    _contact_since_s: float | None = None
    _airborne_since_s: float | None = None

    def update(
        self, t_s: float, armed: bool, truly_grounded: bool, wants_takeoff: bool, contact_ok: bool = True
    ) -> str | None:
        """Advance; return "landed" or "takeoff" on a change, else None.

        ``wants_takeoff``: the setpoint asks to climb, which is how PX4 declares a takeoff before
        the vehicle has actually moved. ``contact_ok``: PX4's conditions for ground contact besides
        the contact itself (still, by its estimate, and told to descend) hold.
        """
        if not armed:
            self._contact_since_s = None
            self._airborne_since_s = None
            changed = not self.landed
            self.landed = True
            return "landed" if changed else None
        if self.landed:
            self._airborne_since_s = None if truly_grounded else (self._airborne_since_s or t_s)
            airborne = (
                self._airborne_since_s is not None and t_s - self._airborne_since_s >= AIRBORNE_CONFIRM_S
            )
            if wants_takeoff or airborne:
                self.landed = False
                self._contact_since_s = None
                return "takeoff"
            return None
        if truly_grounded and contact_ok:
            if self._contact_since_s is None:
                self._contact_since_s = t_s
            if t_s - self._contact_since_s >= self.delay_s:
                self.landed = True
                return "landed"
        else:
            self._contact_since_s = None
        return None
