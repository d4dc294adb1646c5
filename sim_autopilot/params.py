"""PX4 parameters the emulator honours, with the defaults read off real PX4 SITL (PARAM_VALUE).

Values are kept as PX4 sends them in PARAM_VALUE: a name of at most 16 characters, a float value
and a MAVLink type (REAL32 or INT32).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class ParamType(enum.IntEnum):
    """MAV_PARAM_TYPE values used by PX4."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    type: ParamType = ParamType.REAL32


_R, _I = ParamType.REAL32, ParamType.INT32
PX4_DEFAULTS: tuple[ParamSpec, ...] = (
    ParamSpec("MIS_TAKEOFF_ALT", 2.5),
    ParamSpec("MPC_TKO_SPEED", 1.5),
    ParamSpec("MPC_TKO_RAMP_T", 3.0),
    ParamSpec("MPC_LAND_SPEED", 0.7),
    ParamSpec("MPC_LAND_ALT1", 10.0),
    ParamSpec("MPC_LAND_ALT2", 5.0),
    ParamSpec("MPC_LAND_ALT3", 1.0),
    ParamSpec("MPC_LAND_CRWL", 0.3),
    ParamSpec("MPC_XY_VEL_MAX", 12.0),
    ParamSpec("MPC_XY_CRUISE", 5.0),
    ParamSpec("MPC_ACC_HOR", 3.0),
    ParamSpec("MPC_ACC_HOR_MAX", 5.0),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5),
    ParamSpec("MPC_Z_V_AUTO_DN", 1.5),
    ParamSpec("MPC_ACC_UP_MAX", 4.0),
    ParamSpec("MPC_ACC_DOWN_MAX", 3.0),
    ParamSpec("MPC_JERK_AUTO", 4.0),
    ParamSpec("MPC_JERK_MAX", 8.0),
    ParamSpec("MPC_XY_P", 0.95),
    ParamSpec("MPC_XY_VEL_P_ACC", 1.8),
    ParamSpec("MPC_XY_VEL_I_ACC", 0.4),
    ParamSpec("MPC_XY_VEL_D_ACC", 0.2),
    ParamSpec("MPC_Z_P", 1.0),
    ParamSpec("MPC_Z_VEL_P_ACC", 4.0),
    ParamSpec("MPC_Z_VEL_I_ACC", 2.0),
    ParamSpec("MPC_Z_VEL_D_ACC", 0.0),
    ParamSpec("MPC_THR_HOVER", 0.5),
    ParamSpec("MPC_THR_MIN", 0.12),
    ParamSpec("MPC_THR_MAX", 1.0),
    ParamSpec("MPC_THR_XY_MARG", 0.3),
    ParamSpec("MPC_TILTMAX_AIR", 45.0),
    ParamSpec("MPC_TILTMAX_LND", 12.0),
    ParamSpec("MPC_VELD_LP", 5.0),
    ParamSpec("MPC_YAWRAUTO_MAX", 45.0),
    ParamSpec("MPC_USE_HTE", 1, _I),
    ParamSpec("MPC_POS_MODE", 4, _I),
    ParamSpec("MC_ROLL_P", 6.5),
    ParamSpec("MC_PITCH_P", 6.5),
    ParamSpec("MC_YAW_P", 2.8),
    ParamSpec("MC_ROLLRATE_P", 0.15),
    ParamSpec("MC_PITCHRATE_P", 0.15),
    ParamSpec("MC_YAWRATE_P", 0.2),
    ParamSpec("MC_ROLLRATE_I", 0.2),
    ParamSpec("MC_PITCHRATE_I", 0.2),
    ParamSpec("MC_YAWRATE_I", 0.1),
    ParamSpec("MC_ROLLRATE_D", 0.003),
    ParamSpec("MC_PITCHRATE_D", 0.003),
    ParamSpec("MC_ROLLRATE_MAX", 220.0),
    ParamSpec("MC_PITCHRATE_MAX", 220.0),
    ParamSpec("MC_YAWRATE_MAX", 200.0),
    ParamSpec("COM_OF_LOSS_T", 1.0),
    ParamSpec("COM_OBL_RC_ACT", 0, _I),
    ParamSpec("COM_OBC_LOSS_T", 5.0),
    ParamSpec("COM_FAIL_ACT_T", 5.0),
    ParamSpec("COM_LOW_BAT_ACT", 3, _I),
    ParamSpec("BAT_CRIT_THR", 0.07),
    ParamSpec("COM_DISARM_LAND", 2.0),
    ParamSpec("COM_DISARM_PRFLT", 10.0),
    ParamSpec("COM_SPOOLUP_TIME", 1.0),
    ParamSpec("COM_RC_IN_MODE", 1, _I),
    ParamSpec("COM_RC_LOSS_T", 0.5),
    ParamSpec("COM_RCL_EXCEPT", 0, _I),
    ParamSpec("COM_DL_LOSS_T", 10, _I),
    ParamSpec("COM_ARM_WO_GPS", 1, _I),
    ParamSpec("NAV_ACC_RAD", 2.0),
    ParamSpec("NAV_MC_ALT_RAD", 0.8),
    ParamSpec("NAV_RCL_ACT", 2, _I),
    ParamSpec("NAV_DLL_ACT", 0, _I),
    ParamSpec("LNDMC_XY_VEL_MAX", 1.5),
    ParamSpec("LNDMC_Z_VEL_MAX", 0.25),
    ParamSpec("LNDMC_ROT_MAX", 20.0),
    ParamSpec("LNDMC_TRIG_TIME", 1.0),
    ParamSpec("RTL_RETURN_ALT", 30.0),
    # precision landing (src/modules/navigator/precland_params.c) and its estimator
    # (src/modules/landing_target_estimator/landing_target_estimator_params.c)
    ParamSpec("PLD_BTOUT", 5.0),
    ParamSpec("PLD_HACC_RAD", 0.2),
    ParamSpec("PLD_FAPPR_ALT", 0.1),
    ParamSpec("PLD_SRCH_ALT", 10.0),
    ParamSpec("PLD_SRCH_TOUT", 10.0),
    ParamSpec("PLD_MAX_SRCH", 3, _I),
    ParamSpec("LTEST_MODE", 0, _I),
    ParamSpec("LTEST_ACC_UNC", 10.0),
    ParamSpec("LTEST_MEAS_UNC", 0.005),
    ParamSpec("LTEST_POS_UNC_IN", 0.1),
    ParamSpec("LTEST_VEL_UNC_IN", 0.1),
    ParamSpec("LTEST_SCALE_X", 1.0),
    ParamSpec("LTEST_SCALE_Y", 1.0),
    ParamSpec("LTEST_SENS_ROT", 2, _I),
    ParamSpec("LTEST_SENS_POS_X", 0.0),
    ParamSpec("LTEST_SENS_POS_Y", 0.0),
    ParamSpec("LTEST_SENS_POS_Z", 0.0),
    ParamSpec("MAV_SYS_ID", 1, _I),
    ParamSpec("MAV_TYPE", 2, _I),
    ParamSpec("SYS_AUTOSTART", 10040, _I),
)


class Params:
    """A vehicle's parameter table: PX4's defaults, overridable by the world file and PARAM_SET."""

    def __init__(
        self, specs: tuple[ParamSpec, ...] = PX4_DEFAULTS, overrides: dict[str, float] | None = None
    ):
        self._specs = {s.name: s for s in specs}
        self._values = {s.name: float(s.default) for s in specs}
        self.version = 0  # counts the changes: a cache of derived values checks it
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def names(self) -> list[str]:
        return list(self._values)

    def type_of(self, name: str) -> ParamType:
        return self._specs[name].type

    def set(self, name: str, value: float) -> None:
        """Set a known parameter; unknown names raise KeyError (PX4 ignores them too)."""
        if name not in self._values:
            raise KeyError(name)
        if self._specs[name].type is ParamType.INT32:
            value = float(round(value))
        self._values[name] = float(value)
        self.version += 1
