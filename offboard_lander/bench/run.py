"""`offboard-lander bench`: the jobs not in the cache run on the engine, with a progress bar; every
finished one is cached as it arrives; then the tables (JSON and markdown) of all of them."""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ..errors import SweepError
from . import fault_rows, landing_rows
from .cache import TrialCache, check_code_version, code_version, json_safe
from .engines import Engine
from .jobs import Job, run_job
from .stats import finite_median

log = logging.getLogger(__name__)

GOALS = "no unsafe, no hung; 90 % on the deck for a fault that clears within 2 s"


@dataclass
class BenchRun:
    results: list[dict]  # the finished jobs' results, in the jobs' order (cached ones included)
    cached: int  # how many came from the cache
    wall_s: float
    interrupted: bool


def run_jobs(jobs: list[Job], engine: Engine, cache: TrialCache, show_progress: bool = True) -> BenchRun:
    """Every job's result, from the cache or flown on ``engine`` (and cached). A Ctrl-C keeps what
    finished: the same command resumes from there."""
    done: dict[int, dict] = {i: r for i, j in enumerate(jobs) if (r := cache.get(_key(j))) is not None}
    todo = [i for i in range(len(jobs)) if i not in done]
    cached, interrupted = len(done), False
    t0 = time.perf_counter()
    with tqdm(total=len(jobs), initial=cached, desc="trials", disable=not show_progress) as bar:
        try:
            for n, result in engine.imap_unordered(run_job, [(jobs[i],) for i in todo]):
                check_code_version(result)
                i = todo[n]
                done[i] = result
                cache.put(_key(jobs[i]), result)
                bar.update(1)
        except KeyboardInterrupt:
            interrupted = True
    results = [done[i] for i in sorted(done)]
    return BenchRun(results, cached, time.perf_counter() - t0, interrupted)


def _key(job: Job) -> str:
    return f"{code_version()}|{job.key}"


def summaries(results: list[dict]) -> dict:
    """The landing rows' table (a line per row and preset) and the fault matrix's per preset."""
    landing = [r for r in results if "row" in r]
    faults = [r for r in results if "fault" in r]
    by_preset = {p: fault_rows.summarise([r for r in faults if r["preset"] == p])
                 for p in dict.fromkeys(r["preset"] for r in faults)}  # fmt: skip
    return {"landing": landing_rows.summarise(landing) if landing else [], "faults": by_preset}


def markdown(tables: dict) -> str:
    parts = []
    if tables["landing"]:
        parts += ["## Landing", "", landing_rows.markdown(tables["landing"])]
    for preset, rows in tables["faults"].items():
        missed = fault_rows.goals_met(rows)
        goals = "all met" if not missed else "missed: " + "; ".join(missed)
        by_fault = fault_rows.markdown_by_fault(rows)
        parts += ["", f"## Faults, preset {preset}", "", fault_rows.markdown(rows), "",
                  "By fault, the UGV's speeds together:", "", by_fault, "",
                  f"Goals ({GOALS}): {goals}"]  # fmt: skip
    return "\n".join(parts).strip() + "\n"


def write_outputs(run: BenchRun, engine: Engine, jobs: int, out_path: Path) -> tuple[dict, str]:
    """OUT.json (the machine, the engine, every result and the tables) and OUT.md (the tables)."""
    tables = summaries(run.results)
    record = {
        "code_version": code_version(),
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
        "engine": {"name": engine.name, "workers": engine.workers},
        "jobs": jobs,
        "finished": len(run.results),
        "cached": run.cached,
        "wall_s": round(run.wall_s, 1),
        "median_lockstep_speed_x": finite_median(r.get("speed_x") for r in run.results),  # NaN: null
        "summary": tables["landing"],  # `offboard-lander plot --bench` draws it
        "faults": tables["faults"],
        "results": run.results,
    }
    table = markdown(tables)
    try:
        out_path.write_text(json.dumps(json_safe(record), indent=1) + "\n")
        out_path.with_suffix(".md").write_text(table)
    except OSError as err:
        raise SweepError(f"--out {out_path}: {err}") from None
    return record, table


def run_bench(
    jobs: list[Job], engine: Engine, cache: TrialCache, out_path: Path, echo: Callable[[str], None]
) -> BenchRun:
    echo(f"{len(jobs)} trials on {engine.name} ({engine.workers} at once); cache {cache.path}")
    run = run_jobs(jobs, engine, cache)
    if run.interrupted:
        return run
    record, table = write_outputs(run, engine, len(jobs), out_path)
    flown = len(jobs) - run.cached
    echo(f"\n{flown} trials flown in {run.wall_s:.0f} s, {run.cached} from the cache; code {code_version()}, "
         f"{record['machine']['cpu']}, {record['machine']['cores']} cores")  # fmt: skip
    echo(table)
    echo(f"wrote {out_path} and {out_path.with_suffix('.md')}")
    return run
