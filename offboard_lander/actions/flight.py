"""The UAV's flight actions: PX4's takeoff, hold, land and return; a velocity-commanded goto (a pure
control law in a shell) and a sequence of offboard velocity setpoints."""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

from ..clock import Clock
from ..errors import ActionError
from ..landing.controller import clamp_norm
from ..landing.estimators import VelocityBias
from ..vehicle.geo import home_down_m
from ..vehicle.interface import GeoPosition, Vehicle, VehicleState
from .common import StaleWatch, Ticker, in_offboard, landed_and_disarmed, wait_state

log = logging.getLogger(__name__)

# PX4's takeoff ends in Hold this far below the altitude or more: it took off to another one
TAKEOFF_SHORT_M = 1.0


async def takeoff(uav: Vehicle, clock: Clock, altitude_m: float, timeout_s: float) -> None:
    """PX4's takeoff to ``altitude_m`` above home, ending in Hold there. Already in the air (a mission that
    replaced another in flight): nothing to do."""
    if uav.state().in_air:
        log.info("%s: already in the air, no takeoff", uav.name)
        return
    await wait_state(uav, clock, lambda s: s.armable, 30.0, "the vehicle to be armable")
    await uav.arm()
    await uav.takeoff(altitude_m)
    deadline = clock.now() + timeout_s
    what = f"the climb to {altitude_m} m"
    st = await wait_state(uav, clock, lambda s: s.in_air and s.flight_mode == "HOLD", timeout_s, what)
    if height_above_home_m(st) < altitude_m - TAKEOFF_SHORT_M:
        # PX4's navigator can take off to its MIS_TAKEOFF_ALT of before the app set it (set and
        # read back, the navigator's copy not yet updated: PX4 SITL held at its default 2.5 m):
        # the rest of the climb is PX4's reposition, straight up
        log.warning("%s: PX4's takeoff held at %.1f m, not %.1f m: climbing there",
                    uav.name, height_above_home_m(st), altitude_m)  # fmt: skip
        above = GeoPosition(st.position.lat_deg, st.position.lon_deg, st.home.alt_amsl_m + altitude_m)
        await uav.goto_location(above)
    await wait_state(
        uav, clock,
        lambda s: s.in_air and s.flight_mode == "HOLD" and height_above_home_m(s) > altitude_m - 0.6,
        max(deadline - clock.now(), 0.0), what,
    )  # fmt: skip


def height_above_home_m(st: VehicleState) -> float:
    return home_down_m(st.origin, st.home) - st.pos_ned_m[2]


@dataclass(frozen=True, slots=True)
class GotoParams:
    speed_m_s: float = 3.0
    gain_per_s: float = 0.8
    # an integral of the position error that runs only while the vehicle is within
    # integral_radius_m and stalled (moving slower than settle_speed_m_s), and is spent on an axis
    # once past the target there; it and the velocity bias add at most integral_max_m_s. PX4 holds
    # its *estimated* velocity at the setpoint, so an estimate biased by b stalls a
    # proportional-only goto b / gain_per_s short (PX4 SITL: 0.15-0.34 m/s rms, for seconds)
    integral_per_s2: float = 0.5
    integral_radius_m: float = 1.5
    integral_max_m_s: float = 0.6
    arrive_m: float = 0.3
    # ... and stopped there: the estimated position (held to GPS) moved less than this speed over
    # settle_window_s. Not the estimated velocity: biased, it may read 0.3 m/s at a standstill
    settle_speed_m_s: float = 0.2
    settle_window_s: float = 0.5
    # the horizontal setpoint corrected by the EKF's velocity bias, as the landing's
    # (estimators.VelocityBias)
    velocity_bias_window_s: float = 1.0
    velocity_bias_max_m_s: float = 0.6
    velocity_bias_rate_m_s2: float = 0.5


