"""The simulator's in-process API: one vehicle's PX4 as its MAVLink link would show it, without MAVLink.

What a ground station would read (the estimate, never the truth) and the commands and setpoints it
would send, called directly on the world's models. Step the world with ``World.run_for``, render a
frame with ``World.camera``; a driver of another program wraps these (offboard_lander's in-process
vehicle and camera do)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .geo import GeoPoint, geo_to_ned, ned_to_geo
from .modes import CommandResult, FlightMode, LandedState
from .setpoints import OffboardSetpoint, SetpointFrame
from .world import World


@dataclass(frozen=True, slots=True)
class Reported:
    """What the vehicle reports (its estimator's view), in its local NED frame."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    position: GeoPoint
    home: GeoPoint  # where it armed last (PX4 moves it on every arming)
    origin: GeoPoint  # of its local frame
    armed: bool
    landed: bool  # its land detector's verdict (a rover: always)
    landed_state: LandedState
    mode: FlightMode
    armable: bool  # PX4's preflight checks pass
    failsafe: bool  # one of its failsafes flies another mode than the user's (CURRENT_MODE's)


@dataclass(frozen=True, slots=True)
class Ack:
    """A command's result, and PX4's last status text (its reason when it refuses). ``result`` None:
    no answer came back (a link_loss fault: the vehicle obeyed, its acknowledgement was lost)."""

    result: CommandResult | None
    text: str | None


class SimVehicle:
    """The UAV (``which="uav"``) or the UGV of a world, as its PX4 answers."""

    def __init__(self, world: World, which: str):
        if which not in ("uav", "ugv"):
            raise ValueError(f"no vehicle {which!r} in the world (uav or ugv)")
        self.world = world
        self.which = which
        self.model = world.uav if which == "uav" else world.ugv
        self.origin = ned_to_geo(world.home, *self.model.origin_ned_m)  # of its local frame
        self._cached: tuple[int, Reported] | None = None
        self._loss_draw: tuple[int, bool] = (-1, False)  # (tick, its report lost)
        self._home: tuple[tuple[float, ...], GeoPoint] | None = None  # moves on arming only

    def _link_lost(self) -> bool:
        """A link_loss fault on this vehicle lasts now: nothing it sends arrives."""
        return bool(self.world.faults.active("link_loss", self.world.time_s, self.which))

    def _packet_lost(self) -> bool:
        """A packet_loss fault loses this one (a report, a setpoint). Commands are not lost here:
        MAVSDK resends one until it is answered, so a command lost on every try is rare (0.2 of
        the packets lost: 1 in 625 for four tries), and a lost acknowledgement is link_loss's case."""
        return self.world.faults.packet_lost(self.which, self.world.time_s)

    def _report_lost(self) -> bool:
        """This tick's report lost to a packet_loss fault (one draw a tick)."""
        if self._loss_draw[0] != self.world.tick:
            self._loss_draw = (self.world.tick, self._packet_lost())
        return self._loss_draw[1]

    def reported(self) -> Reported:
        """What the vehicle reports now (the same object within one world tick; while a link_loss
        fault lasts, the last report before it, going stale)."""
        if self._cached is not None and (
            self._cached[0] == self.world.tick or self._link_lost() or self._report_lost()
        ):
            return self._cached[1]  # the same tick, or a lost link: what it last said
        m = self.model
        e = m.est
        state = Reported(
            t_s=self.world.time_s,
            pos_ned_m=tuple(e.pos_ned_m.tolist()),
            vel_ned_m_s=tuple(e.vel_ned_m_s.tolist()),
            roll_rad=e.roll_rad,
            pitch_rad=e.pitch_rad,
            yaw_rad=e.yaw_rad,
            position=ned_to_geo(self.origin, *e.pos_ned_m),
            home=self._home_position(),
            origin=self.origin,
            armed=m.armed,
            landed=m.landed,
            landed_state=m.landed_state,
            mode=m.nav_mode,
            armable=m.preflight_ok(),
            failsafe=m.armed and m.nav_mode is not m.mode,
        )
        self._cached = (self.world.tick, state)
        return state

    def _home_position(self) -> GeoPoint:
        key = tuple(self.model.home_ned_m.tolist())
        if self._home is None or self._home[0] != key:
            self._home = (key, ned_to_geo(self.origin, *key))
        return self._home[1]

    def _command(self, call: Callable[[], CommandResult]) -> Ack:
        """A command as its link carries it: not heard while the link is lost both ways, obeyed but
        unanswered while its downlink is lost."""
        if self.world.faults.deaf(self.which, self.world.time_s):
            return Ack(None, None)
        result = call()
        if self._link_lost():
            return Ack(None, None)
        return Ack(result, self.model.outbox[-1].text if self.model.outbox else None)

    def arm(self) -> Ack:
        return self._command(self.model.arm)

    def disarm(self, force: bool = False) -> Ack:
        return self._command(lambda: self.model.disarm(force=force))

    def takeoff(self, altitude_m: float) -> Ack:
        """PX4's takeoff to ``altitude_m`` above home (MIS_TAKEOFF_ALT)."""

        def takeoff() -> CommandResult:
            self.model.params.set("MIS_TAKEOFF_ALT", altitude_m)
            return self.model.takeoff()

        return self._command(takeoff)

    def land(self) -> Ack:
        return self._command(self.model.land)

    def return_to_launch(self) -> Ack:
        return self._command(self.model.return_to_launch)

    def goto(self, position: GeoPoint) -> Ack:
        """DO_REPOSITION to a global position (heading kept): PX4 flies there in AUTO.LOITER."""
        n, e, d = geo_to_ned(self.origin, position.lat_deg, position.lon_deg, position.alt_amsl_m)
        return self._command(lambda: self.model.goto((n, e, d)))

    def set_mode(self, mode: FlightMode) -> Ack:
        return self._command(lambda: self.model.set_mode(mode))

    def velocity_setpoint(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float) -> None:
        """An offboard velocity setpoint in the local NED frame (SET_POSITION_TARGET_LOCAL_NED)."""
        self._setpoint(OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=vel_ned_m_s, yaw_rad=yaw_rad))

    def position_setpoint(self, pos_ned_m: tuple[float, float, float], yaw_rad: float) -> None:
        """An offboard position setpoint in the local NED frame (SET_POSITION_TARGET_LOCAL_NED)."""
        self._setpoint(OffboardSetpoint(SetpointFrame.LOCAL_NED, pos_m=pos_ned_m, yaw_rad=yaw_rad))

    def landing_target_local(self, pos_ned_m: tuple[float, float, float]) -> None:
        """LANDING_TARGET, MAV_FRAME_LOCAL_NED, position_valid (lost as a setpoint is)."""
        if not self._uplink_lost():
            self.model.landing_target_local(pos_ned_m)

    def landing_target_angles(self, tan_x: float, tan_y: float) -> None:
        """LANDING_TARGET without position_valid: the angles' tangents, for PX4's estimator."""
        if not self._uplink_lost():
            self.model.landing_target_angles(tan_x, tan_y)

    def _uplink_lost(self) -> bool:
        return self._packet_lost() or self.world.faults.deaf(self.which, self.world.time_s)

    def _setpoint(self, sp: OffboardSetpoint) -> None:
        if self._uplink_lost():
            return
        self.model.offboard_setpoint(sp)

    def last_status_text(self) -> str | None:
        return self.model.outbox[-1].text if self.model.outbox else None  # the outbox keeps no times
