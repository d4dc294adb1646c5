"""Offboard setpoints as the behaviour models receive them (already decoded from MAVLink).

NaN marks a field the sender did not set, as in PX4's trajectory_setpoint.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

NAN3 = (math.nan, math.nan, math.nan)


class SetpointFrame(enum.StrEnum):
    LOCAL_NED = "local_ned"  # absolute local NED
    LOCAL_OFFSET_NED = "local_offset_ned"  # position relative to the vehicle, NED axes
    BODY_NED = "body_ned"  # vectors in the vehicle's heading frame (x forward, y right, z down)


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    frame: SetpointFrame
    pos_m: tuple[float, float, float] = NAN3
    vel_m_s: tuple[float, float, float] = NAN3
    acc_m_s2: tuple[float, float, float] = NAN3
    yaw_rad: float = math.nan
    yaw_rate_rad_s: float = math.nan

    def has_any(self) -> bool:
        values = (*self.pos_m, *self.vel_m_s, *self.acc_m_s2, self.yaw_rad, self.yaw_rate_rad_s)
        return any(not math.isnan(v) for v in values)
