"""ugv_drive and ugv_goto: the UGV driven in offboard at 100 Hz, stopped (Hold) at the end. Failed or
interrupted: a zero-velocity setpoint only; the MissionManager stops it after the UAV is safe."""

from __future__ import annotations

import math

from ..clock import Clock
from ..errors import ActionError
from ..vehicle.interface import Vehicle
from .common import StaleWatch, Ticker, start_offboard, wait_state, zero_velocity

ARRIVE_M = 0.5
GAIN_PER_S = 0.5


async def _start(ugv: Vehicle, clock: Clock) -> None:
    await wait_state(ugv, clock, lambda s: s.armable, 30.0, "the UGV to be armable")
    if not ugv.state().armed:
        await ugv.arm()
    await start_offboard(ugv, clock, ugv.state().yaw_rad)


async def ugv_drive(
    ugv: Vehicle, clock: Clock, speed_m_s: float, heading_deg: float, duration_s: float
) -> None:
    """A constant velocity over the ground for ``duration_s``, then stop."""
    h = math.radians(heading_deg)
    vel = (speed_m_s * math.cos(h), speed_m_s * math.sin(h), 0.0)
    await _start(ugv, clock)
    ticker, stale = Ticker(clock), StaleWatch(ugv, clock)
    end = clock.now() + duration_s
    try:
        while clock.now() < end:
            stale.check(ugv.state())
            await ugv.set_velocity_ned(vel, h)
            await ticker.wait()
    except BaseException:
        await zero_velocity(ugv)
        raise
    await ugv.hold()


async def ugv_goto(ugv: Vehicle, clock: Clock, target_ne_m: tuple[float, float], speed_m_s: float,
                   timeout_s: float) -> None:  # fmt: skip
    """Drive to a point of the UGV's local frame (P on the distance, limited to the speed), then stop."""
    await _start(ugv, clock)
    ticker, stale = Ticker(clock), StaleWatch(ugv, clock)
    deadline = clock.now() + timeout_s
    try:
        while True:
            st = ugv.state()
            stale.check(st)
            dn, de = target_ne_m[0] - st.pos_ned_m[0], target_ne_m[1] - st.pos_ned_m[1]
            dist = math.hypot(dn, de)
            if dist < ARRIVE_M:
                break
            if clock.now() > deadline:
                raise ActionError(
                    f"ugv_goto {target_ne_m}: not reached within {timeout_s:.0f} s ({dist:.1f} m away)"
                )
            speed = min(speed_m_s, GAIN_PER_S * dist)
            await ugv.set_velocity_ned((dn / dist * speed, de / dist * speed, 0.0), math.atan2(de, dn))
            await ticker.wait()
    except BaseException:
        await zero_velocity(ugv)
        raise
    await ugv.hold()
