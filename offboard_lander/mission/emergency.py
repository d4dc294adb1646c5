"""The emergency behaviour: what the app does to its vehicles when a run ends early.

- The UAV first, then the UGV (whose link may be the very one that failed).
- A vehicle someone else has taken over is left alone: nothing at all is sent to it.
- Every step runs whatever the one before it did (a refused Hold does not skip the Land), and each
  one's outcome is reported, so that the run's result says what was sent and what PX4 answered.
- Disarmed: nothing to do. On the deck (the landing's own contact evidence, its DONE phase):
  disarm, which PX4 refuses unless its land detector says landed or maybe landed; refused, Land
  (unless PX4 already lands): never Hold on a deck. Nowhere else does the emergency disarm: PX4's
  land detector alone can say landed in the air (its low-thrust, no-motion conditions can hold in
  a hover: PX4's src/modules/land_detector/MulticopterLandDetector.cpp), and a disarm then stops
  the motors in flight.
- Armed and not in the air (on the ground, or lifting off): Land; PX4 disarms it once landed.
- Already landing or returning: left to PX4.
- In the air: in OFFBOARD first a zero-velocity setpoint (MAVSDK streams it on, so the UAV hovers
  even if PX4 refuses Hold), then Hold, a pause, then Land (or Return, as the mission says), the
  other one if PX4 refuses the first, and a clear report if it refuses both.
- In the air over, near or ahead of the UGV (``clear_of_ugv``): a Land straight down would set it
  on the UGV, whose deck has stopped or goes on moving under it, or on its edge. Instead of the
  Hold it moves aside first: PX4's reposition (its own position control: once PX4 has it, it goes
  on whatever the app's link does) to beyond ``clearance_m`` from the UGV's track; once seen
  there, Land or Return. The UGV placed by the
  camera when the landing saw the tag in the last 2 s (the caller judges), else by both GPS
  positions. A reposition left unanswered may have been obeyed: the same wait. Not seen there
  (PX4 never heard it, or the telemetry stays stale): asked once more, then Hold and no Land. One
  PX4 refuses: Hold, and no Land.
- Low over the deck (under ``CLEAR_ABOVE_DECK_M``, over or beside it), in OFFBOARD, it first climbs
  off it to a position setpoint ahead by the deck's way meanwhile, until fresh telemetry shows it
  there: a zero-velocity stop or PX4's reposition from there brakes against a deck that drives on
  under it, and touches it. That setpoint is also what PX4 flies when a link lost both ways comes
  back (MAVSDK re-sends the last one, and PX4's offboard-loss Hold ends once setpoints arrive
  again), and, a position, it ends in a hover whoever stops commanding. Not seen there in time:
  left hovering on it, no reposition and no Land.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from ..clock import Clock
from ..errors import CommandRefused, LanderError, TakenOver
from ..landing.core import LandingOutput
from ..vehicle.authority import GuardedVehicle
from ..vehicle.geo import global_from_local, local_ned_m
from ..vehicle.interface import GeoPosition, VehicleState

log = logging.getLogger(__name__)

HOLD_BEFORE_LAND_S = 1.0
LANDING_MODES = ("LAND", "RETURN_TO_LAUNCH")
CLEAR_ABOVE_DECK_M = 1.5  # the move aside never flies lower than this above the deck
UGV_DECEL_MIN_M_S2 = 0.5  # the UGV's stop after the emergency: the least braking assumed of it
CLEAR_ARRIVED_M = 0.5  # within this of the point aside (which is this much beyond the clearance)
CLEAR_STILL_M_S = 0.3  # and slower than this, horizontally: there (PX4 creeps the last metre)
CLEAR_SPEED_MIN_M_S = 1.0  # the move aside gets its distance at this speed, plus CLEAR_EXTRA_S
CLEAR_EXTRA_S = 4.0
CLEAR_WAIT_MAX_S = 10.0  # and never more than this (Ctrl-C waits for it too, before the Land)
CLEAR_CLIMB_MAX_M = 3.0
UGV_UNSTOPPED_S = 10.0  # a UGV the app does not drive goes on this long ahead of the emergency
CLIMB_OFF_DECK_M_S = 1.0  # low over the deck, the emergency climbs off it (at about this speed) ...
CLIMB_OFF_DECK_DONE_M = 0.3  # ... till fresh telemetry shows it this close to CLEAR_ABOVE_DECK_M above it
CLIMB_OFF_DECK_EXTRA_S = 3.0  # ... within the climb's time and this


class Report(list[str]):
    """What the emergency sent, in order, with PX4's answer."""

    async def attempt(self, what: str, call: Callable[[], Awaitable[None]]) -> bool:
        """``call``; True if the vehicle accepted it. A takeover stops the whole emergency."""
        try:
            await call()
        except TakenOver:
            self.append(f"{what} not sent: taken over")
            raise
        except Exception as err:  # a refusal, no answer, or MAVSDK's own error: the next step runs
            self.append(f"{what} failed ({err})")
            log.error("emergency: %s failed: %s", what, err)
            return False
        self.append(f"{what} accepted")
        return True


