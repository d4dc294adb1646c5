"""A flight on MAVSDK alone, for the protocol tests: take off, fly two offboard velocity legs (north,
then east), hold, land; none of the app's flight path (actions, mission manager) in between.

It runs against the built-in simulator or a real PX4 alike, and returns what it measured from the
vehicle's own telemetry. Every wait has a timeout; the 100 Hz setpoint
loop runs on absolute deadlines and skips, not bursts, when late; on any failure after takeoff
it stops offboard and commands a landing before re-raising.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncGenerator, Callable
from dataclasses import asdict, dataclass, field
from typing import TypeVar

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from offboard_lander.actions.common import Ticker
from offboard_lander.clock import LoopClock
from offboard_lander.errors import LinkError
from offboard_lander.vehicle.discovery import add_connections, ground_station, systems_by_id

log = logging.getLogger(__name__)

SETPOINT_HZ = 100.0
T = TypeVar("T")


async def wait_for(
    stream: AsyncGenerator[T, None], done: Callable[[T], bool], timeout_s: float, what: str
) -> T:
    """Consume ``stream`` until ``done(value)``; LinkError after ``timeout_s``. The stream is closed."""
    last = None
    try:
        async with asyncio.timeout(timeout_s):
            async for value in stream:
                last = value
                if done(value):
                    return value
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.0f} s waiting for {what} (last seen: {last})") from None
    finally:
        with contextlib.suppress(Exception):
            await stream.aclose()
    raise LinkError(f"telemetry ended while waiting for {what}")


async def poll_until(read: Callable, done: Callable, timeout_s: float, what: str, period_s: float = 0.1):
    """Poll a cached getter (``await telemetry.flight_mode()``) until ``done(value)``."""
    value = None
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                value = await read()
                if done(value):
                    return value
                await asyncio.sleep(period_s)
    except TimeoutError:
        raise LinkError(
            f"timed out after {timeout_s:.0f} s waiting for {what} (last seen: {value})"
        ) from None


@dataclass(frozen=True, slots=True)
class DemoPlan:
    altitude_m: float = 5.0
    leg_speed_m_s: float = 2.0
    leg_duration_s: float = 4.0
    settle_s: float = 3.0
    connect_timeout_s: float = 20.0
    health_timeout_s: float = 30.0
    takeoff_timeout_s: float = 40.0
    land_timeout_s: float = 60.0


@dataclass
class Leg:
    axis: str
    commanded_m: float
    flown_m: float
    cross_m: float


@dataclass
class DemoResult:
    legs: list[Leg] = field(default_factory=list)
    modes_seen: list[str] = field(default_factory=list)
    max_relative_altitude_m: float = 0.0
    mode_after_offboard_stop: str = ""
    landed_state_after_land: str = ""
    disarmed_after_land: bool = False
    ugv_moved_m: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


async def _fly_velocity(offboard: OffboardAsync, vel_ned_m_s: tuple[float, float, float], duration_s: float):
    """Stream one velocity setpoint at 100 Hz on absolute deadlines for ``duration_s``."""
    clock = LoopClock()
    ticker = Ticker(clock, 1.0 / SETPOINT_HZ)
    end = clock.now() + duration_s
    sp = VelocityNedYaw(vel_ned_m_s[0], vel_ned_m_s[1], vel_ned_m_s[2], 0.0)
    while clock.now() < end:
        await offboard.set_velocity_ned(sp)
        await ticker.wait()


async def _ned(telemetry: TelemetryAsync) -> tuple[float, float, float]:
    pv = await telemetry.position_velocity_ned()
    return pv.position.north_m, pv.position.east_m, pv.position.down_m


async def _ugv_ne(telemetry: TelemetryAsync) -> tuple[float, float]:
    pv = await telemetry.position_velocity_ned()
    return pv.position.north_m, pv.position.east_m


async def demo_flight(uav_url: str, ugv_url: str | None = None, plan: DemoPlan = DemoPlan()) -> DemoResult:
    result = DemoResult()
    urls = [uav_url] + ([ugv_url] if ugv_url else [])
    async with ground_station() as mavsdk:
        await add_connections(mavsdk, urls)
        systems = await systems_by_id(mavsdk, {1, 2} if ugv_url else {1}, plan.connect_timeout_s)
        uav = systems[1]
        tel, action, offboard = TelemetryAsync(uav), ActionAsync(uav), OffboardAsync(uav)
        ugv_tel = TelemetryAsync(systems[2]) if ugv_url else None

        await wait_for(
            tel.subscribe_health(),
            lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok,
            plan.health_timeout_s,
            "the UAV to be armable with global and home position",
        )
        ugv_start = await _ugv_ne(ugv_tel) if ugv_tel else None

        await action.set_takeoff_altitude(plan.altitude_m)
        await action.arm()
        try:
            await action.takeoff()
            await poll_until(
                tel.position,
                lambda p: p.relative_altitude_m > plan.altitude_m - 0.6,
                plan.takeoff_timeout_s,
                f"the climb to {plan.altitude_m} m",
            )
            await poll_until(tel.flight_mode, lambda m: m == FlightMode.HOLD, 15.0, "Hold after takeoff")
            await _offboard_legs(plan, tel, offboard, result)
            await offboard.stop()
            mode = await poll_until(
                tel.flight_mode, lambda m: m == FlightMode.HOLD, 5.0, "Hold after offboard"
            )
            result.mode_after_offboard_stop = mode.name
        except BaseException:
            log.error("demo flight failed in the air: stopping offboard and landing")
            with contextlib.suppress(Exception):
                await offboard.stop()
            with contextlib.suppress(Exception):
                await action.land()
            raise
        await action.land()
        state = await poll_until(
            tel.landed_state, lambda s: s == LandedState.ON_GROUND, plan.land_timeout_s, "landing"
        )
        result.landed_state_after_land = state.name
        await poll_until(tel.armed, lambda a: not a, 10.0, "auto-disarm after landing")
        result.disarmed_after_land = True
        if ugv_tel is not None and ugv_start is not None:
            end = await _ugv_ne(ugv_tel)
            result.ugv_moved_m = round(math.dist(ugv_start, end), 3)
    return result


async def _offboard_legs(plan: DemoPlan, tel: TelemetryAsync, offboard: OffboardAsync, result: DemoResult):
    # MAVSDK forgets a setpoint set before start() when a heartbeat without OFFBOARD comes in
    # between, and start() fails with NO_SETPOINT_SET: set it again and retry
    for attempt in range(3):
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        try:
            await offboard.start()
            break
        except OffboardError as err:
            if err.result.name != "NO_SETPOINT_SET" or attempt == 2:
                raise
    mode = await poll_until(tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0, "OFFBOARD")
    result.modes_seen.append(mode.name)
    v = plan.leg_speed_m_s
    for axis, vel in (("north", (v, 0.0, 0.0)), ("east", (0.0, v, 0.0))):
        start = await _ned(tel)
        await _fly_velocity(offboard, vel, plan.leg_duration_s)
        await _fly_velocity(offboard, (0.0, 0.0, 0.0), plan.settle_s)
        end = await _ned(tel)
        along = 0 if axis == "north" else 1
        result.legs.append(
            Leg(
                axis=axis,
                commanded_m=v * plan.leg_duration_s,
                flown_m=round(end[along] - start[along], 3),
                cross_m=round(end[1 - along] - start[1 - along], 3),
            )
        )
        pos = await tel.position()
        result.max_relative_altitude_m = max(
            result.max_relative_altitude_m, round(pos.relative_altitude_m, 2)
        )
