"""Benchmark: the 100 Hz landing loop of `fly` while vision runs in the same process, over MAVLink.

Flies missions/land.yaml against `offboard-lander sim` in real time (the app's own MAVSDK link,
camera stream and detector), --runs times. The simulator records when each setpoint arrives
(host clock); the flight log gives the land_on_ugv window and, for every tick that used a new
tag observation, the frame's capture time. Prints, over the landing phase only:
- the setpoint rate and the p50/p99/max period as the app sent them, as they arrived at the
  simulator's socket (stamped by the kernel on arrival, Linux) and as the simulator's loop read them;
- capture -> setpoint latency: from the frame's exposure to the setpoint computed from it.
As `fly` does, it runs the control loop's thread and MAVSDK's under SCHED_FIFO where permitted;
--normal-priority leaves them at normal priority, for comparison.

    python scripts/bench_fly_loop.py [--runs 3] [--normal-priority]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from offboard_lander.clock import run_realtime
from offboard_lander.flightlog import read_log
from offboard_lander.fly import FlyOptions, fly_mission, with_links
from offboard_lander.landing.core import Phase
from offboard_lander.mission.schema import load_mission
from offboard_lander.sched import is_realtime
from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vehicle.mavsdk_vehicle import MavsdkVehicle
from sim_autopilot.mavlink.server import stream_stats

LAND = Path(__file__).resolve().parents[1] / "missions" / "land.yaml"


SENT: list[float] = []  # the app's own send times (host clock), every setpoint of the run


def _record_sends() -> None:
    """Wrap the MAVSDK vehicle's velocity setpoint to note when the app sends each one."""
    original = MavsdkVehicle.set_velocity_ned

    async def timed(self, vel_ned_m_s, yaw_rad):
        SENT.append(time.monotonic())
        await original(self, vel_ned_m_s, yaw_rad)

    MavsdkVehicle.set_velocity_ned = timed


async def one_run(folder: Path, k: int, realtime_priority: bool) -> dict:
    SENT.clear()
    log = folder / f"run{k}.csv"
    async with SimProcess(free_udp_port(), free_udp_port(), extra=["--record-setpoints"]) as sim:
        mission = with_links(load_mission(LAND), sim.uav_url, sim.ugv_url, sim.camera_url)
        opts = FlyOptions(log_path=log, realtime_priority=realtime_priority, set_params=True)
        result = await fly_mission(mission, opts, echo=lambda line: None)
        await sim.stop()
    cols = read_log(log)
    landing = {str(p) for p in Phase}  # the log covers the whole flight; the window is the landing's
    t = [float(x) for x, phase in zip(cols["t_s"], cols["phase"], strict=True) if phase in landing]
    link = sim.report["links"]["uav"]
    rx = [x for x in link["setpoint_rx_monotonic_s"] if t[0] <= x <= t[-1]]
    read = [x for x in link["setpoint_read_monotonic_s"] if t[0] <= x <= t[-1]]
    sent = [x for x in SENT if t[0] <= x <= t[-1]]
    latency_ms = [
        1000 * (float(ts) - float(cap))
        for ts, cap, n in zip(cols["t_s"], cols["tag_capture_s"], cols["tags"], strict=True)
        if cap and int(n) > 0
    ]
    last = sim.report["uav"]["touchdowns"][-1]
    return {
        "outcome": str(result.outcome),
        "on_deck": last["on_ugv_deck"],
        "touchdown_error_m": last["marker_distance_m"],
        "stream": stream_stats(rx),
        "read": stream_stats(read),
        "stamps": link["setpoint_arrival_stamps"],
        "sent": stream_stats(sent),
        "latency_ms": latency_ms,
        "sim_cpu_percent": sim.report["realtime"]["cpu_percent"],
        "sim_overruns": sim.report["realtime"]["overruns"],
    }


def _pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


async def main(args: argparse.Namespace) -> None:
    _record_sends()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [await one_run(Path(tmp), k, not args.normal_priority) for k in range(args.runs)]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"control loop at {'real-time (SCHED_FIFO)' if is_realtime() else 'normal'} priority")
    print("| run | landed on deck | touchdown error [m] | where | setpoint rate [Hz] "
          "| period p50 / p99 / max [ms] | capture -> setpoint p50 / p95 [ms] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for k, r in enumerate(runs):
        lat = r["latency_ms"]
        rows = (
            ("sent by the app", r["sent"]),
            (f"arrived at the simulator ({r['stamps']} stamp)", r["stream"]),
            ("read by the simulator's loop", r["read"]),
        )
        for where, s in rows:
            print(
                f"| {k + 1} | {r['on_deck']} | {r['touchdown_error_m']:.3f} | {where} | {s['rate_hz']:.1f} | "
                f"{s['period_p50_ms']:.1f} / {s['period_p99_ms']:.1f} / {s['period_max_ms']:.1f} | "
                f"{statistics.median(lat):.1f} / {_pct(lat, 0.95):.1f} |"
            )
    lat = [x for r in runs for x in r["latency_ms"]]
    print(
        f"\nall runs: capture -> setpoint median {statistics.median(lat):.1f} ms, "
        f"p95 {_pct(lat, 0.95):.1f} ms"
    )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--normal-priority", action="store_true")
    args = p.parse_args()
    run_realtime(main(args), realtime_priority=not args.normal_priority)  # the loop `fly` runs on
