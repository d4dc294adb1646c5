"""PX4's custom_mode (HEARTBEAT, CURRENT_MODE) as MAVSDK's Telemetry names the flight mode.

custom_mode = (sub_mode << 24) | (main_mode << 16), PX4's src/modules/commander/px4_custom_mode.h;
the names are MAVSDK's FlightMode (its telemetry maps them the same way).
"""

from __future__ import annotations

MAIN_NAMES = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE",
}  # fmt: skip
AUTO_MAIN = 4
AUTO_NAMES = {
    1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RETURN_TO_LAUNCH", 6: "LAND",
    8: "FOLLOW_ME",
    9: "PRECLAND",  # precision land: MAVSDK's Telemetry names it UNKNOWN, as any sub mode not listed
}  # fmt: skip


def mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == AUTO_MAIN:
        return AUTO_NAMES.get(sub, "UNKNOWN")
    return MAIN_NAMES.get(main, "UNKNOWN")
