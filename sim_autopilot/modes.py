"""PX4's flight modes, landed states and command results, as the behaviour model speaks them.

Values are MAVLink's where MAVLink has one (MAV_LANDED_STATE, MAV_RESULT); the MAVLink layer
maps FlightMode to PX4's custom_mode.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class FlightMode(enum.StrEnum):
    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    STABILIZED = "STABILIZED"
    HOLD = "AUTO.LOITER"
    TAKEOFF = "AUTO.TAKEOFF"
    LAND = "AUTO.LAND"
    RTL = "AUTO.RTL"
    MISSION = "AUTO.MISSION"
    PRECLAND = "AUTO.PRECLAND"  # src/modules/navigator/precland.cpp (sim_autopilot/precland.py)
    OFFBOARD = "OFFBOARD"


class LandedState(enum.IntEnum):
    """MAVLink's MAV_LANDED_STATE values under MAVSDK's names (Telemetry.LandedState)."""

    UNKNOWN = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKING_OFF = 3
    LANDING = 4


class CommandResult(enum.IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(enum.IntEnum):
    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: Severity
    text: str
