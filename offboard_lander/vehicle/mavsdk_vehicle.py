"""The Vehicle interface over MAVSDK 4: the state node, and the command manager.

The command manager hides MAVSDK 4's pitfalls (each one measured against MAVSDK 4.1):
- a command call that is abandoned while it waits for its ack hangs the teardown: every command
  runs as its own task, shielded from the caller's cancellation, and ``close`` lets the ones in
  flight finish (MAVSDK times them out itself) before the connection goes away;
- MAVSDK's offboard plugin re-sends the last setpoint on its own and stops silently when no
  heartbeat shows OFFBOARD: ``start_offboard`` waits until the vehicle reports OFFBOARD, or
  fails saying so. The actions stream their own setpoints at 100 Hz on absolute deadlines.
- that same check also forgets a setpoint set *before* ``start()`` (its 3 s grace period runs
  from the last ``start()``): a heartbeat arriving between the two makes ``start()`` fail with
  NO_SETPOINT_SET. ``start_offboard`` sets the last setpoint again in the same call, just before.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import AsyncIterator, Awaitable, Callable

from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkDirectError, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from ..clock import Clock
from ..errors import CommandRefused, LinkError, ModeNotSeen
from ..sched import make_realtime_since, native_threads
from .discovery import add_connections, check_url, ground_station, systems_by_id
from .interface import GeoPosition, VehicleState
from .landing_target import LandingTarget
from .state_node import StateNode, command_long

log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 10.0  # MAVSDK retries and times out a command itself well inside this
PARAM_TIMEOUT_S = 5.0  # one parameter read or write (MAVSDK retries it itself)
PARAM_NO_ANSWER = {"TIMEOUT", "DOES_NOT_EXIST"}
PARAM_WRONG_TYPE = {"WRONG_TYPE", "TYPE_MISMATCH"}
MODE_TIMEOUT_S = 3.0
TEARDOWN_TIMEOUT_S = 5.0
TAKEOFF_ALTITUDE_TRIES = 2  # MIS_TAKEOFF_ALT set, read back, set once more if PX4 does not have it
TAKEOFF_ALTITUDE_TOLERANCE_M = 0.05
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
PX4_MAIN_AUTO, PX4_SUB_AUTO_PRECLAND = 4, 9  # src/modules/commander/px4_custom_mode.h
MAV_RESULT_NAMES = {1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED"}


class MavsdkVehicle:
    def __init__(self, name: str, system, clock: Clock, sysid: int = 1):
        self.name = name
        self.clock = clock
        self.node = StateNode(name, TelemetryAsync(system), clock, MavlinkDirectAsync(system), sysid)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._params = ParamAsync(system)
        # the blocking plugin under the wrapper: a setpoint call only stores the setpoint and sends
        # one datagram (microseconds), so it runs on the loop, on its deadline. The wrapper's hop
        # through the default executor added milliseconds of jitter to the 100 Hz stream.
        self._setpoints = self._offboard._plugin
        self._last_setpoint: tuple[Callable[[object], object], object] | None = None
        self.last_velocity_ned_m_s: tuple[float, float, float] | None = None
        self._in_flight: set[asyncio.Task] = set()

    # -- state ------------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        return self.node.state()

    def local_time(self, t_vehicle_s: float) -> float:
        return self.node.local_time(t_vehicle_s)

    def last_status_text(self, since_s: float) -> str | None:
        return self.node.last_status_text(since_s)

    # -- commands ---------------------------------------------------------------------------------
    async def _command(self, what: str, call: Callable[[], Awaitable]) -> None:
        task = asyncio.create_task(asyncio.wait_for(call(), COMMAND_TIMEOUT_S), name=f"{self.name} {what}")
        self._in_flight.add(task)
        task.add_done_callback(self._in_flight.discard)
        try:
            await asyncio.shield(task)
        except (ActionError, OffboardError) as err:
            if err.result.name == "TIMEOUT":  # MAVSDK's own resends went unanswered: PX4 may have obeyed
                raise LinkError(f"{self.name}: no answer to {what} (MAVSDK timed out)") from None
            said = self.last_status_text(self.clock.now() - 2.0)
            raise CommandRefused(
                f"{self.name}: {what} refused ({err.result.name})" + (f": {said}" if said else "")
            ) from None
        except TimeoutError:
            raise LinkError(f"{self.name}: no answer to {what} within {COMMAND_TIMEOUT_S:.0f} s") from None

    async def _wait_mode(self, mode: str, what: str) -> None:
        deadline = self.clock.now() + MODE_TIMEOUT_S
        while self.node.state().flight_mode != mode:
            if self.clock.now() > deadline:
                got = self.node.state().flight_mode  # acknowledged, not seen: it may yet switch
                raise ModeNotSeen(f"{self.name}: {what}: still {got} after {MODE_TIMEOUT_S:.0f} s, "
                                  f"not {mode}")  # fmt: skip
            await self.clock.sleep_until(self.clock.now() + 0.02)

    async def arm(self) -> None:
        await self._command("arm", self._action.arm)

    async def disarm(self) -> None:
        await self._command("disarm", self._action.disarm)

    async def force_disarm(self) -> None:
        await self._command("forced disarm", self._action.kill)  # MAVSDK's kill: param2 21196

    async def takeoff(self, altitude_m: float) -> None:
        """PX4 takes off to MIS_TAKEOFF_ALT (MAVSDK's takeoff leaves the command's altitude unset):
        the value is read back before the takeoff, set once more if PX4 does not have it, and the
        takeoff refused if it still does not (PX4 SITL once took off to its default 2.5 m instead)."""
        for _ in range(TAKEOFF_ALTITUDE_TRIES):
            await self._command("set takeoff altitude", lambda: self._action.set_takeoff_altitude(altitude_m))
            try:
                has = await asyncio.wait_for(self._action.get_takeoff_altitude(), COMMAND_TIMEOUT_S)
            except (ActionError, TimeoutError):
                raise LinkError(f"{self.name}: no answer to the takeoff altitude's read-back") from None
            if abs(has - altitude_m) <= TAKEOFF_ALTITUDE_TOLERANCE_M:
                break
            log.warning("%s: PX4's takeoff altitude is %.1f m, not %.1f m", self.name, has, altitude_m)
        else:
            raise CommandRefused(f"{self.name}: takeoff not sent: PX4 keeps its takeoff altitude at "
                                 f"{has:.1f} m, not {altitude_m:.1f} m")  # fmt: skip
        await self._command("takeoff", self._action.takeoff)

    async def land(self) -> None:
        await self._command("land", self._action.land)

    async def hold(self) -> None:
        await self._command("hold", self._action.hold)

    async def return_to_launch(self) -> None:
        await self._command("return", self._action.return_to_launch)

    async def precision_land(self) -> None:
        """DO_SET_MODE to AUTO.PRECLAND (MAVSDK's Action has no precision landing)."""
        mode = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO, PX4_SUB_AUTO_PRECLAND)
        cmd = command_long(self.node.sysid, MAV_CMD_DO_SET_MODE, *mode)
        await self._command("precision land", lambda: self._direct_command(cmd))
        await self._wait_mode("PRECLAND", "precision land")

    async def _direct_command(self, cmd: MavlinkMessage) -> None:
        try:
            ack = await self.node.direct.send_command(cmd)
        except MavlinkDirectError as err:
            raise LinkError(f"{self.name}: no answer to {cmd.message_name} ({err})") from None
        result = int(json.loads(ack.fields_json or "{}").get("result", -1))
        if result != 0:
            said = self.last_status_text(self.clock.now() - 2.0)
            name = MAV_RESULT_NAMES.get(result, str(result))
            raise CommandRefused(f"{self.name}: mode change refused ({name})" + (f": {said}" if said else ""))

    async def send_landing_target(self, target: LandingTarget) -> None:
        """On the loop: MavlinkDirect packs and sends one datagram (no hop through an executor)."""
        msg = MavlinkMessage("LANDING_TARGET", 0, 0, self.node.sysid, 0, json.dumps(target.fields()))
        try:
            self.node.direct._plugin.send_message(msg)
        except MavlinkDirectError as err:
            raise LinkError(f"{self.name}: LANDING_TARGET not sent ({err})") from None

    async def goto_location(self, target: GeoPosition) -> None:
        lat, lon, alt = target.lat_deg, target.lon_deg, target.alt_amsl_m
        yaw = math.nan  # PX4 keeps the heading (MAVLink's DO_REPOSITION, param 4)
        await self._command("goto", lambda: self._action.goto_location(lat, lon, alt, yaw))

    async def start_offboard(self) -> None:
        if self._last_setpoint is None:
            raise CommandRefused(f"{self.name}: offboard start refused: no setpoint was set before it")
        send, setpoint = self._last_setpoint

        def start() -> None:
            send(setpoint)  # MAVSDK may have dropped it on a heartbeat since (see the module doc)
            self._setpoints.start()

        loop = asyncio.get_running_loop()
        await self._command("offboard start", lambda: loop.run_in_executor(None, start))
        await self._wait_mode("OFFBOARD", "offboard start")

    async def stop_offboard(self) -> None:
        await self._command("offboard stop", self._offboard.stop)

    async def set_velocity_ned(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float) -> None:
        vn, ve, vd = vel_ned_m_s
        self._send_setpoint("velocity", self._setpoints.set_velocity_ned,
                            VelocityNedYaw(vn, ve, vd, math.degrees(yaw_rad)))  # fmt: skip
        self.last_velocity_ned_m_s = (vn, ve, vd)

    async def set_position_ned(self, pos_ned_m: tuple[float, float, float], yaw_rad: float) -> None:
        """A position setpoint, local NED: re-sent by MAVSDK on its own, it still ends in a hover there."""
        n, e, d = pos_ned_m
        self._send_setpoint("position", self._setpoints.set_position_ned,
                            PositionNedYaw(n, e, d, math.degrees(yaw_rad)))  # fmt: skip
        self.last_velocity_ned_m_s = None

    def _send_setpoint(self, what: str, send: Callable[[object], object], setpoint: object) -> None:
        try:
            send(setpoint)
        except OffboardError as err:
            raise LinkError(f"{self.name}: {what} setpoint not sent ({err.result.name})") from None
        self._last_setpoint = (send, setpoint)

    # -- parameters -------------------------------------------------------------------------------
    async def get_param(self, name: str, integer: bool) -> float | None:
        """A PX4 parameter's value; None if no answer came for that name (PX4 answers no
        PARAM_REQUEST_READ for a name it does not have: MAVSDK times out). Of the other type than
        asked: read as that. Any other failure: LinkError."""
        for as_int in (integer, not integer):
            get = self._params.get_param_int if as_int else self._params.get_param_float
            try:
                return float(await asyncio.wait_for(get(name), PARAM_TIMEOUT_S))
            except ParamError as err:
                if err.result.name in PARAM_WRONG_TYPE:
                    continue
                if err.result.name in PARAM_NO_ANSWER:
                    return None
                raise LinkError(f"{self.name}: reading {name}: {err.result.name}") from None
            except TimeoutError:
                return None
        raise LinkError(f"{self.name}: reading {name}: neither an int nor a float")

    async def set_param(self, name: str, value: float, integer: bool) -> None:
        p = self._params
        call = p.set_param_int(name, int(value)) if integer else p.set_param_float(name, float(value))
        try:
            await asyncio.wait_for(call, PARAM_TIMEOUT_S)
        except ParamError as err:
            raise LinkError(f"{self.name}: setting {name} to {value:g}: {err.result.name}") from None
        except TimeoutError:
            raise LinkError(f"{self.name}: setting {name}: no answer in {PARAM_TIMEOUT_S:.0f} s") from None

    async def close(self) -> None:
        """Let the commands in flight finish before the connection is torn down."""
        if self._in_flight:
            await asyncio.wait(list(self._in_flight), timeout=TEARDOWN_TIMEOUT_S)