@dataclass(frozen=True, slots=True)
class UgvSeen:
    """The UGV as the app last knew it: where it was from the UAV, its heading, speed and deck."""

    rel_ne_m: tuple[float, float]  # the UAV minus the UGV's centre, horizontal
    yaw_rad: float  # its heading
    vel_ne_m_s: tuple[float, float]
    deck_alt_amsl_m: float
    stops: bool  # the app drives it: its interrupted action left it a zero-velocity setpoint
    placed_by: str  # "GPS" or "the camera"


@dataclass(frozen=True, slots=True)
class Aside:
    """Where the emergency moves the UAV before it lands, and what placed the UGV; low over the deck,
    the deck's altitude and velocity, for the climb off it first."""

    to: GeoPosition
    placed_by: str
    deck_alt_amsl_m: float = math.nan
    deck_vel_ne_m_s: tuple[float, float] | None = None  # None: not low over it, no climb first


def ugv_seen_by_gps(uav: VehicleState, ugv: VehicleState, deck_height_m: float, stops: bool) -> UgvSeen:
    """The UGV from both vehicles' own position reports: within their GPS errors (metres)."""
    g = ugv.position
    n, e, _ = local_ned_m(uav.origin, g.lat_deg, g.lon_deg, g.alt_amsl_m)
    rel = (uav.pos_ned_m[0] - n, uav.pos_ned_m[1] - e)
    return UgvSeen(rel, ugv.yaw_rad, ugv.vel_ned_m_s[:2], g.alt_amsl_m + deck_height_m, stops, "GPS")


def ugv_seen_by_camera(gps: UgvSeen, uav: VehicleState, out: LandingOutput) -> UgvSeen:
    """The UGV where the landing's output puts the marker (``error_ne_m``: the tag minus the UAV, in
    the UAV's frame; the marker taken for the deck's centre), with its estimated velocity once
    converged and its height above the deck; heading and the rest as by GPS."""
    est = out.estimate
    vel = est.vel_ne_m_s if est is not None and est.converged else gps.vel_ne_m_s
    deck = gps.deck_alt_amsl_m if out.height_m is None else uav.position.alt_amsl_m - out.height_m
    rel = (-out.error_ne_m[0], -out.error_ne_m[1])
    return dataclasses.replace(
        gps, rel_ne_m=rel, vel_ne_m_s=vel, deck_alt_amsl_m=deck, placed_by="the camera"
    )


