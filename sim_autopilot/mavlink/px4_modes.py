"""PX4's custom_mode encoding: custom_mode = (main_mode << 16) | (sub_mode << 24)."""

from __future__ import annotations

from ..modes import FlightMode

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
MAIN_STABILIZED = 7
SUB_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "PRECLAND": 9}

_MODE_TO_MAIN_SUB: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (MAIN_MANUAL, 0),
    FlightMode.POSCTL: (MAIN_POSCTL, 0),
    FlightMode.ALTCTL: (MAIN_ALTCTL, 0),
    FlightMode.STABILIZED: (MAIN_STABILIZED, 0),
    FlightMode.OFFBOARD: (MAIN_OFFBOARD, 0),
    FlightMode.HOLD: (MAIN_AUTO, SUB_AUTO["LOITER"]),
    FlightMode.TAKEOFF: (MAIN_AUTO, SUB_AUTO["TAKEOFF"]),
    FlightMode.LAND: (MAIN_AUTO, SUB_AUTO["LAND"]),
    FlightMode.RTL: (MAIN_AUTO, SUB_AUTO["RTL"]),
    FlightMode.MISSION: (MAIN_AUTO, SUB_AUTO["MISSION"]),
    FlightMode.PRECLAND: (MAIN_AUTO, SUB_AUTO["PRECLAND"]),
}
_MAIN_SUB_TO_MODE = {v: k for k, v in _MODE_TO_MAIN_SUB.items()}

# base_mode flags
CUSTOM_MODE_ENABLED = 1
STABILIZE_ENABLED = 16
GUIDED_ENABLED = 8
AUTO_ENABLED = 4
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128


def custom_mode(mode: FlightMode) -> int:
    main, sub = _MODE_TO_MAIN_SUB[mode]
    return (main << 16) | (sub << 24)


def mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The FlightMode PX4 would select for a DO_SET_MODE / SET_MODE request, or None if unknown."""
    if main == MAIN_AUTO and sub == 0:
        sub = SUB_AUTO["LOITER"]
    if main in (MAIN_POSCTL, MAIN_OFFBOARD, MAIN_MANUAL, MAIN_ALTCTL, MAIN_STABILIZED):
        sub = 0
    return _MAIN_SUB_TO_MODE.get((main, sub))


def mode_from_custom(custom: int) -> FlightMode | None:
    return mode_from_main_sub((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)


def base_mode(mode: FlightMode, armed: bool) -> int:
    """base_mode as PX4 sets it: 29 disarmed AUTO, 157 armed AUTO, 145 armed OFFBOARD, 209 armed POSCTL."""
    flags = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED
    if mode in (
        FlightMode.HOLD,
        FlightMode.TAKEOFF,
        FlightMode.LAND,
        FlightMode.RTL,
        FlightMode.MISSION,
        FlightMode.PRECLAND,
    ):
        flags |= AUTO_ENABLED | GUIDED_ENABLED
    elif mode in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.STABILIZED, FlightMode.MANUAL):
        flags |= MANUAL_INPUT_ENABLED
    if armed:
        flags |= SAFETY_ARMED
    return flags
