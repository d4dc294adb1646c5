"""Real-time scheduling for the setpoint path: the event loop's thread and MAVSDK's own threads.

MAVSDK 4 does not send a setpoint on the caller's thread: it queues it for a sender thread of
its own. On a busy machine that thread and the loop's wait their turn behind everything else (the
camera's decoding, the detector, other processes), and the 100 Hz stream jitters by milliseconds.
Flight software on Linux runs its control path at a real-time priority (PX4 does); so does this:
SCHED_FIFO at a low priority, for the few threads that carry a setpoint from the control law to
the socket. They sleep almost all the time, so they take little CPU; Linux keeps 5 % of every
second for the others anyway (sched_rt_runtime_us).

Threads created by an elevated thread start at normal priority again (SCHED_RESET_ON_FORK): the
vision thread and the executor's threads stay normal, and so does a child process.

It needs CAP_SYS_NICE (root, ``setcap cap_sys_nice+ep`` on the interpreter, or an ``rtprio``
limit in /etc/security/limits.conf) and Linux; without them everything runs at normal priority,
and the log says so once.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import threading

log = logging.getLogger(__name__)

RT_PRIORITY = 10  # SCHED_FIFO 1..99; the kernel's own threads run at 50 and above
_TASKS = "/proc/self/task"


def make_realtime(tid: int = 0) -> bool:
    """Put one thread (0: the calling one) under SCHED_FIFO at RT_PRIORITY. False where not allowed."""
    try:
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(tid, policy, os.sched_param(RT_PRIORITY))
    except ProcessLookupError:  # the thread has ended
        return False
    except (OSError, AttributeError) as err:  # AttributeError: not Linux
        _not_permitted(str(err))
        return False
    return True


@functools.cache  # once per reason
def _not_permitted(reason: str) -> None:
    log.warning(
        "real-time priority refused (%s): the control loop and MAVSDK's threads run at normal "
        "priority, and the setpoint stream may jitter on a busy machine; run as root or give the "
        "interpreter CAP_SYS_NICE",
        reason,
    )


def make_normal(tid: int = 0) -> None:
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


def is_realtime(tid: int = 0) -> bool:
    try:
        return os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def native_threads() -> set[int]:
    """This process's threads that Python did not start (a C++ library's); empty where unknown."""
    try:
        tids = {int(t) for t in os.listdir(_TASKS)}
    except OSError:
        return set()
    return tids - {t.native_id for t in threading.enumerate()}


def make_realtime_since(before: set[int], what: str) -> list[int]:
    """Elevate the native threads that were not there in ``before`` (a library's, started since:
    MAVSDK's); returns the ones elevated. The first refusal ends it (the others would be too)."""
    elevated = []
    for tid in sorted(native_threads() - before):
        if make_realtime(tid):
            elevated.append(tid)
        elif tid in native_threads():  # refused, not ended
            break
    if elevated:
        log.info("%s: %d threads at SCHED_FIFO %d", what, len(elevated), RT_PRIORITY)
    return elevated
