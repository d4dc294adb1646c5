"""Benchmark: the offboard setpoint stream as the simulator receives it, and the simulator's CPU use.

A MAVSDK 4 client arms, takes off and streams ``set_velocity_ned`` at 100 Hz on absolute
deadlines for --seconds; the simulator records every SET_POSITION_TARGET_LOCAL_NED's arrival
time (host clock). Prints the achieved rate and the p50/p99/max period at the simulator, the
client's own send-loop figures, and the simulator's CPU use idle and while serving the client.

    python scripts/bench_setpoint_stream.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vehicle.discovery import add_connections, ground_station, systems_by_id
from sim_autopilot.mavlink.server import stream_stats


async def until(read, done, timeout_s: float) -> None:
    """Poll a MAVSDK getter until ``done(value)``; TimeoutError after ``timeout_s``."""
    async with asyncio.timeout(timeout_s):
        while not done(await read()):  # noqa: ASYNC110 (a MAVSDK getter: nothing to wait on)
            await asyncio.sleep(0.1)


async def stream(url: str, seconds: float) -> dict:
    async with ground_station() as mavsdk:
        await add_connections(mavsdk, [url])
        uav = (await systems_by_id(mavsdk, {1}, 20.0))[1]
        tel, action, offboard = TelemetryAsync(uav), ActionAsync(uav), OffboardAsync(uav)
        await until(tel.health, lambda h: h.is_armable, 30)
        await action.set_takeoff_altitude(5.0)
        await action.arm()
        await action.takeoff()
        await until(tel.position, lambda p: p.relative_altitude_m > 4.4, 40)
        sp = VelocityNedYaw(0.0, 0.0, 0.0, 0.0)
        await offboard.set_velocity_ned(sp)
        await offboard.start()
        loop = asyncio.get_running_loop()
        period = 0.01
        start = deadline = loop.time()
        sends: list[float] = []
        skipped = 0
        while deadline - start < seconds:
            await offboard.set_velocity_ned(sp)
            sends.append(loop.time())
            deadline += period
            late = loop.time() - deadline
            if late > 0:  # skip, never burst
                missed = int(late // period) + 1
                skipped += missed
                deadline += missed * period
            await asyncio.sleep(deadline - loop.time())
        await offboard.stop()
        await action.land()
        return {"sends": sends, "skipped": skipped}


async def idle_cpu(seconds: float) -> dict:
    async with SimProcess(free_udp_port(), free_udp_port(), extra=["--duration", str(seconds)]) as sim:
        await sim.proc.wait()
    return sim.report["realtime"] if sim.report else {}


async def main(seconds: float) -> None:
    idle = await idle_cpu(min(seconds, 20.0))
    async with SimProcess(free_udp_port(), free_udp_port(), extra=["--record-setpoints"]) as sim:
        client = await stream(sim.uav_url, seconds)
        await sim.stop()
    sends = client["sends"]
    # both processes stamp with the same system-wide monotonic clock: keep the arrivals of the loop
    arrivals = [
        t
        for t in sim.report["links"]["uav"]["setpoint_rx_monotonic_s"]
        if sends[0] - 0.002 <= t <= sends[-1] + 0.02
    ]
    tx, rx = stream_stats(sends), stream_stats(arrivals)
    busy = sim.report["realtime"]
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"stream: {seconds:.0f} s of set_velocity_ned at 100 Hz from MAVSDK {await _mavsdk_version()}\n")
    print("| where | messages | rate [Hz] | period p50 [ms] | p99 [ms] | max [ms] |")
    print("|---|---|---|---|---|---|")
    for where, st in (("client send loop", tx), ("arrivals at the simulator", rx)):
        print(
            f"| {where} | {st['count']} | {st['rate_hz']:.1f} | {st['period_p50_ms']:.2f} | "
            f"{st['period_p99_ms']:.2f} | {st['period_max_ms']:.2f} |"
        )
    print(f"\nclient deadlines skipped (late by a whole period): {client['skipped']}\n")
    print("| simulator (real time, 200 Hz physics, two vehicles) | CPU [% of one core] | overruns |")
    print("|---|---|---|")
    idle_s = idle.get("wall_s", 0)
    print(f"| idle, no client, {idle_s:.0f} s | {idle.get('cpu_percent')} | {idle.get('overruns')} |")
    print(
        f"| serving the MAVSDK client, {busy['wall_s']:.0f} s | {busy['cpu_percent']} | {busy['overruns']} |"
    )


async def _mavsdk_version() -> str:
    async with ground_station() as m:
        return await m.version()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    asyncio.run(main(parser.parse_args().seconds))