@contextlib.asynccontextmanager
async def connect_vehicles(
    robots: dict[str, tuple[str, int]], clock: Clock, timeout_s: float = 30.0, realtime_priority: bool = True
) -> AsyncIterator[dict[str, MavsdkVehicle]]:
    """``{name: (connection URL, system id)}`` -> connected vehicles, their state nodes running.

    LinkError when a URL is malformed or cannot be opened, or a system does not show up (with a
    position, a global position, a home and its local frame's origin) within ``timeout_s``. With
    ``realtime_priority``, MAVSDK's threads, which send the setpoints, run under SCHED_FIFO where
    permitted (``sched``)."""
    urls = list(dict.fromkeys(url for url, _ in robots.values()))
    for url in urls:
        check_url(url)
    threads_before = native_threads()
    async with ground_station() as mavsdk:
        await add_connections(mavsdk, urls)
        systems = await systems_by_id(mavsdk, {sid for _, sid in robots.values()}, timeout_s)
        if realtime_priority:
            make_realtime_since(threads_before, "MAVSDK's threads")
        vehicles = {name: MavsdkVehicle(name, systems[sid], clock, sid) for name, (_, sid) in robots.items()}
        nodes = [asyncio.create_task(v.node.run(), name=f"{name} state") for name, v in vehicles.items()]
        try:
            deadline = clock.now() + timeout_s
            while not all(v.node.ready for v in vehicles.values()):
                if clock.now() > deadline:
                    waiting = [n for n, v in vehicles.items() if not v.node.ready]
                    raise LinkError(
                        f"no position, home and origin from {', '.join(waiting)} within {timeout_s:.0f} s"
                    )
                await clock.sleep_until(clock.now() + 0.05)
            yield vehicles
        finally:
            for v in vehicles.values():
                await v.close()
            for task in nodes:
                task.cancel()
            await asyncio.gather(*nodes, return_exceptions=True)
