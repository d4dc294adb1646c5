"""What every action shares: waiting on the vehicle's state with a timeout, the 100 Hz ticker."""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable

from ..clock import Clock
from ..errors import ActionError, CommandRefused
from ..vehicle.interface import Vehicle, VehicleState

log = logging.getLogger(__name__)

SETPOINT_PERIOD_S = 0.01  # 100 Hz
DISARM_WAIT_S = 10.0
STALE_TELEMETRY_S = 0.5
OFFBOARD_START_TRIES = 3
OFFBOARD_RETRY_S = 0.3  # a refused start: the setpoint streamed this long, then asked again


async def wait_state(vehicle: Vehicle, clock: Clock, done: Callable[[VehicleState], bool], timeout_s: float,
                     what: str, period_s: float = 0.05) -> VehicleState:  # fmt: skip
    """Poll the vehicle's state until ``done``; ActionError naming ``what`` after ``timeout_s``, or
    as soon as the telemetry goes stale."""
    deadline = clock.now() + timeout_s
    t = clock.now()
    stale = StaleWatch(vehicle, clock)
    while True:
        st = vehicle.state()
        if done(st):
            return st
        stale.check(st)
        if clock.now() >= deadline:
            raise ActionError(f"{vehicle.name}: timed out after {timeout_s:.0f} s waiting for {what}")
        t += period_s
        await clock.sleep_until(t)


async def landed_and_disarmed(vehicle: Vehicle, clock: Clock, timeout_s: float, what: str) -> None:
    """On the ground (ActionError after ``timeout_s``), then PX4's auto-disarm (COM_DISARM_LAND, about
    2 s; a vehicle configured not to disarm is left armed on the ground, with a warning)."""
    await wait_state(vehicle, clock, lambda s: s.landed_state == "ON_GROUND" or not s.armed, timeout_s, what)
    try:
        await wait_state(vehicle, clock, lambda s: not s.armed, DISARM_WAIT_S, "the auto-disarm")
    except ActionError:
        log.warning(
            "%s: landed but still armed after %.0f s (COM_DISARM_LAND off?)", vehicle.name, DISARM_WAIT_S
        )


async def zero_velocity(v: Vehicle) -> None:
    """In OFFBOARD, a zero-velocity setpoint (MAVSDK streams it on): what an action leaves behind when
    it fails or is interrupted, so that nothing flies on a stale setpoint while the caller (the
    MissionManager's stand-still or emergency) decides what comes next. Never fails."""
    with contextlib.suppress(Exception):  # a refusal, a takeover, a lost link: the caller goes on
        st = v.state()
        if st.flight_mode == "OFFBOARD":
            await v.set_velocity_ned((0.0, 0.0, 0.0), st.yaw_rad)


async def start_offboard(v: Vehicle, clock: Clock, yaw_rad: float) -> None:
    """OFFBOARD from a zero-velocity setpoint at ``yaw_rad``. PX4 refuses the switch until it has
    seen a setpoint (src/modules/commander: the offboard signal); one lost on the way (a lossy
    link) gets it refused: the setpoint is streamed at 100 Hz for OFFBOARD_RETRY_S and the switch
    asked again, OFFBOARD_START_TRIES times in all, then the refusal goes on to the caller."""
    for attempt in range(1, OFFBOARD_START_TRIES + 1):
        await v.set_velocity_ned((0.0, 0.0, 0.0), yaw_rad)
        try:
            await v.start_offboard()
            return
        except CommandRefused as err:
            if attempt == OFFBOARD_START_TRIES:
                raise
            log.warning(
                "%s (try %d of %d): streaming the setpoint, then again", err, attempt, OFFBOARD_START_TRIES
            )
        until = clock.now() + OFFBOARD_RETRY_S
        while clock.now() < until:
            await v.set_velocity_ned((0.0, 0.0, 0.0), yaw_rad)
            await clock.sleep_until(clock.now() + SETPOINT_PERIOD_S)


@contextlib.asynccontextmanager
async def in_offboard(v: Vehicle, clock: Clock, yaw_rad: float) -> AsyncIterator[None]:
    """OFFBOARD (``start_offboard``); left by Hold (``stop_offboard``) when the body ends; failed or
    interrupted: ``zero_velocity``, and the error goes on to the caller."""
    await start_offboard(v, clock, yaw_rad)
    try:
        yield
    except BaseException:
        await zero_velocity(v)
        raise
    await v.stop_offboard()


class Ticker:
    """Absolute deadlines (next += period); when late it skips the missed ticks, never bursts."""

    def __init__(self, clock: Clock, period_s: float = SETPOINT_PERIOD_S):
        self.clock, self.period = clock, period_s
        self.next = clock.now()
        self.skipped = 0

    async def wait(self) -> None:
        self.next += self.period
        now = self.clock.now()
        if now > self.next:
            missed = math.floor((now - self.next) / self.period) + 1
            self.skipped += missed
            self.next += missed * self.period
        await self.clock.sleep_until(self.next)


class StaleWatch:
    """Telemetry that stops advancing is a fault the action sees."""

    def __init__(self, vehicle: Vehicle, clock: Clock, limit_s: float = STALE_TELEMETRY_S):
        self.vehicle, self.clock, self.limit = vehicle, clock, limit_s
        self._last_t = None
        self._since = clock.now()

    def check(self, st: VehicleState) -> None:
        if st.t_s != self._last_t:
            self._last_t, self._since = st.t_s, self.clock.now()
        elif self.clock.now() - self._since > self.limit:
            raise ActionError(f"{self.vehicle.name}: telemetry stale for more than {self.limit:.1f} s")
