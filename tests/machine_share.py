"""Real-time tests three at a time on a two-core machine, never more load than it keeps up with.

The Makefile runs the real-time tests on three pytest-xdist workers; each test holds its share of
the machine's SLOTS while it runs (`@pytest.mark.slots(n)`), taken before its timeout starts
(tests/conftest.py). A flight that renders and detects the marker (simulator, camera and `fly`:
about half a core) takes 2, the default; a flight without the camera takes 1 (a third of a core,
PX4 SITL's own included); a flood of packets or the wheel's build and install (a core) takes 4; a
dozen CLIs starting at once, all 5. So two camera flights and one without can run at once, never
three camera flights: on two cores those starve and fail. The slots are fcntl locks on files the
run's workers share; a turnstile lets one test at a time gather its slots, so a test that needs
many is not passed over. They count this run's tests only, not other processes on the machine.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

SLOTS = 5
CAMERA_FLIGHT = 2  # a real-time test's share unless it says otherwise
WAIT_MAX_S = 1800.0  # for its slots: longer than any test holds them
POLL_S = 0.1


@contextlib.contextmanager
def machine(folder: Path, slots: int) -> Iterator[None]:
    """Hold ``slots`` of the machine's SLOTS (shared by the run's workers in ``folder``). Taken once
    per test (conftest.py's hook), never nested: flock locks belong to each open file, and a
    process that asked for more while holding some would wait on itself."""
    if not 1 <= slots <= SLOTS:
        raise ValueError(f"a test holds 1 to {SLOTS} slots, not {slots}")
    fds: list[int] = []
    try:
        turnstile = os.open(folder / "turnstile.lock", os.O_RDWR | os.O_CREAT)
        fds.append(turnstile)
        fcntl.flock(turnstile, fcntl.LOCK_EX)  # one test at a time gathers its slots
        slot_fds = [os.open(folder / f"slot{i}.lock", os.O_RDWR | os.O_CREAT) for i in range(SLOTS)]
        fds += slot_fds
        held: set[int] = set()
        give_up = time.monotonic() + WAIT_MAX_S
        while len(held) < slots:
            for i, fd in enumerate(slot_fds):
                if i not in held and len(held) < slots:
                    with contextlib.suppress(BlockingIOError):
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                        held.add(i)
            if len(held) < slots:
                if time.monotonic() > give_up:
                    raise TimeoutError(
                        f"{slots} of the machine's {SLOTS} slots not free in {WAIT_MAX_S:.0f} s"
                    )
                time.sleep(POLL_S)  # the other workers' tests end and give theirs back
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        yield
    finally:
        for fd in fds:
            os.close(fd)  # and with it its lock
