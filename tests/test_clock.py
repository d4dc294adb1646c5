"""The real-time loop: deadlines are never kept early, and waiting never blocks the loop; and the
vehicle's clock mapped onto the local one."""

from __future__ import annotations

import asyncio
import selectors
import sys

import numpy as np
import pytest

from offboard_lander.clock import GIL_SWITCH_INTERVAL_S, LoopClock, realtime_loop, run_realtime
from offboard_lander.vehicle.clock_map import VehicleClockMap


def test_run_realtime_waits_in_select_not_epoll():
    """select(2) takes a timeout in microseconds; epoll rounds it up to whole milliseconds."""
    loop = realtime_loop()
    try:
        assert isinstance(loop._selector, selectors.SelectSelector)
    finally:
        loop.close()


def test_deadlines_are_never_early_and_other_tasks_run_meanwhile():
    async def main() -> tuple[list[float], int]:
        clock, ticks, early = LoopClock(), 0, []

        async def other() -> None:
            nonlocal ticks
            while True:
                ticks += 1
                await asyncio.sleep(0.001)

        task = asyncio.create_task(other())
        try:
            for k in range(20):
                deadline = clock.now() + 0.004 + 0.0003 * k  # sub-millisecond steps
                await clock.sleep_until(deadline)
                early.append(deadline - clock.now())
        finally:
            task.cancel()
        return early, ticks

    early, ticks = run_realtime(main())
    assert max(early) <= 1e-6  # never early (beyond asyncio's own float rounding and 1 ns resolution)
    assert ticks >= 20  # the other task ran during every wait


def test_a_deadline_in_the_past_still_yields_to_the_loop():
    async def main() -> bool:
        clock, ran = LoopClock(), asyncio.Event()
        asyncio.get_running_loop().call_soon(ran.set)
        await clock.sleep_until(clock.now() - 1.0)
        return ran.is_set()

    assert run_realtime(main())


def test_threads_hand_the_gil_back_within_a_millisecond_while_it_runs():
    async def main() -> float:
        return sys.getswitchinterval()

    before = sys.getswitchinterval()
    assert run_realtime(main()) == GIL_SWITCH_INTERVAL_S <= 0.001
    assert sys.getswitchinterval() == before  # restored afterwards


def test_the_vehicle_clock_is_mapped_through_delays_and_a_drifting_rate():
    """Attitude stamps arriving 0-30 ms late (least: the offset) on a clock 2 % slow, as PX4 SITL's
    is: within 3 ms at the newest sample, where the least offset of the window is 40 ms behind."""
    rng = np.random.default_rng(2)
    for rate in (1.0, 0.978):
        m = VehicleClockMap(window_s=2.0)
        worst = 0.0
        for k in range(3000):  # 30 s at 100 Hz
            vehicle = k * 0.01
            m.add(1000.0 + vehicle / rate + rng.exponential(0.006), vehicle)
            if k > 200 and k % 10 == 0:  # all along, a frame 0.1 s old
                worst = max(worst, abs(m.to_local(vehicle - 0.1) - (1000.0 + (vehicle - 0.1) / rate)))
        assert worst < 0.003, (rate, worst)
    one = VehicleClockMap()
    one.add(5.0, 2.0)
    assert one.known and one.to_local(2.5) == pytest.approx(5.5)
