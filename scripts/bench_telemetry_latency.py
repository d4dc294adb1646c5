"""Benchmark: how late the simulator's telemetry reaches a MAVSDK client's asyncio loop.

A MAVSDK 4 client on `fly`'s event loop (offboard_lander/clock.py's run_realtime, at normal
priority) asks for the attitude at 100 Hz, as `fly` does, and stamps each message with the host's
monotonic clock as its coroutine sees it; the simulator's report gives the monotonic time of its
world time 0, so each message's age is (receipt) - (world time 0 + the message's own time). The
median is what lockstep spends for it (the world file's lockstep.telemetry_latency_s). A run in
which the simulator fell behind real time (an overrun moves its clock) measures nothing: refused.

    python scripts/bench_telemetry_latency.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import statistics
import time

from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from offboard_lander.clock import run_realtime
from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vehicle.discovery import add_connections, ground_station, systems_by_id


async def receipts(url: str, seconds: float) -> list[tuple[float, float]]:
    """(receipt monotonic [s], the message's own time [s]) for every attitude message."""
    out: list[tuple[float, float]] = []
    async with ground_station() as mavsdk:
        await add_connections(mavsdk, [url])
        tel = TelemetryAsync((await systems_by_id(mavsdk, {1}, 20.0))[1])
        await asyncio.wait_for(tel.set_rate_attitude_euler(100.0), 5.0)
        end = time.monotonic() + seconds
        async for a in tel.subscribe_attitude_euler():
            now = time.monotonic()
            if a.timestamp_us:
                out.append((now, a.timestamp_us / 1e6))
            if now > end:
                break
    return out


async def measure(seconds: float) -> tuple[list[float], dict]:
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        got = await receipts(sim.uav_url, seconds)
        await sim.stop()
    rt = (sim.report or {}).get("realtime", {})
    t0 = rt.get("t0_monotonic_s")
    if t0 is None:
        raise SystemExit("the simulator's report has no t0_monotonic_s")
    return [1000 * (now - (t0 + t)) for now, t in got], rt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    ages, rt = run_realtime(measure(args.seconds))
    if rt.get("overruns"):
        raise SystemExit(f"the simulator fell behind real time ({rt['overruns']} overruns): run it again")
    ages.sort()
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"attitude messages: {len(ages)} in {args.seconds:.0f} s; simulator overruns: {rt.get('overruns')}")
    print("| telemetry age at the client's loop | p5 [ms] | median [ms] | p95 [ms] | max [ms] |")
    print("|---|---|---|---|---|")
    p5, p95 = (ages[int(q * (len(ages) - 1))] for q in (0.05, 0.95))
    print(f"| ATTITUDE, 100 Hz | {p5:.2f} | {statistics.median(ages):.2f} | {p95:.2f} | {ages[-1]:.2f} |")


if __name__ == "__main__":
    main()
