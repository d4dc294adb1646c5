"""Who commands a vehicle: the app, until anyone else changes its mode.

A PX4 vehicle's mode belongs first to the pilot, the ground station and PX4's own failsafes: PX4's
commander takes a mode change from any of them (src/modules/commander/Commander.cpp,
``handle_command`` for VEHICLE_CMD_DO_SET_MODE; its failsafes in src/modules/commander/failsafe/).
The app knows which modes its own commands lead to (``MODES_AFTER``). Once an armed vehicle
shows a mode outside them, or says that one of PX4's failsafes flies it (CURRENT_MODE's mode is not
the user's intended one: a failsafe's Hold looks like the Hold of the app's own reposition), someone
else has taken it over: from then on
``GuardedVehicle`` refuses every command and setpoint of the app (``TakenOver``) for the rest of the
run, the emergency included.

The app is in command of a vehicle from its first acknowledged arm or mode command until the vehicle
is seen disarmed after it was seen armed (MAVSDK learns the armed state from the 1 Hz HEARTBEAT, so
it lags the arm's acknowledgement by up to a second). On the ground PX4 changes modes by itself: on
disarm it returns to the user's intended mode (src/modules/commander/UserModeIntention.cpp), shown
at once on CURRENT_MODE while the disarm shows only at the next heartbeat. So a vehicle that PX4
reports on the ground gets ``ON_GROUND_GRACE_S`` (a heartbeat and two lost ones) for the disarm to
show before a mode the app did not ask for counts as a takeover; a command of the app in that time
counts it at once, and so does a HEARTBEAT showing the vehicle armed in that mode (the armed bit and
the mode from one vehicle_status: PX4 switches to the mode for after a disarm only once disarmed,
``UserModeIntention::onDisarm``). A mode a pilot sets on
the ground whose heartbeats are all lost, before PX4's auto-disarm, is let go with the disarm.
A command the vehicle refuses changes nothing; one left unanswered (a lost acknowledgement) may
have been obeyed, so both the old and the new modes stay the app's. One acknowledged whose mode no
report showed in time (``ModeNotSeen``) was obeyed: a later report of the old mode is someone else's.

A mode report can be older than it looks: PX4 may send one more report of the old mode after a
command's acknowledgement (it publishes the new mode up to a stream period later), and the
acknowledgement and the reports reach the app through separate MAVSDK subscriptions. The app's own
goto ends in Hold and its landing restarts OFFBOARD milliseconds later: the Hold between them can
be read after the restart. So a report heard within ``MODE_REPORT_SKEW_S`` of a command's answer
neither confirms the command (the app's earlier modes stay its own) nor, showing one of those
earlier modes, counts as someone else's. A report heard later does: the new mode confirms it, and
once the command was acknowledged an earlier mode means someone else switched back to it. A new
mode command while the vehicle shows such an undecided earlier mode waits (at most
``MODE_SETTLE_MAX_S``) for a report that decides it: one heard later, or one of the commanded mode.
A switch back is a takeover, and the command is not sent over it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from ..clock import Clock, LoopClock
from ..errors import CommandRefused, ModeNotSeen, TakenOver
from .interface import GeoPosition, Vehicle, VehicleState
from .landing_target import LandingTarget

log = logging.getLogger(__name__)

# PX4's heartbeat comes at 1 Hz: the one that shows the disarm may be lost on a lossy link, and the
# next one too (a landing with 10 % of its packets lost saw a false takeover at a 1.5 s grace)
ON_GROUND_GRACE_S = 3.5
# how much later than a command's answer a mode report sent before it may be heard (a CURRENT_MODE
# period of 50 ms, and the hand-over between MAVSDK's subscriptions on a loaded machine)
MODE_REPORT_SKEW_S = 0.5
# a command waits at most this long for a report that decides an earlier mode (PX4 reports its mode
# at 2 Hz at least: one lost)
MODE_SETTLE_MAX_S = MODE_REPORT_SKEW_S + 1.0
MODE_SETTLE_POLL_S = 0.02

# the modes (as MAVSDK's Telemetry names them) that each of the app's commands leads to
MODES_AFTER: dict[str, frozenset[str]] = {
    "takeoff": frozenset({"TAKEOFF", "HOLD"}),  # PX4 holds at the takeoff altitude by itself
    "land": frozenset({"LAND"}),
    "hold": frozenset({"HOLD"}),
    "goto": frozenset({"HOLD"}),  # PX4 repositions in AUTO.LOITER
    "return": frozenset({"RETURN_TO_LAUNCH"}),
    "precision land": frozenset({"PRECLAND"}),
    "offboard start": frozenset({"OFFBOARD"}),
    "offboard stop": frozenset({"HOLD"}),  # MAVSDK's offboard.stop() asks for Hold
}


@dataclass(frozen=True, slots=True)
class Takeover:
    vehicle: str
    t_s: float
    expected: tuple[str, ...]  # the mode it was last seen in, or the modes the app's commands lead to
    mode: str  # the mode the vehicle went to
    said: str | None  # the vehicle's latest STATUSTEXT, often why (a failsafe names itself)

    def __str__(self) -> str:
        was = " or ".join(self.expected)
        why = f"; it said: {self.said!r}" if self.said else ""
        return (
            f"{self.vehicle} taken over: it went from {was} to {self.mode} without this app asking "
            f"(the pilot, a ground station or a PX4 failsafe){why}; the app sends it nothing more"
        )


class GuardedVehicle:
    """A Vehicle that stops obeying the app once someone else has changed its mode."""

    def __init__(self, inner: Vehicle, clock: Clock | None = None):
        self.inner = inner
        self.clock = clock or LoopClock()
        self.name = inner.name
        self.taken_over: Takeover | None = None
        self._allowed: frozenset[str] | None = None  # None: the app is not in command
        self._target: frozenset[str] = frozenset()  # the last command's modes, until seen
        self._answered_s = -math.inf  # when the last mode command was answered (inf: not yet)
        self._acknowledged = False  # ... and accepted
        self._seen_armed = False
        self._mode_seen = ""  # the last mode judged, for the message
        self._unexplained: tuple[float, str] | None = None  # on the ground: since when, which mode

    @property
    def in_command(self) -> bool:
        """The app has commanded this vehicle, it is armed, and nobody else has taken it over."""
        return self._allowed is not None and self.taken_over is None

    @property
    def last_velocity_ned_m_s(self) -> tuple[float, float, float] | None:
        return self.inner.last_velocity_ned_m_s

    # -- watching ---------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        st = self.inner.state()
        self._observe(st)
        return st

    def _observe(self, st: VehicleState) -> None:
        if self.taken_over is not None or self._allowed is None:
            return
        if st.armed:
            self._seen_armed = True
        elif self._seen_armed:  # it flew and is disarmed now: PX4's own business, nobody in danger
            self._allowed, self._target, self._seen_armed = None, frozenset(), False
            self._unexplained = None
            return
        mode = st.flight_mode
        if st.failsafe:
            self._take_over(st.t_s, f"{mode} (a PX4 failsafe flies it)")
            return
        after = self._heard_after_the_answer(st)
        if mode in self._target:
            if after:
                self._allowed, self._target = self._target, frozenset()
        elif mode not in self._allowed or (self._target and self._acknowledged and after):
            # a mode not the app's, or an earlier one of the app's reported after a command it obeyed.
            # On the ground, PX4's own switch on a disarm not shown yet, perhaps: a moment, unless a
            # HEARTBEAT (one vehicle_status) shows the vehicle armed in that mode: no disarm explains it
            if st.landed_state == "ON_GROUND" and st.heartbeat != (True, mode):
                since = self._unexplained[0] if self._unexplained else st.t_s
                self._unexplained = (since, mode)
                if st.t_s - since < ON_GROUND_GRACE_S:
                    return
            self._take_over(st.t_s, mode)
            return
        self._unexplained = None
        self._mode_seen = mode

    def _heard_after_the_answer(self, st: VehicleState) -> bool:
        """The mode report was heard so long after the last command's answer that it was sent after it."""
        return _heard_s(st) > self._answered_s + MODE_REPORT_SKEW_S

    def _undecided(self, st: VehicleState) -> bool:
        """The vehicle shows one of the app's earlier modes in a report heard since the last command was
        acknowledged, too soon after to tell a late report from someone's switch back to it."""
        return (
            bool(self._target)
            and self._acknowledged
            and st.flight_mode in (self._allowed or frozenset()) - self._target
            and self._answered_s < _heard_s(st) <= self._answered_s + MODE_REPORT_SKEW_S
        )

    async def _settle(self) -> None:
        """Wait (at most MODE_SETTLE_MAX_S) till the mode shown is decided: ``state`` judges each report."""
        deadline = self.clock.now() + MODE_SETTLE_MAX_S
        while self.taken_over is None and self._undecided(self.state()) and self.clock.now() < deadline:
            await self.clock.sleep_until(self.clock.now() + MODE_SETTLE_POLL_S)

    def _take_over(self, t_s: float, mode: str) -> None:
        said = self.inner.last_status_text(t_s - 2.0)
        was = (self._mode_seen,) if self._mode_seen in self._allowed else tuple(sorted(self._allowed))
        self.taken_over = Takeover(self.name, t_s, was, mode, said)
        log.warning("%s", self.taken_over)

    def _refuse_if_taken_over(self, what: str) -> None:
        if self.taken_over is None and self._unexplained is not None:  # the app would override it
            self._take_over(*self._unexplained)
        if self.taken_over is not None:
            raise TakenOver(f"{self.name}: {what} not sent: {self.taken_over}")

    # -- commands ---------------------------------------------------------------------------------
    async def _mode_command(self, what: str, call: Callable[[], Awaitable[None]]) -> None:
        """A command that changes the mode: the vehicle may be in its old mode until it has switched."""
        await self._settle()  # never over someone's switch back to the app's earlier mode
        st = self.state()  # the guard looks at the mode first
        self._refuse_if_taken_over(what)
        before = (self._allowed, self._target, self._answered_s, self._acknowledged)
        self._target = MODES_AFTER[what]
        self._allowed = self._target | (self._allowed or frozenset()) | {st.flight_mode}
        self._answered_s, self._acknowledged = math.inf, False  # till the answer, any mode may be stale
        try:
            await call()
        except CommandRefused:
            if self.taken_over is None:
                self._allowed, self._target, self._answered_s, self._acknowledged = before  # unchanged
            raise
        except ModeNotSeen:  # acknowledged: obeyed, though no report has shown it
            self._answered(acknowledged=True)
            raise
        except BaseException:  # unanswered or cancelled: perhaps obeyed, perhaps never heard
            self._answered(acknowledged=False)
            raise
        self._answered(acknowledged=True)

    def _answered(self, acknowledged: bool) -> None:
        st = self.inner.state()  # the latest the app has heard of the vehicle: a lower bound on now
        self._answered_s = max(st.t_s, _heard_s(st))
        self._acknowledged = acknowledged

    async def arm(self) -> None:
        self._refuse_if_taken_over("arm")
        mode = self.state().flight_mode
        await self.inner.arm()
        if self._allowed is None:  # in command from the acknowledgement, before the heartbeat shows it
            self._allowed, self._seen_armed = frozenset({mode}), False

    async def disarm(self) -> None:
        self._refuse_if_taken_over("disarm")
        await self.inner.disarm()

    async def force_disarm(self) -> None:
        self._refuse_if_taken_over("forced disarm")
        await self.inner.force_disarm()

    async def takeoff(self, altitude_m: float) -> None:
        await self._mode_command("takeoff", lambda: self.inner.takeoff(altitude_m))

    async def land(self) -> None:
        await self._mode_command("land", self.inner.land)

    async def hold(self) -> None:
        await self._mode_command("hold", self.inner.hold)

    async def goto_location(self, target: GeoPosition) -> None:
        await self._mode_command("goto", lambda: self.inner.goto_location(target))

    async def return_to_launch(self) -> None:
        await self._mode_command("return", self.inner.return_to_launch)

    async def precision_land(self) -> None:
        await self._mode_command("precision land", self.inner.precision_land)

    async def send_landing_target(self, target: LandingTarget) -> None:
        """Refused once taken over; a mode not explained yet on the ground (PX4's own switch as it
        disarms, perhaps) is left to the grace: a target overrides no one's mode."""
        if self.taken_over is not None:
            raise TakenOver(f"{self.name}: landing target not sent: {self.taken_over}")
        await self.inner.send_landing_target(target)

    async def start_offboard(self) -> None:
        await self._mode_command("offboard start", self.inner.start_offboard)

    async def stop_offboard(self) -> None:
        await self._mode_command("offboard stop", self.inner.stop_offboard)

    async def set_velocity_ned(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float) -> None:
        self._refuse_if_taken_over("velocity setpoint")
        await self.inner.set_velocity_ned(vel_ned_m_s, yaw_rad)

    async def set_position_ned(self, pos_ned_m: tuple[float, float, float], yaw_rad: float) -> None:
        self._refuse_if_taken_over("position setpoint")
        await self.inner.set_position_ned(pos_ned_m, yaw_rad)

    def local_time(self, t_vehicle_s: float) -> float:
        return self.inner.local_time(t_vehicle_s)

    def last_status_text(self, since_s: float) -> str | None:
        return self.inner.last_status_text(since_s)


def _heard_s(st: VehicleState) -> float:
    """When the state's mode report was heard (with the rest of the state, if it does not say)."""
    return st.t_s if st.mode_t_s is None else st.mode_t_s
