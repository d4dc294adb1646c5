"""The real-time clock keeps deadlines precisely and still lets the loop run while it waits."""

from __future__ import annotations

import asyncio

from offboard_lander.clock import PRECISE_LAST_S, RealTimeClock


async def test_sleep_until_never_returns_before_the_deadline_and_lets_others_run():
    clock = RealTimeClock()
    ticks = 0

    async def other() -> None:
        nonlocal ticks
        while True:
            ticks += 1
            await asyncio.sleep(0.001)

    task = asyncio.create_task(other())
    try:
        for k in range(20):
            deadline = clock.now() + 0.01 + 0.001 * (k % 3)
            await clock.sleep_until(deadline)
            assert clock.now() >= deadline
    finally:
        task.cancel()
    assert ticks >= 20  # the loop ran the other task during the waits


async def test_a_deadline_in_the_past_or_near_still_yields():
    clock = RealTimeClock()
    ran = asyncio.Event()
    asyncio.get_running_loop().call_soon(ran.set)
    await clock.sleep_until(clock.now() - 1.0)
    assert ran.is_set()
    deadline = clock.now() + PRECISE_LAST_S / 2
    await clock.sleep_until(deadline)
    assert clock.now() >= deadline
