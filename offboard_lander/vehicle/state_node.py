"""The robot state node: MAVSDK telemetry subscriptions folded into one uniform VehicleState.

One task per subscription (MAVSDK reports changes only, so each stream keeps its latest value);
``state()`` assembles them without waiting. The state's ``t_s`` is the local clock when the last
position and velocity arrived, so a vehicle that falls silent has a state that stops advancing:
the actions' StaleWatch sees it. Vehicle timestamps (ATTITUDE's boot time) give the map from the
vehicle's clock to the local one that frames stamped by the vehicle need (``local_time``).

The flight mode comes from PX4's HEARTBEAT and, faster, from its CURRENT_MODE, asked for at 20 Hz
(PX4 sends it when its vehicle_status changes): a mode change by anyone else is seen within a few
tens of milliseconds rather than up to a second later. ``ModeReports`` folds the two, one source at a
time, and says whether one of PX4's failsafes flies the vehicle (mode_reports.py).

The local frame's origin is asked for once (GPS_GLOBAL_ORIGIN: PX4's EKF origin). It is not the
home: PX4 moves home to wherever the vehicle arms, so after a flight that landed somewhere else
the home is metres from the origin. A vehicle that does not answer gets the first home it
reported instead, and the log says so.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections import deque

from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, TelemetryError

from ..clock import Clock
from ..errors import LinkError
from .clock_map import VehicleClockMap
from .interface import GeoPosition, VehicleState
from .mode_reports import ModeReports

log = logging.getLogger(__name__)

STATE_RATE_HZ = 100.0
ORIGIN_TRIES = 3
ORIGIN_TIMEOUT_S = 5.0  # per try; MAVSDK retries the request itself within it
CURRENT_MODE_ID = 436
MAV_CMD_SET_MESSAGE_INTERVAL = 511
CURRENT_MODE_INTERVAL_US = 50_000  # at most 20 Hz, and only when the mode may have changed


def command_long(sysid: int, command: int, *params: float) -> MavlinkMessage:
    """A COMMAND_LONG to the autopilot (component 1) of ``sysid`` for MavlinkDirect's send_command;
    the parameters not given are 0."""
    fields = {"target_system": sysid, "target_component": 1, "confirmation": 0, "command": command}
    fields |= {f"param{i}": params[i - 1] if i <= len(params) else 0 for i in range(1, 8)}
    return MavlinkMessage("COMMAND_LONG", 0, 0, sysid, 1, json.dumps(fields))


class StateNode:
    def __init__(self, name: str, telemetry: TelemetryAsync, clock: Clock,
                 direct: MavlinkDirectAsync, sysid: int = 1):  # fmt: skip
        self.name = name
        self.tel = telemetry
        self.direct, self.sysid = direct, sysid
        self.clock = clock
        self._t: float | None = None
        self._pos = (math.nan,) * 3
        self._vel = (math.nan,) * 3
        self._att = (0.0, 0.0, 0.0)
        self._geo: GeoPosition | None = None
        self._home: GeoPosition | None = None
        self._first_home: GeoPosition | None = None
        self._origin: GeoPosition | None = None
        self._armed = False
        self._in_air = False
        self._landed = "UNKNOWN"
        self._modes = ModeReports()
        self._armable = False
        self._health_ok = False
        self._battery_pct = math.nan
        self._clock_map = VehicleClockMap()  # the vehicle's clock, from the attitude's stamps
        self._texts: deque[tuple[float, str]] = deque(maxlen=20)
        self._heard: set[str] = set()

    # -- the subscriptions ------------------------------------------------------------------------
    async def run(self) -> None:
        """Until cancelled: ask for 100 Hz position and attitude, then follow every stream."""
        for set_rate in (self.tel.set_rate_position_velocity_ned, self.tel.set_rate_attitude_euler):
            with contextlib.suppress(Exception):  # a vehicle that refuses keeps its own rate
                await asyncio.wait_for(set_rate(STATE_RATE_HZ), 3.0)
        await self._ask_current_mode()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._ask_origin())
            for follow in (
                self._position_velocity, self._attitude, self._position, self._home_position,
                self._armed_state, self._in_air_state, self._landed_state, self._current_mode,
                self._heartbeat, self._health, self._battery, self._status_text,
            ):  # fmt: skip
                tg.create_task(self._keep(follow))

    async def _keep(self, follow) -> None:
        """A stream that fails is logged and followed again: one bad message must not end the node."""
        while True:
            try:
                await follow()
            except Exception as err:  # MAVSDK raises plain errors from its callbacks
                log.warning(
                    "%s: telemetry stream %s failed (%s); following it again", self.name, follow.__name__, err
                )
            await self.clock.sleep_until(self.clock.now() + 1.0)

    async def _position_velocity(self) -> None:
        async for pv in self.tel.subscribe_position_velocity_ned():
            p, v = pv.position, pv.velocity
            self._pos = (p.north_m, p.east_m, p.down_m)
            self._vel = (v.north_m_s, v.east_m_s, v.down_m_s)
            self._t = self.clock.now()

    async def _attitude(self) -> None:
        async for a in self.tel.subscribe_attitude_euler():
            self._att = (math.radians(a.roll_deg), math.radians(a.pitch_deg), math.radians(a.yaw_deg))
            if a.timestamp_us:
                self._clock_map.add(self.clock.now(), a.timestamp_us / 1e6)

    async def _position(self) -> None:
        async for p in self.tel.subscribe_position():
            self._geo = GeoPosition(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)

    async def _home_position(self) -> None:
        async for p in self.tel.subscribe_home():
            self._home = GeoPosition(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
            self._first_home = self._first_home or self._home

    async def _ask_origin(self) -> None:
        for _ in range(ORIGIN_TRIES):
            try:
                o = await asyncio.wait_for(self.tel.get_gps_global_origin(), ORIGIN_TIMEOUT_S)
            except (TelemetryError, TimeoutError, RuntimeError) as err:  # MAVSDK raises plain ones too
                log.info("%s: no GPS_GLOBAL_ORIGIN yet (%s)", self.name, err)
                continue
            self._origin = GeoPosition(o.latitude_deg, o.longitude_deg, o.altitude_m)
            return
        while self._first_home is None:
            await self.clock.sleep_until(self.clock.now() + 0.1)
        self._origin = self._first_home
        log.warning(
            "%s: the vehicle does not report its local frame's origin (GPS_GLOBAL_ORIGIN): the first "
            "home it reported stands in, so GPS positions in its local frame may be off by as much "
            "as home is from the EKF origin",
            self.name,
        )

    async def _armed_state(self) -> None:
        async for armed in self.tel.subscribe_armed():
            self._armed = bool(armed)
            self._heard.add("armed")

    async def _in_air_state(self) -> None:
        async for in_air in self.tel.subscribe_in_air():
            self._in_air = bool(in_air)
            self._heard.add("in_air")

    async def _landed_state(self) -> None:
        async for s in self.tel.subscribe_landed_state():
            self._landed = s.name
            self._heard.add("landed")

    async def _ask_current_mode(self) -> None:
        """PX4's CURRENT_MODE at up to 20 Hz, asked for once (one that refuses keeps the heartbeat's pace)."""
        interval = (CURRENT_MODE_ID, CURRENT_MODE_INTERVAL_US)
        ask = command_long(self.sysid, MAV_CMD_SET_MESSAGE_INTERVAL, *interval)
        try:
            await asyncio.wait_for(self.direct.send_command(ask), 3.0)
        except Exception as err:  # MAVSDK raises plain errors too
            log.info("%s: CURRENT_MODE at 20 Hz not granted (%s): mode changes are seen more slowly",
                     self.name, err)  # fmt: skip

    async def _current_mode(self) -> None:
        async for msg in self.direct.subscribe_message("CURRENT_MODE"):
            if msg.system_id == self.sysid and msg.component_id == 1:  # the autopilot's
                cm = json.loads(msg.fields_json)
                custom, intended = int(cm["custom_mode"]), int(cm["intended_custom_mode"])
                self._modes.current_mode(self.clock.now(), custom, intended)

    async def _heartbeat(self) -> None:
        async for msg in self.direct.subscribe_message("HEARTBEAT"):
            if msg.system_id == self.sysid and msg.component_id == 1:  # the autopilot's
                hb = json.loads(msg.fields_json)
                self._modes.heartbeat_heard(
                    self.clock.now(), int(hb["base_mode"]), int(hb["custom_mode"]), int(hb["system_status"])
                )
                self._heard.add("mode")

    async def _health(self) -> None:
        async for h in self.tel.subscribe_health():
            self._armable = bool(h.is_armable)
            self._heard.add("health")
            self._health_ok = bool(
                h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok
            )

    async def _battery(self) -> None:
        async for b in self.tel.subscribe_battery():
            self._battery_pct = float(b.remaining_percent)

    async def _status_text(self) -> None:
        async for st in self.tel.subscribe_status_text():
            self._texts.append((self.clock.now(), st.text))
            log.info("%s says: %s", self.name, st.text)

    # -- reading ----------------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """Every part of the state has been heard at least once (no defaults pass for facts)."""
        return (
            self._t is not None
            and self._geo is not None
            and self._home is not None
            and self._origin is not None
            and self._heard >= {"armed", "in_air", "landed", "mode", "health"}
        )

    def state(self) -> VehicleState:
        if not self.ready:
            raise LinkError(
                f"{self.name}: no position, global position, home and origin from the vehicle yet"
            )
        return VehicleState(
            t_s=self._t,
            pos_ned_m=self._pos,
            vel_ned_m_s=self._vel,
            roll_rad=self._att[0],
            pitch_rad=self._att[1],
            yaw_rad=self._att[2],
            position=self._geo,
            home=self._home,
            origin=self._origin,
            armed=self._armed,
            in_air=self._in_air,
            landed_state=self._landed,
            flight_mode=self._modes.mode,
            mode_t_s=self._modes.mode_t_s,
            armable=self._armable and self._health_ok,
            battery_pct=self._battery_pct,
            failsafe=self._armed and self._modes.failsafe,
            heartbeat=self._modes.heartbeat,
        )

    def local_time(self, t_vehicle_s: float) -> float:
        """A time on the vehicle's boot clock, on the local clock (through the attitude's stamps)."""
        if not self._clock_map.known:
            raise LinkError(f"{self.name}: no timestamped attitude yet to map the vehicle's clock")
        return self._clock_map.to_local(t_vehicle_s)

    def last_status_text(self, since_s: float) -> str | None:
        """The vehicle's latest STATUSTEXT received after ``since_s`` (why it refused, usually)."""
        recent = [text for t, text in self._texts if t >= since_s]
        return recent[-1] if recent else None
