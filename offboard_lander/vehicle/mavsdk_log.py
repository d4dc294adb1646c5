"""Send MAVSDK's own (C++) log lines to Python logging, under the logger "mavsdk"."""

from __future__ import annotations

import logging

from mavsdk.logging import LogLevel, log_subscribe

_LEVELS = {
    LogLevel.DEBUG: logging.DEBUG,
    LogLevel.INFO: logging.INFO,
    LogLevel.WARN: logging.WARNING,
    LogLevel.ERROR: logging.ERROR,
}
_log = logging.getLogger("mavsdk")


def route_mavsdk_logs() -> None:
    """Call once, before any Mavsdk instance: MAVSDK then prints nothing by itself."""

    def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        _log.log(_LEVELS.get(level, logging.INFO), "%s", message)
        return True  # handled: suppress MAVSDK's default printing

    log_subscribe(handler)
