"""The Vehicle interface over the simulator's in-process API (sim_autopilot.inprocess): what MAVSDK
would see of the simulator's PX4, called directly, for trials on a virtual clock (offboard_lander.trial).

Telemetry arrives as MAVSDK's does, ``latency_s`` after the vehicle sent it, and is stamped on
arrival (vehicle/state_node.py stamps each position on receipt); 0: the instant it is made."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from sim_autopilot.geo import GeoPoint
from sim_autopilot.inprocess import Ack, Reported, SimVehicle
from sim_autopilot.modes import CommandResult, FlightMode
from sim_autopilot.world import World

from ..errors import CommandRefused, LinkError
from .interface import GeoPosition, VehicleState
from .landing_target import LandingTarget

# the simulator's modes as MAVSDK's Telemetry names them
MODE_NAMES = {
    FlightMode.HOLD: "HOLD",
    FlightMode.TAKEOFF: "TAKEOFF",
    FlightMode.LAND: "LAND",
    FlightMode.RTL: "RETURN_TO_LAUNCH",
    FlightMode.MISSION: "MISSION",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.POSCTL: "POSCTL",
    FlightMode.ALTCTL: "ALTCTL",
    FlightMode.STABILIZED: "STABILIZED",
    FlightMode.MANUAL: "MANUAL",
    FlightMode.PRECLAND: "PRECLAND",
}


# MAVSDK's offboard plugin re-sends the last setpoint at 20 Hz once started, and stops when a
# HEARTBEAT (1 Hz) shows another mode (mavsdk_vehicle.py's pitfalls): after a link lost both ways,
# those re-sends reach PX4 before MAVSDK hears a heartbeat
MAVSDK_RESEND_S = 0.05
HEARTBEAT_S = 1.0
HEARTBEAT_PHASE_S = {"uav": 0.37, "ugv": 0.81}  # each vehicle's first heartbeat, after the world's start


def _geo(p: GeoPoint) -> GeoPosition:
    return GeoPosition(p.lat_deg, p.lon_deg, p.alt_amsl_m)


class InProcessVehicle:
    def __init__(
        self, world: World, which: str, latency_s: float = 0.0, now_s: Callable[[], float] | None = None
    ):
        """``now_s``: the lander's clock on the world's time base (needed with a latency: the world
        steps in 10 ms ticks, the lander reads between them)."""
        if latency_s > 0 and now_s is None:
            raise ValueError("a telemetry latency needs the lander's clock (now_s)")
        self.sim = SimVehicle(world, which)
        self.name = which
        self.commands: list[str] = []  # every command sent, in order
        self.last_velocity_ned_m_s: tuple[float, float, float] | None = None
        self._origin = _geo(self.sim.origin)
        self._state: tuple[object, VehicleState] | None = None
        self._streaming = False  # MAVSDK's offboard plugin started
        self._last_setpoint: tuple = ()  # (the sim's setpoint call, its arguments), for the re-sends
        # PX4's heartbeats come on its own 1 Hz schedule, lost or not (a lost link loses some): after
        # a link lost both ways the re-sends, every 50 ms, reach PX4 before the next one reaches MAVSDK
        self._resend_at, self._heartbeat_at = 0.0, HEARTBEAT_PHASE_S[which]
        self._latency_s, self._now_s = latency_s, now_s
        self._arrived = self.sim.reported()  # the newest report that has reached the lander ...
        self._in_flight: deque[Reported] = deque()  # ... and those on their way, oldest first

    def mavsdk_tick(self, t_s: float) -> None:
        """Once a world tick: what MAVSDK does unasked (the offboard plugin's re-sends, and its stop
        when a heartbeat shows another mode than OFFBOARD)."""
        if self._streaming and self._last_setpoint and t_s >= self._resend_at:
            self._resend_at = t_s + MAVSDK_RESEND_S
            send, *args = self._last_setpoint
            send(*args)
        r = self.sim.reported()  # PX4 reports every tick, read or not (a packet_loss draw each)
        if (
            self._latency_s > 0
            and r is not self._arrived
            and (not self._in_flight or r is not self._in_flight[-1])
        ):
            self._in_flight.append(r)
        if t_s >= self._heartbeat_at:
            self._heartbeat_at += HEARTBEAT_S
            r = self._received()  # heard: the newest report that can have arrived (not lost), ...
            fresh = r.t_s > t_s - self._latency_s - self.sim.world.control_dt + 1e-9
            if fresh and r.mode is not FlightMode.OFFBOARD:  # ... showing another mode
                self._streaming = False

    def _received(self) -> Reported:
        """The newest report that has reached the lander by now."""
        if self._latency_s <= 0:
            return self.sim.reported()
        now = self._now_s()
        while self._in_flight and self._in_flight[0].t_s + self._latency_s <= now + 1e-9:
            self._arrived = self._in_flight.popleft()
        return self._arrived

    def state(self) -> VehicleState:
        """What the vehicle reports now, as it has reached the lander (the same object until the
        next report arrives)."""
        r = self._received()
        if self._state is not None and self._state[0] is r:
            return self._state[1]
        mode = MODE_NAMES[r.mode]
        state = VehicleState(
            t_s=r.t_s + self._latency_s,  # stamped on arrival
            pos_ned_m=r.pos_ned_m,
            vel_ned_m_s=r.vel_ned_m_s,
            roll_rad=r.roll_rad,
            pitch_rad=r.pitch_rad,
            yaw_rad=r.yaw_rad,
            position=_geo(r.position),
            home=_geo(r.home),
            origin=self._origin,
            armed=r.armed,
            in_air=not r.landed,
            landed_state=r.landed_state.name,
            flight_mode=mode,
            armable=r.armable,
            failsafe=r.failsafe,
            heartbeat=(r.armed, mode),  # one snapshot: armed and mode together
        )
        self._state = (r, state)
        return state

    def _check(self, what: str, ack: Ack) -> None:
        self.commands.append(what)
        if ack.result is None:
            raise LinkError(f"{self.name}: no answer to {what} (the link is lost)")
        if ack.result is not CommandResult.ACCEPTED:
            raise CommandRefused(
                f"{self.name}: {what} refused ({ack.result.name}): {ack.text or 'no reason given'}"
            )

    async def arm(self) -> None:
        self._check("arm", self.sim.arm())

    async def disarm(self) -> None:
        self._check("disarm", self.sim.disarm())

    async def force_disarm(self) -> None:
        self._check("forced disarm", self.sim.disarm(force=True))

    async def takeoff(self, altitude_m: float) -> None:
        self._check("takeoff", self.sim.takeoff(altitude_m))

    async def land(self) -> None:
        self._check("land", self.sim.land())

    async def hold(self) -> None:
        self._check("hold", self.sim.set_mode(FlightMode.HOLD))

    async def start_offboard(self) -> None:
        self._check("offboard start", self.sim.set_mode(FlightMode.OFFBOARD))
        self._streaming = True

    async def stop_offboard(self) -> None:
        self._streaming = False
        self._check("offboard stop", self.sim.set_mode(FlightMode.HOLD))

    async def set_velocity_ned(self, vel_ned_m_s, yaw_rad: float) -> None:
        self.last_velocity_ned_m_s = tuple(vel_ned_m_s)
        self._last_setpoint = (self.sim.velocity_setpoint, self.last_velocity_ned_m_s, yaw_rad)
        self.sim.velocity_setpoint(self.last_velocity_ned_m_s, yaw_rad)

    async def set_position_ned(self, pos_ned_m, yaw_rad: float) -> None:
        self.last_velocity_ned_m_s = None
        self._last_setpoint = (self.sim.position_setpoint, tuple(pos_ned_m), yaw_rad)
        self.sim.position_setpoint(tuple(pos_ned_m), yaw_rad)

    async def goto_location(self, target: GeoPosition) -> None:
        self._check("goto", self.sim.goto(GeoPoint(target.lat_deg, target.lon_deg, target.alt_amsl_m)))

    async def return_to_launch(self) -> None:
        self._check("return", self.sim.return_to_launch())

    async def precision_land(self) -> None:
        self._check("precision land", self.sim.set_mode(FlightMode.PRECLAND))

    async def send_landing_target(self, target: LandingTarget) -> None:
        if target.position_valid:
            self.sim.landing_target_local((target.x_m, target.y_m, target.z_m))
        else:
            self.sim.landing_target_angles(target.angle_x, target.angle_y)

    def local_time(self, t_vehicle_s: float) -> float:
        """One clock, the world's; its reports stamped on arrival, as fly's clock map (the least
        receipt - stamp) puts a vehicle time ``latency_s`` later."""
        return t_vehicle_s + self._latency_s

    def last_status_text(self, since_s: float) -> str | None:
        return self.sim.last_status_text()
