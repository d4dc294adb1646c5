"""Real-time scheduling of the setpoint path: who gets SCHED_FIFO, who does not, and the refusal."""

from __future__ import annotations

import asyncio
import logging
import os
import threading

import pytest

from offboard_lander import sched
from offboard_lander.clock import LoopClock, run_realtime
from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vehicle.mavsdk_vehicle import connect_vehicles


def _in_thread(fn):
    out = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


@pytest.fixture
def permitted():
    if not _in_thread(sched.make_realtime):  # a thread of its own: the probe ends with it
        pytest.skip("this process may not use SCHED_FIFO (needs root or CAP_SYS_NICE)")


def test_the_loop_runs_real_time_while_the_threads_it_starts_and_the_caller_afterwards_do_not(permitted):
    async def main() -> tuple[bool, bool]:
        worker = await asyncio.to_thread(sched.is_realtime)
        return sched.is_realtime(), worker

    def run() -> tuple[bool, bool, bool]:
        loop, worker = run_realtime(main(), realtime_priority=True)
        return loop, worker, sched.is_realtime()

    assert _in_thread(run) == (True, False, False)
    assert _in_thread(lambda: run_realtime(main())) == (False, False)  # only when asked


def test_a_refusal_is_logged_once_naming_the_fix_and_nothing_else_changes(monkeypatch, caplog):
    calls = []

    def refuse(tid, policy, param):
        calls.append(tid)
        raise PermissionError(1, "Operation not permitted")

    sched._not_permitted.cache_clear()
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(sched, "native_threads", lambda: {101, 102, 103})
    with caplog.at_level(logging.WARNING, logger="offboard_lander.sched"):
        assert sched.make_realtime_since(set(), "MAVSDK's threads") == []
        assert not sched.make_realtime()  # the loop's thread: refused too, said once
    assert calls == [101, 0]  # MAVSDK's other threads would be refused too
    assert len(caplog.records) == 1 and "CAP_SYS_NICE" in caplog.text and "MAVSDK" in caplog.text


def test_native_threads_are_the_ones_python_did_not_start():
    started, stop = threading.Event(), threading.Event()

    def wait() -> None:
        started.set()
        stop.wait()

    t = threading.Thread(target=wait)
    t.start()
    started.wait()
    try:
        assert t.native_id not in sched.native_threads()
        assert threading.get_native_id() not in sched.native_threads()
    finally:
        stop.set()
        t.join()


@pytest.mark.realtime
@pytest.mark.slots(1)  # no camera
async def test_mavsdk_threads_that_send_the_setpoints_run_real_time_unless_told_not_to(permitted):
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        for wanted in (True, False):
            before = sched.native_threads()
            async with connect_vehicles({"uav": (sim.uav_url, 1)}, LoopClock(), 30.0, wanted):
                mavsdk = sched.native_threads() - before
                assert len(mavsdk) >= 2  # at least its receiving and its sending thread
                assert {sched.is_realtime(tid) for tid in mavsdk} == {wanted}
        await sim.stop()
