"""PX4's failsafe actions, and which parameter value selects which (PX4-Autopilot,
src/modules/commander/failsafe/failsafe.cpp and failsafe_base.h).

Several conditions can be active at once (the offboard signal lost, then the ground station's
link too): PX4 flies the most severe of their actions, in the order of FailsafeBase::Action.
"""

from __future__ import annotations

import enum

from .modes import FlightMode


class Action(enum.IntEnum):
    """FailsafeBase::Action, in PX4's order: the higher wins."""

    NONE = 0
    FALLBACK_POSCTL = 2
    FALLBACK_ALTCTL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DISARM = 9
    TERMINATE = 10


# COM_OBL_RC_ACT (Failsafe::fromOffboardLossActParam); values outside it act as 0
OFFBOARD_LOSS = {
    0: Action.FALLBACK_POSCTL,
    1: Action.FALLBACK_ALTCTL,
    2: Action.FALLBACK_STAB,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.HOLD,
    6: Action.TERMINATE,
    7: Action.DISARM,
}
# COM_LOW_BAT_ACT at the critical level (Failsafe::fromBatteryWarningActParam: 1 Return, 2 Land,
# 3 Return at critical and Land at emergency); 0 and others only warn. PX4 defers it: Hold first, for
# COM_FAIL_ACT_T (FailsafeBase, framework.cpp: "Failsafe activated: entering Hold for 5 seconds")
BATTERY_CRITICAL = {1: Action.RTL, 2: Action.LAND, 3: Action.RTL}
# NAV_DLL_ACT and NAV_RCL_ACT (Failsafe::fromNavDllOrRclActParam); others: no action
LINK_LOSS = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.DISARM}

# COM_RCL_EXCEPT (and COM_DLL_EXCEPT) bits (Failsafe::isFailsafeIgnored)
EXCEPT_MISSION, EXCEPT_AUTO_MODES, EXCEPT_OFFBOARD = 1, 2, 4
_EXCEPTION_BIT = {
    FlightMode.MISSION: EXCEPT_MISSION,
    FlightMode.HOLD: EXCEPT_AUTO_MODES,
    FlightMode.TAKEOFF: EXCEPT_AUTO_MODES,
    FlightMode.LAND: EXCEPT_AUTO_MODES,
    FlightMode.RTL: EXCEPT_AUTO_MODES,
    FlightMode.OFFBOARD: EXCEPT_OFFBOARD,
}

# the mode each action flies. The manual fallbacks with no stick input (there is no RC here) hold
# their position and descend, as PX4 SITL's Position fallback did after an offboard loss
MODE = {
    Action.FALLBACK_POSCTL: FlightMode.POSCTL,
    Action.FALLBACK_ALTCTL: FlightMode.ALTCTL,
    Action.FALLBACK_STAB: FlightMode.STABILIZED,
    Action.HOLD: FlightMode.HOLD,
    Action.RTL: FlightMode.RTL,
    Action.LAND: FlightMode.LAND,
}


def ignored(user_mode: FlightMode, exception_mask: int) -> bool:
    """The link-loss exception mask (COM_RCL_EXCEPT) excepts the mode the user chose."""
    return bool(exception_mask & _EXCEPTION_BIT.get(user_mode, 0))
