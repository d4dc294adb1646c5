"""The app's Vehicle interface over the simulator's PX4 models (what MAVSDK would see, in-process)."""

from __future__ import annotations

from offboard_lander.errors import CommandRefused
from offboard_lander.vehicle.interface import GeoPosition, VehicleState

from ..geo import ned_to_geo
from ..modes import CommandResult, FlightMode
from ..setpoints import OffboardSetpoint, SetpointFrame
from ..world import World

# FlightMode as MAVSDK's Telemetry names it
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
}


class InProcessVehicle:
    def __init__(self, world: World, which: str):
        self.world = world
        self.name = which
        self.model = world.uav if which == "uav" else world.ugv
        self.origin = ned_to_geo(world.home, *self.model.origin_ned_m)  # of its local frame
        self._origin = GeoPosition(self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_amsl_m)
        self.commands: list[str] = []
        self._cached: tuple[int, VehicleState] | None = None
        self._home: tuple[tuple[float, ...], GeoPosition] | None = None  # moves on arming only
        self.last_velocity_ned_m_s: tuple[float, float, float] | None = None

    def state(self) -> VehicleState:
        """What the vehicle reports now (the same object within one world tick)."""
        if self._cached is not None and self._cached[0] == self.world.tick:
            return self._cached[1]
        state = self._state()
        self._cached = (self.world.tick, state)
        return state

    def _state(self) -> VehicleState:
        m = self.model
        e = m.est
        g = ned_to_geo(self.origin, *e.pos_ned_m)
        return VehicleState(
            t_s=self.world.time_s,
            pos_ned_m=tuple(e.pos_ned_m.tolist()),
            vel_ned_m_s=tuple(e.vel_ned_m_s.tolist()),
            roll_rad=e.roll_rad,
            pitch_rad=e.pitch_rad,
            yaw_rad=e.yaw_rad,
            position=GeoPosition(g.lat_deg, g.lon_deg, g.alt_amsl_m),
            home=self._home_position(),
            origin=self._origin,
            armed=m.armed,
            in_air=not m.landed,
            landed_state=m.landed_state.name,
            flight_mode=MODE_NAMES[m.nav_mode],
            armable=m.preflight_ok(),
        )

    def _home_position(self) -> GeoPosition:
        key = tuple(self.model.home_ned_m.tolist())
        if self._home is None or self._home[0] != key:
            h = ned_to_geo(self.origin, *key)
            self._home = (key, GeoPosition(h.lat_deg, h.lon_deg, h.alt_amsl_m))
        return self._home[1]

    def _check(self, what: str, result: CommandResult) -> None:
        self.commands.append(what)
        if result is not CommandResult.ACCEPTED:
            said = self.model.outbox[-1].text if self.model.outbox else "no reason given"
            raise CommandRefused(f"{self.name}: {what} refused ({result.name}): {said}")

    async def arm(self) -> None:
        self._check("arm", self.model.arm())

    async def disarm(self) -> None:
        self._check("disarm", self.model.disarm())

    async def takeoff(self, altitude_m: float) -> None:
        self.model.params.set("MIS_TAKEOFF_ALT", altitude_m)
        self._check("takeoff", self.model.takeoff())

    async def land(self) -> None:
        self._check("land", self.model.land())

    async def hold(self) -> None:
        self._check("hold", self.model.set_mode(FlightMode.HOLD))

    async def start_offboard(self) -> None:
        self._check("offboard start", self.model.set_mode(FlightMode.OFFBOARD))

    async def stop_offboard(self) -> None:
        self._check("offboard stop", self.model.set_mode(FlightMode.HOLD))

    async def set_velocity_ned(self, vel_ned_m_s, yaw_rad: float) -> None:
        self.last_velocity_ned_m_s = tuple(vel_ned_m_s)
        self.model.offboard_setpoint(
            OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=tuple(vel_ned_m_s), yaw_rad=yaw_rad)
        )

    async def return_to_launch(self) -> None:
        self._check("return", self.model.return_to_launch())

    def local_time(self, t_vehicle_s: float) -> float:
        return t_vehicle_s  # one clock: the world's

    def last_status_text(self, since_s: float) -> str | None:
        return self.model.outbox[-1].text if self.model.outbox else None  # the outbox keeps no times

    async def set_position_ned(self, pos_ned_m, yaw_rad: float) -> None:
        self.last_velocity_ned_m_s = None
        self.model.offboard_setpoint(
            OffboardSetpoint(SetpointFrame.LOCAL_NED, pos_m=tuple(pos_ned_m), yaw_rad=yaw_rad)
        )