def clear_of_ugv(uav: VehicleState, ugv: UgvSeen, clearance_m: float) -> Aside | None:
    """Where the UAV's emergency moves before it lands, if the UGV is, or will be, within
    ``clearance_m`` of the point under the UAV: ``clearance_m + CLEAR_ARRIVED_M`` to the side of the
    UGV's track (the side the UAV is on; arrived within CLEAR_ARRIVED_M of it, it is at least the
    clearance away), at the UAV's place along it, no lower than ``CLEAR_ABOVE_DECK_M`` above the
    deck (climbing CLEAR_CLIMB_MAX_M at most: the deck's altitude may be GPS's, metres off), never
    lower than it is. "Will be": ahead of a UGV the app stops, its stopping distance at
    UGV_DECEL_MIN_M_S2; of one it does not, the way it drives in UGV_UNSTOPPED_S. None when the
    UAV is clear of the UGV already."""
    values = (*uav.pos_ned_m, *ugv.rel_ne_m, ugv.yaw_rad, *ugv.vel_ne_m_s, ugv.deck_alt_amsl_m)
    if not all(math.isfinite(x) for x in values):
        return None
    fwd = (math.cos(ugv.yaw_rad), math.sin(ugv.yaw_rad))
    right = (-fwd[1], fwd[0])
    along = ugv.rel_ne_m[0] * fwd[0] + ugv.rel_ne_m[1] * fwd[1]
    lateral = ugv.rel_ne_m[0] * right[0] + ugv.rel_ne_m[1] * right[1]
    speed = max(0.0, ugv.vel_ne_m_s[0] * fwd[0] + ugv.vel_ne_m_s[1] * fwd[1])
    ahead_m = speed**2 / (2.0 * UGV_DECEL_MIN_M_S2) if ugv.stops else speed * UGV_UNSTOPPED_S
    if abs(lateral) >= clearance_m or not -clearance_m < along < clearance_m + ahead_m:
        return None
    aside_m = (1.0 if lateral >= 0.0 else -1.0) * (clearance_m + CLEAR_ARRIVED_M) - lateral  # straight aside
    north, east, down = uav.pos_ned_m
    at = global_from_local(uav.origin, north + aside_m * right[0], east + aside_m * right[1], down)
    alt = min(max(at.alt_amsl_m, ugv.deck_alt_amsl_m + CLEAR_ABOVE_DECK_M), at.alt_amsl_m + CLEAR_CLIMB_MAX_M)
    low = uav.position.alt_amsl_m < ugv.deck_alt_amsl_m + CLEAR_ABOVE_DECK_M - CLIMB_OFF_DECK_DONE_M
    vel = ugv.vel_ne_m_s if low and abs(along) < clearance_m else None  # over the deck, not ahead of it
    return Aside(GeoPosition(at.lat_deg, at.lon_deg, alt), ugv.placed_by, ugv.deck_alt_amsl_m, vel)


async def move_clear(uav: GuardedVehicle, aside: Aside, clock: Clock, report: Report) -> bool:
    """PX4's reposition aside, and the wait until the UAV is seen there (bounded by the time it needs
    at CLEAR_SPEED_MIN_M_S plus CLEAR_EXTRA_S, CLEAR_WAIT_MAX_S at most). True once it is there.
    Not seen there (an unanswered reposition PX4 never heard, a telemetry that stays stale): asked
    once more, then Hold, and False: it never lands over or beside the UGV. Refused: Hold, False."""
    if aside.deck_vel_ne_m_s is not None and not await climb_off_deck(uav, aside, clock, report):
        return False  # hovering above the deck on its position setpoint, or refused: no reposition
    st = await stop_setpoint(uav, report)  # stop following the deck at once, whatever PX4 says next
    north, east, down = local_ned_m(st.origin, aside.to.lat_deg, aside.to.lon_deg, aside.to.alt_amsl_m)
    d_n, d_e, d_d = north - st.pos_ned_m[0], east - st.pos_ned_m[1], down - st.pos_ned_m[2]
    what = (
        f"uav move aside of the UGV placed by {aside.placed_by} "
        f"({d_n:+.1f} m north, {d_e:+.1f} m east, {-d_d:+.1f} m up)"
    )
    need_s = math.dist((0.0, 0.0, 0.0), (d_n, d_e, d_d)) / CLEAR_SPEED_MIN_M_S + CLEAR_EXTRA_S
    wait_s = min(need_s, CLEAR_WAIT_MAX_S) if math.isfinite(need_s) else CLEAR_WAIT_MAX_S
    for attempt in ("", " again"):
        try:
            await uav.goto_location(aside.to)
        except TakenOver:
            report.append(f"{what}{attempt} not sent: taken over")
            raise
        except CommandRefused as err:
            report.append(f"{what}{attempt} refused ({err}): holding, no Land: land it by hand")
            await report.attempt("uav hold", uav.hold)
            return False
        except LanderError as err:  # no answer: it may have been obeyed (the link's downlink lost)
            report.append(f"{what}{attempt} unanswered ({err})")
        else:
            report.append(f"{what}{attempt} accepted")
        if await _there(uav, (north, east), clock, wait_s):
            return True
    report.append("uav: not seen aside of the UGV: holding, no Land: land it by hand")
    await report.attempt("uav hold", uav.hold)
    return False