class GotoControl:
    """The goto's velocity law, pure: proportional and integral on the position error, limited to
    the speed (3D norm), plus the estimate's horizontal velocity bias, the two corrections together
    at most integral_max_m_s; and when it has arrived."""

    def __init__(self, target_ned_m: tuple[float, float, float], p: GotoParams):
        self.target, self.p = target_ned_m, p
        self._bias = VelocityBias(
            p.velocity_bias_window_s, p.velocity_bias_max_m_s, p.velocity_bias_rate_m_s2
        )
        self._integral = [0.0, 0.0, 0.0]  # m s
        self._last_t: float | None = None
        self._last_err: list[float] | None = None
        self._track: deque[tuple[float, tuple[float, float, float]]] = deque()

    def velocity(
        self, t_s: float, pos: tuple[float, float, float], vel: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        p = self.p
        bn, be = self._bias.update(t_s, pos[:2], vel[:2])
        err = [t - c for t, c in zip(self.target, pos, strict=True)]
        dt = 0.0 if self._last_t is None else max(0.0, min(t_s - self._last_t, 0.1))
        self._last_t = t_s
        if self._last_err is not None:  # past the target on an axis: that axis's integral is spent
            self._integral = [
                0.0 if e * e0 < 0 else i for i, e, e0 in zip(self._integral, err, self._last_err, strict=True)
            ]
        self._last_err = err
        if (
            self._speed_m_s() < p.settle_speed_m_s
            and math.sqrt(sum(e * e for e in err)) < p.integral_radius_m
        ):
            self._integral = [i + e * dt for i, e in zip(self._integral, err, strict=True)]  # stalled
        correction = [p.integral_per_s2 * i for i in self._integral]
        correction[0] += bn
        correction[1] += be
        correction = clamp_norm(correction, p.integral_max_m_s)
        v = clamp_norm([p.gain_per_s * e for e in err], p.speed_m_s)
        return tuple(x + c for x, c in zip(v, correction, strict=True))

    def arrived(self, t_s: float, pos: tuple[float, float, float]) -> bool:
        self._track.append((t_s, pos))
        while self._track[0][0] < t_s - self.p.settle_window_s:
            self._track.popleft()
        return math.dist(pos, self.target) < self.p.arrive_m and self._speed_m_s() < self.p.settle_speed_m_s

    def _speed_m_s(self) -> float:
        """The estimated position's speed over the settle window (inf until it spans most of it)."""
        if not self._track:
            return math.inf
        (t0, pos0), (t1, pos1) = self._track[0], self._track[-1]
        if t1 - t0 < 0.8 * self.p.settle_window_s:
            return math.inf
        return math.dist(pos1, pos0) / (t1 - t0)


async def goto(uav: Vehicle, clock: Clock, target_ned_m: tuple[float, float, float], timeout_s: float,
               p: GotoParams = GotoParams()) -> None:  # fmt: skip
    """Fly to a local NED point in offboard at 100 Hz; end in Hold there. Failed or interrupted: a
    zero-velocity setpoint, and the caller decides (``zero_velocity``)."""
    yaw = uav.state().yaw_rad
    async with in_offboard(uav, clock, yaw):
        ticker, stale = Ticker(clock), StaleWatch(uav, clock)
        control = GotoControl(target_ned_m, p)
        deadline = clock.now() + timeout_s
        while True:
            st = uav.state()
            stale.check(st)
            if control.arrived(st.t_s, st.pos_ned_m):
                break
            if clock.now() > deadline:
                dist = math.dist(st.pos_ned_m, target_ned_m)
                raise ActionError(
                    f"goto {target_ned_m}: not reached within {timeout_s:.0f} s ({dist:.1f} m away)"
                )
            await uav.set_velocity_ned(control.velocity(st.t_s, st.pos_ned_m, st.vel_ned_m_s), yaw)
            await ticker.wait()


ALTITUDE_GAIN_PER_S = 1.0  # a velocity step nears its altitude band's edge no faster than this x distance
ALTITUDE_RETURN_MAX_M_S = 1.0  # ... and, outside it, comes back at up to this
SETTLE_SPEED_M_S = 0.3  # after the last step: stopped when the reported speed is under this ...
SETTLE_MAX_S = 3.0  # ... or after this long


def banded_vd(vd_m_s: float, height_m: float, floor_m: float, ceiling_m: float) -> float:
    """A vertical velocity (down positive) kept within [floor_m, ceiling_m] above home: towards an
    edge no faster than ALTITUDE_GAIN_PER_S x the distance to it, back from beyond it."""
    down_max = max(ALTITUDE_GAIN_PER_S * (height_m - floor_m), -ALTITUDE_RETURN_MAX_M_S)
    up_max = max(ALTITUDE_GAIN_PER_S * (ceiling_m - height_m), -ALTITUDE_RETURN_MAX_M_S)
    return max(min(vd_m_s, down_max), -up_max)


async def velocity_steps(
    uav: Vehicle,
    clock: Clock,
    steps: list[tuple[tuple[float, float, float], float]],
    band_m: tuple[float, float],
) -> None:
    """Offboard velocity setpoints at 100 Hz: each (velocity NED, duration) in turn, the height
    above home kept within ``band_m`` (banded_vd); then zero until stopped, and Hold. Not in the
    air, or a height that is not a number: ActionError. Failed or interrupted: ``zero_velocity``."""
    st = uav.state()
    if not st.in_air:
        raise ActionError(f"{uav.name}: velocity steps need the vehicle in the air")
    yaw = st.yaw_rad

    async def fly(vel: tuple[float, float, float], duration_s: float, stopped: bool = False) -> None:
        end = clock.now() + duration_s
        while clock.now() < end:
            st = uav.state()
            stale.check(st)
            if stopped and math.hypot(*st.vel_ned_m_s) < SETTLE_SPEED_M_S:
                return
            h = height_above_home_m(st)
            if not math.isfinite(h):
                raise ActionError(f"{uav.name}: no height above home to keep the velocity steps within")
            await uav.set_velocity_ned((vel[0], vel[1], banded_vd(vel[2], h, *band_m)), yaw)
            await ticker.wait()

    async with in_offboard(uav, clock, yaw):
        ticker, stale = Ticker(clock), StaleWatch(uav, clock)
        for vel, duration_s in steps:
            await fly(vel, duration_s)
        await fly((0.0, 0.0, 0.0), SETTLE_MAX_S, stopped=True)  # Hold from a standstill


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
