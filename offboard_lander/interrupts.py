"""Where Ctrl-C and SIGTERM go.

Until a mission runs they cancel the main task: nothing is armed yet, so stopping at once is safe.
Once a handler is routed (the MissionManager's ``interrupt``), every signal goes to it instead, for
the rest of the process: the manager ends the run through its emergency behaviour, and nothing that
arrives later can cut that short by cancelling it halfway.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

log = logging.getLogger(__name__)


class Interrupts:
    def __init__(self, task: asyncio.Task | None = None):
        self.task = task
        self.count = 0
        self._handler: Callable[[], None] | None = None

    def route(self, handler: Callable[[], None]) -> None:
        """From now on a signal calls ``handler`` instead of cancelling the task."""
        self._handler = handler

    def __call__(self) -> None:
        self.count += 1
        if self._handler is not None:
            log.warning("interrupt %d: ending the mission through its emergency behaviour", self.count)
            self._handler()
        elif self.task is not None:
            self.task.cancel()