async def climb_off_deck(uav: GuardedVehicle, aside: Aside, clock: Clock, report: Report) -> bool:
    """In OFFBOARD, a position setpoint CLEAR_ABOVE_DECK_M above the deck (CLEAR_CLIMB_MAX_M up at
    most), ahead of the UAV by the way
    the deck drives while it climbs there at CLIMB_OFF_DECK_M_S; then a wait (that time plus
    CLIMB_OFF_DECK_EXTRA_S) until telemetry newer than the setpoint shows it within
    CLIMB_OFF_DECK_DONE_M of that height. A position, not a velocity: MAVSDK re-sends the last
    setpoint on its own, whatever the app does next (taken over, or its link lost), and a position
    still ends in a hover. True once there. In another mode (PX4's precision landing, which has
    the descent: docs/precland.md) the same setpoint, then OFFBOARD: a reposition or a Hold would
    brake against the deck driving on under it."""
    st = uav.state()
    if aside.deck_vel_ne_m_s is None:
        return False
    vn, ve = aside.deck_vel_ne_m_s
    here = st.position  # up to CLEAR_CLIMB_MAX_M at most, as the move aside: the deck's altitude may be GPS's
    to_alt = min(aside.deck_alt_amsl_m + CLEAR_ABOVE_DECK_M, here.alt_amsl_m + CLEAR_CLIMB_MAX_M)
    climb_m = to_alt - here.alt_amsl_m
    climb_s = max(climb_m, 0.0) / CLIMB_OFF_DECK_M_S
    n, e, _ = st.pos_ned_m
    to_down = local_ned_m(st.origin, here.lat_deg, here.lon_deg, to_alt)[2]
    to = (n + vn * climb_s, e + ve * climb_s, to_down)
    what = f"uav climb {climb_m:.1f} m off the deck, {math.hypot(vn, ve) * climb_s:.1f} m along it"
    offboard = st.flight_mode == "OFFBOARD"

    async def climb() -> None:
        await uav.set_position_ned(to, st.yaw_rad)
        if not offboard:  # the setpoint first: PX4 takes OFFBOARD only on a live one
            await uav.start_offboard()

    if not await report.attempt(what if offboard else f"{what}, in OFFBOARD", climb):
        return False
    t0 = clock.now()
    deadline = t0 + climb_s + CLIMB_OFF_DECK_EXTRA_S
    while clock.now() < deadline:
        now = uav.state()
        if uav.taken_over is not None:
            raise TakenOver(f"uav: {uav.taken_over}")
        if now.t_s > t0 and now.pos_ned_m[2] <= to_down + CLIMB_OFF_DECK_DONE_M:
            return True
        await clock.sleep_until(clock.now() + 0.05)
    report.append(f"uav: not seen {CLEAR_ABOVE_DECK_M:.1f} m above the deck: left hovering there, no Land")
    return False


