"""Benchmark: how much faster than real time a whole lockstep trial runs, on one core.

Flies missions/land.yaml against the 0.4 m/s world (take off, go to (-10, 20) m, land on the UGV)
in lockstep for --seeds seeds, one after another in this process (OpenCV on one thread), and
prints each trial's simulated time, wall time and speed, then the median. It also times a fixed
pure-Python workload, so that figures taken on a VM whose speed drifts can be compared.
``--idealised``: the same world with its idealisations back (sim_autopilot/world_file.py's
IDEALISED: a pinhole perfectly aligned and calibrated, true capture times, a flat ground).

    python scripts/bench_lockstep.py [--seeds 5] [--first-seed 101] [--idealised]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import cv2
import yaml

from offboard_lander.mission.schema import load_mission
from offboard_lander.trial import run_trial
from sim_autopilot.world_file import IDEALISED, merged, parse_world

ROOT = Path(__file__).resolve().parents[1]


def python_reference_ms() -> float:
    """The best of three runs of a fixed interpreter-bound loop (ms): the machine's speed now."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        total = 0.0
        for i in range(1_000_000):
            total += i * 0.5
        best = min(best, time.perf_counter() - t0)
    return best * 1000


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=101)
    p.add_argument("--idealised", action="store_true", help="the world with its idealisations back")
    args = p.parse_args()
    cv2.setNumThreads(1)
    mission = load_mission(ROOT / "missions" / "land.yaml")
    path = ROOT / "sim_autopilot" / "worlds" / "ugv_0_4.yaml"
    data = yaml.safe_load(path.read_text())
    world = parse_world(merged(data, IDEALISED) if args.idealised else data, str(path))
    ref_before = python_reference_ms()
    speeds = []
    print("| seed | simulated [s] | wall [s] | speed [x real time] | landed on deck |")
    print("|---|---|---|---|---|")
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        report = run_trial(world.model_copy(update={"seed": seed}), mission)
        wall, speed = report["lockstep"]["wall_s"], report["lockstep"]["speed_x"]
        speeds.append(speed)
        landed = report["metrics"]["success"]
        print(f"| {seed} | {report['sim_time_s']:.1f} | {wall:.2f} | {speed:.1f} | {landed} |")
    ref_after = python_reference_ms()
    print(f"\nmedian {statistics.median(speeds):.1f}x real time over {len(speeds)} trials")
    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; "
        f"reference loop {ref_before:.0f} ms before, {ref_after:.0f} ms after"
    )


if __name__ == "__main__":
    main()
