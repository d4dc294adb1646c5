"""takeoff and goto: PX4's takeoff, and a velocity-commanded goto (a pure function in a shell)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from ..clock import Clock
from ..errors import ActionError
from ..vehicle.geo import home_down_m
from ..vehicle.interface import Vehicle, VehicleState
from .common import StaleWatch, Ticker, landed_and_disarmed, wait_state, zero_velocity

log = logging.getLogger(__name__)


async def takeoff(uav: Vehicle, clock: Clock, altitude_m: float, timeout_s: float) -> None:
    """PX4's takeoff to ``altitude_m`` above home, ending in Hold there. Already in the air (a mission that
    replaced another in flight): nothing to do."""
    if uav.state().in_air:
        log.info("%s: already in the air, no takeoff", uav.name)
        return
    await wait_state(uav, clock, lambda s: s.armable, 30.0, "the vehicle to be armable")
    await uav.arm()
    await uav.takeoff(altitude_m)
    await wait_state(
        uav, clock,
        lambda s: s.in_air and s.flight_mode == "HOLD" and height_above_home_m(s) > altitude_m - 0.6,
        timeout_s, f"the climb to {altitude_m} m",
    )  # fmt: skip


def height_above_home_m(st: VehicleState) -> float:
    return home_down_m(st.origin, st.home) - st.pos_ned_m[2]


@dataclass(frozen=True, slots=True)
class GotoParams:
    speed_m_s: float = 3.0
    gain_per_s: float = 0.8
    arrive_m: float = 0.3
    settle_speed_m_s: float = 0.2


def goto_velocity(pos: tuple[float, float, float], target: tuple[float, float, float], p: GotoParams):
    """NED velocity towards ``target``: proportional, limited to the speed (3D norm)."""
    v = [p.gain_per_s * (t - c) for t, c in zip(target, pos, strict=True)]
    n = math.sqrt(sum(x * x for x in v))
    if n > p.speed_m_s:
        v = [x * p.speed_m_s / n for x in v]
    return tuple(v)


async def goto(uav: Vehicle, clock: Clock, target_ned_m: tuple[float, float, float], timeout_s: float,
               p: GotoParams = GotoParams()) -> None:  # fmt: skip
    """Fly to a local NED point in offboard at 100 Hz; end in Hold there. Failed or interrupted: a
    zero-velocity setpoint, and the caller decides (``zero_velocity``)."""
    yaw = uav.state().yaw_rad
    await uav.set_velocity_ned((0.0, 0.0, 0.0), yaw)
    await uav.start_offboard()
    ticker, stale = Ticker(clock), StaleWatch(uav, clock)
    deadline = clock.now() + timeout_s
    try:
        while True:
            st = uav.state()
            stale.check(st)
            dist = math.dist(st.pos_ned_m, target_ned_m)
            speed = math.sqrt(sum(v * v for v in st.vel_ned_m_s))
            if dist < p.arrive_m and speed < p.settle_speed_m_s:
                break
            if clock.now() > deadline:
                raise ActionError(
                    f"goto {target_ned_m}: not reached within {timeout_s:.0f} s ({dist:.1f} m away)"
                )
            await uav.set_velocity_ned(goto_velocity(st.pos_ned_m, target_ned_m, p), yaw)
            await ticker.wait()
    except BaseException:
        await zero_velocity(uav)
        raise
    await uav.stop_offboard()


async def hold(uav: Vehicle, clock: Clock, duration_s: float) -> None:
    """PX4's Hold (position hold) for a while; the telemetry must stay fresh."""
    await uav.hold()
    stale = StaleWatch(uav, clock)
    end = clock.now() + duration_s
    while clock.now() < end:
        stale.check(uav.state())
        await clock.sleep_until(min(end, clock.now() + 0.1))


async def land(uav: Vehicle, clock: Clock, timeout_s: float) -> None:
    """PX4's Land here; done when it is on the ground and PX4 has disarmed."""
    await uav.land()
    await landed_and_disarmed(uav, clock, timeout_s, "the landing")


async def return_home(uav: Vehicle, clock: Clock, timeout_s: float) -> None:
    """PX4's Return: climb, fly home, land; done when it is on the ground and disarmed."""
    await uav.return_to_launch()
    await landed_and_disarmed(uav, clock, timeout_s, "the return and landing")