async def _there(uav: GuardedVehicle, to_ne_m: tuple[float, float], clock: Clock, wait_s: float) -> bool:
    """Whether the UAV is seen within CLEAR_ARRIVED_M of ``to_ne_m`` and slower than CLEAR_STILL_M_S
    within ``wait_s``. A takeover meanwhile: TakenOver."""
    deadline = clock.now() + wait_s
    while clock.now() < deadline:
        now = uav.state()
        if uav.taken_over is not None:
            raise TakenOver(f"uav: {uav.taken_over}")
        (n, e, _), (vn, ve, _) = now.pos_ned_m, now.vel_ned_m_s
        if (
            math.hypot(n - to_ne_m[0], e - to_ne_m[1]) < CLEAR_ARRIVED_M
            and math.hypot(vn, ve) < CLEAR_STILL_M_S
        ):
            return True
        await clock.sleep_until(clock.now() + 0.1)
    return False


async def stop_setpoint(v: GuardedVehicle, report: Report) -> VehicleState:
    """In OFFBOARD, a zero-velocity setpoint (MAVSDK streams it on); the state it was sent in."""
    st = v.state()
    if st.flight_mode == "OFFBOARD":
        await report.attempt(
            f"{v.name} zero-velocity setpoint", lambda: v.set_velocity_ned((0.0, 0.0, 0.0), st.yaw_rad)
        )
    return st


async def halt(v: GuardedVehicle, report: Report) -> bool:
    """Stop where it is: a zero-velocity setpoint if in OFFBOARD, then Hold. True if Hold was accepted."""
    await stop_setpoint(v, report)
    return await report.attempt(f"{v.name} hold", v.hold)


async def make_uav_safe(
    uav: GuardedVehicle,
    clock: Clock,
    report: Report,
    *,
    land_now: bool = False,
    prefer_return: bool = False,
    on_deck: bool = False,
    clear_to: Aside | None = None,
    hold_s: float = HOLD_BEFORE_LAND_S,
) -> bool:
    """The UAV's emergency (the module's rules); True if PX4 accepted a Land or a Return, so that the
    caller may wait for the touchdown. ``land_now``: no Hold first (an emergency-land command, or
    the last centimetres of a landing); ``on_deck``: the landing touched down; ``clear_to``: where
    to move first, aside of the UGV (``clear_of_ugv``)."""
    if uav.taken_over is not None:
        report.append("uav: left to whoever took it over, nothing sent")
        return False
    try:
        st = uav.state()
        if not st.armed:
            report.append("uav: disarmed, nothing to do")
            return False
        if on_deck:
            if await report.attempt("uav disarm", uav.disarm):
                return False
            if st.flight_mode in LANDING_MODES:
                report.append(f"uav: left in {st.flight_mode} (never Hold on the deck)")
                return True
            return await report.attempt("uav land", uav.land)
        if not st.in_air:  # armed on the ground, lifting off perhaps: PX4 would finish the takeoff alone
            return await report.attempt("uav land", uav.land)
        if st.flight_mode in LANDING_MODES:
            report.append(f"uav: already in {st.flight_mode}, left to PX4")
            return True
        if not land_now and clear_to is not None:
            if not await move_clear(uav, clear_to, clock, report):
                return False
        elif not land_now:
            await halt(uav, report)
            await clock.sleep_until(clock.now() + hold_s)
        steps = [("uav land", uav.land), ("uav return", uav.return_to_launch)]
        if prefer_return and not land_now:
            steps.reverse()
        for what, call in steps:
            if await report.attempt(what, call):
                return True
        report.append("PX4 refused both Land and Return: fly the UAV by hand")
        return False
    except TakenOver:
        report.append("uav: taken over during the emergency, nothing more sent")
        return False


async def stop_ugv(ugv: GuardedVehicle | None, report: Report) -> None:
    """The UGV stops, if the app was driving it and nobody else has taken it over."""
    if ugv is None or not ugv.in_command:
        return
    try:
        await halt(ugv, report)
    except TakenOver:
        report.append("ugv: taken over, nothing more sent")
