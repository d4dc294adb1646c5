"""The seam every action flies through: one uniform vehicle state, and the Vehicle interface.

Two implementations: the MAVSDK link (real PX4 or `offboard-lander sim`: mavsdk_vehicle.py) and the
simulator in-process, for lockstep trials (inprocess.py). Positions are in the vehicle's own local
NED frame, whose origin is ``origin`` (PX4's EKF origin, GPS_GLOBAL_ORIGIN: where the estimator
started, not where the vehicle last armed, which is ``home``); global positions in WGS84; times in
the vehicle's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from .landing_target import LandingTarget


@dataclass(frozen=True, slots=True)
class GeoPosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The paper's uniform robot state, for the UAV and the UGV alike."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    position: GeoPosition
    home: GeoPosition  # where it armed last (PX4 moves it on every arming)
    origin: GeoPosition  # of the local frame: project a global position from here into it
    armed: bool
    in_air: bool
    landed_state: str  # MAVSDK's names: UNKNOWN, ON_GROUND, IN_AIR, TAKING_OFF, LANDING
    flight_mode: str  # HOLD, TAKEOFF, LAND, OFFBOARD, POSCTL, RETURN_TO_LAUNCH, MISSION ...
    armable: bool = True  # and its position estimates are healthy
    battery_pct: float = math.nan
    # one of PX4's failsafes flies another mode than the user's: CURRENT_MODE's custom_mode is not
    # its intended_custom_mode (src/modules/mavlink/streams/CURRENT_MODE.hpp), while armed
    failsafe: bool = False
    # the last HEARTBEAT's armed bit and mode: one snapshot of PX4's vehicle_status, where MAVSDK's
    # armed state and the faster CURRENT_MODE may be a moment apart (None: none heard yet)
    heartbeat: tuple[bool, str] | None = None
    # when the mode was last heard, on the local clock (None: with the rest of the state, at t_s)
    mode_t_s: float | None = None


class Vehicle(Protocol):
    name: str
    last_velocity_ned_m_s: tuple[float, float, float] | None  # the last velocity setpoint sent

    def state(self) -> VehicleState: ...

    async def arm(self) -> None: ...

    async def disarm(self) -> None:
        """PX4's disarm, which it refuses unless its land detector says landed or maybe landed."""
        ...

    async def force_disarm(self) -> None:
        """PX4's forced disarm (MAV_CMD_COMPONENT_ARM_DISARM, param2 21196): the motors stop wherever
        the vehicle is. Only for a vehicle standing on its deck that PX4's land detector cannot see."""
        ...

    async def takeoff(self, altitude_m: float) -> None: ...

    async def land(self) -> None: ...

    async def hold(self) -> None: ...

    async def precision_land(self) -> None:
        """PX4's precision landing (AUTO.PRECLAND, src/modules/navigator/precland.cpp): it flies to
        the LANDING_TARGETs it is sent and lands on them."""
        ...

    async def send_landing_target(self, target: LandingTarget) -> None:
        """One LANDING_TARGET (landing_target.py), sent at once; no answer comes back."""
        ...

    async def goto_location(self, target: GeoPosition) -> None:
        """PX4's reposition (MAV_CMD_DO_REPOSITION): it flies to ``target`` in Hold (AUTO.LOITER), at
        its own speed and keeping its heading, and holds there."""
        ...

    async def start_offboard(self) -> None: ...

    async def stop_offboard(self) -> None: ...

    async def set_velocity_ned(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float) -> None: ...

    async def set_position_ned(self, pos_ned_m: tuple[float, float, float], yaw_rad: float) -> None: ...

    async def return_to_launch(self) -> None: ...

    def local_time(self, t_vehicle_s: float) -> float:
        """A time on the vehicle's clock (frames it stamped) on the clock of ``state().t_s``."""
        ...

    def last_status_text(self, since_s: float) -> str | None:
        """The vehicle's latest STATUSTEXT received after ``since_s`` (state's clock), if any."""
        ...
