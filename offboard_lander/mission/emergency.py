"""The emergency behaviour: what the app does to its vehicles when a run ends early.

- The UAV first, then the UGV (whose link may be the very one that failed).
- A vehicle someone else has taken over is left alone: nothing at all is sent to it.
- Every step runs whatever the one before it did (a refused Hold does not skip the Land), and each
  one's outcome is reported, so that the run's result says what was sent and what PX4 answered.
- Disarmed: nothing to do. On the deck (the landing's own contact evidence, its DONE phase):
  disarm, which PX4 refuses unless its land detector says landed; refused, nothing more (PX4's own
  Land goes on): never Hold on a deck. Nowhere else does the emergency disarm: PX4's land detector
  alone can say landed in the air (PX4 #26839), and a disarm then stops the motors in flight.
- Armed and not in the air (on the ground, or lifting off): Land; PX4 disarms it once landed.
- Already landing or returning: left to PX4.
- In the air: in OFFBOARD first a zero-velocity setpoint (MAVSDK streams it on, so the UAV hovers
  even if PX4 refuses Hold), then Hold, a pause, then Land (or Return, as the mission says), the
  other one if PX4 refuses the first, and a clear report if it refuses both.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable

from ..clock import Clock
from ..errors import TakenOver
from ..vehicle.authority import GuardedVehicle

log = logging.getLogger(__name__)

HOLD_BEFORE_LAND_S = 1.0
LANDING_MODES = ("LAND", "RETURN_TO_LAUNCH")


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


async def halt(v: GuardedVehicle, report: Report) -> bool:
    """Stop where it is: a zero-velocity setpoint if in OFFBOARD, then Hold. True if Hold was accepted."""
    st = v.state()
    if st.flight_mode == "OFFBOARD":
        await report.attempt(
            f"{v.name} zero-velocity setpoint", lambda: v.set_velocity_ned((0.0, 0.0, 0.0), st.yaw_rad)
        )
    return await report.attempt(f"{v.name} hold", v.hold)


async def make_uav_safe(
    uav: GuardedVehicle,
    clock: Clock,
    report: Report,
    *,
    land_now: bool = False,
    prefer_return: bool = False,
    on_deck: bool = False,
    hold_s: float = HOLD_BEFORE_LAND_S,
) -> bool:
    """The UAV's emergency (the module's rules); True if PX4 accepted a Land or a Return, so that the
    caller may wait for the touchdown. ``land_now``: no Hold first (an emergency-land command, or
    the last centimetres of a landing); ``on_deck``: the landing touched down."""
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
        if not land_now:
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
