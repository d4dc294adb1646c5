"""The sweep engines' throughput: trials per minute on a local pool and on Ray, on one and two cores.

    python scripts/bench_engines.py [--trials 24] [--workers 1,2] [--engines local,ray]

The trials are an even sample of what `offboard-lander bench` runs by default (the paper's and the
beyond rows, the fault matrix, both presets, 20 seeds), the same sample on every engine; each is
flown in lockstep with no cache. Ray is a Ray instance started on this machine for the run, with as
many CPUs as workers; each engine's workers start (one small task each) before the clock does.
Prints the trials per minute, the core-seconds per trial, whether every engine gave the same
results, and what a 10,000-trial campaign costs on paper (core-hours).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

from offboard_lander.bench.cache import code_version, json_safe
from offboard_lander.bench.engines import open_engine
from offboard_lander.bench.jobs import FAULT_KINDS, Job, run_job, select_jobs

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = 10_000


DEFAULT_BENCH = select_jobs(
    "paper,beyond,faults", "default,paper", 20, 101, ",".join(FAULT_KINDS), [0.0, 0.4, 1.0]
)


def sample(n: int) -> list[Job]:
    step = len(DEFAULT_BENCH) / n
    return [DEFAULT_BENCH[int(i * step)] for i in range(n)]


def warm() -> str:
    """A worker's imports done (the pool's spawned workers and Ray's start cold)."""
    import offboard_lander.trial  # noqa: F401, PLC0415

    return code_version()


def timed(engine_name: str, workers: int, jobs: list[Job]) -> tuple[float, list[dict]]:
    with open_engine(engine_name, None, workers) as engine:
        engine.map(warm, [()] * workers)
        t0 = time.perf_counter()
        results = engine.map(run_job, [(j,) for j in jobs])
        return time.perf_counter() - t0, results


def _comparable(results: list[dict]) -> str:
    """The results but their wall-time speed-up, as JSON (NaN as null: NaN never equals itself)."""
    return json.dumps(
        json_safe([{k: v for k, v in r.items() if k != "speed_x"} for r in results]), sort_keys=True
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=24)
    p.add_argument("--workers", default="1,2")
    p.add_argument("--engines", default="local,ray")
    args = p.parse_args()
    if not 0 < args.trials <= len(DEFAULT_BENCH):
        p.error(f"--trials: 1 to {len(DEFAULT_BENCH)}")
    jobs = sample(args.trials)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT,
                            check=False).stdout.strip()  # fmt: skip
    print(f"commit {commit}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{len(jobs)} trials sampled from the default bench's {len(DEFAULT_BENCH)}")  # fmt: skip
    print("| engine | workers | wall [s] | trials / min | core-s / trial | 10,000 trials [core-h] |")
    print("|---|---|---|---|---|---|")
    reference = None
    same = True
    for engine_name in args.engines.split(","):
        for workers in (int(w) for w in args.workers.split(",")):
            wall, results = timed(engine_name, workers, jobs)
            core_s = wall * workers / len(jobs)
            print(f"| {engine_name} | {workers} | {wall:.1f} | {60 * len(jobs) / wall:.1f} | {core_s:.2f} | "
                  f"{CAMPAIGN * core_s / 3600:.1f} |", flush=True)  # fmt: skip
            reference = reference or _comparable(results)
            same = same and _comparable(results) == reference
    print(f"\nevery engine gave the same results: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
