"""Real-time tests three at a time on a two-core machine, never more load than it keeps up with.

The Makefile runs the real-time tests on three pytest-xdist workers; each test holds its share of
the machine's SLOTS while it runs (`@pytest.mark.slots(n)`). A flight that renders and detects the
marker (simulator, camera and `fly`: about half a core) takes 2, the default; a flight without
the camera takes 1 (a third of a core, PX4 SITL's own included); a flood of packets or the
wheel's build and install (a core) takes 4; a dozen CLIs starting at once, all 5. So two camera
flights and one without can run at once, never three camera flights: on two cores those starve
and fail. The slots are fcntl locks on files the session's workers share; a turnstile lets one
test at a time gather its slots, so a test that needs many is not passed over.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import os
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

SLOTS = 5
CAMERA_FLIGHT = 2  # a real-time test's share unless it says otherwise
POLL_S = 0.1


@contextlib.contextmanager
def machine(folder: Path, slots: int) -> Iterator[None]:
    """Hold ``slots`` of the machine's SLOTS (shared by the run's workers in ``folder``)."""
    if not 1 <= slots <= SLOTS:
        raise ValueError(f"a test holds 1 to {SLOTS} slots, not {slots}")
    fds = [os.open(folder / f"slot{i}.lock", os.O_RDWR | os.O_CREAT, 0o666) for i in range(SLOTS)]
    turnstile = os.open(folder / "turnstile.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(turnstile, fcntl.LOCK_EX)  # one test at a time gathers its slots
        held: set[int] = set()
        while len(held) < slots:
            for i, fd in enumerate(fds):
                if i not in held and len(held) < slots:
                    with contextlib.suppress(BlockingIOError):
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                        held.add(i)
            if len(held) < slots:
                time.sleep(POLL_S)  # the other workers' tests end and give theirs back
        os.close(turnstile)
        turnstile = -1
        yield
    finally:
        for fd in (*fds, turnstile):
            if fd >= 0:
                os.close(fd)  # and with it its lock


@contextlib.asynccontextmanager
async def exclusive(path: Path, poll_s: float = POLL_S) -> AsyncIterator[None]:
    """``async with exclusive(path):`` one holder at a time across processes (a cancellable wait)."""
    held = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        while True:
            try:
                fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                await asyncio.sleep(poll_s)
        yield
    finally:
        os.close(held)  # and with it the lock
