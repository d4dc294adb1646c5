"""A benchmark's trials as jobs: which rows, presets and seeds, and the one function that flies a job.

A job names one trial: its suite (the landing rows or the fault matrix), its scenario (a landing row,
or a fault type at a UGV speed), the landing preset and the seed. ``run_job`` is a pure function of
it (the simulator's ground truth, in lockstep), tagged with the code version that flew it.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import SweepError
from ..landing.params import PRESETS
from . import fault_rows, landing_rows
from .cache import code_version

GROUPS = ("paper", "beyond", "car", "faults")  # the landing rows by their names' prefix, then the faults
FAULT_KINDS = ("none", *fault_rows.FAULTS)  # none: the same seeds without a fault (the time lost's base)


@dataclass(frozen=True)
class Job:
    suite: str  # "landing" or "faults"
    scenario: str  # a landing row (landing_rows.ROWS), or a fault type (FAULT_KINDS)
    preset: str
    seed: int
    speed_m_s: float | None = None  # a fault row's UGV speed

    @property
    def key(self) -> str:
        speed = "" if self.speed_m_s is None else f"{float(self.speed_m_s)!r} m/s"
        return f"{self.suite}|{self.scenario}|{speed}|{self.preset}|{self.seed}"


def run_job(job: Job) -> dict:
    if job.suite == "landing":
        result = landing_rows.one_trial(job.scenario, job.preset, job.seed)
    else:
        result = fault_rows.one_trial(job.scenario, job.speed_m_s, job.seed, job.preset)
    return {**result, "code_version": code_version()}


def _names(value: str, known: tuple[str, ...], what: str) -> list[str]:
    names = [n.strip() for n in value.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise SweepError(f"{what} {value!r}: give a comma-separated list of {', '.join(known)}")
    return list(dict.fromkeys(names))


def select_jobs(
    rows: str, presets: str, seeds: int, first_seed: int, faults: str, speeds_m_s: list[float]
) -> list[Job]:
    """The jobs of ``rows`` (comma-separated GROUPS, or 'all'), each preset and seed."""
    groups = list(GROUPS) if rows.strip() == "all" else _names(rows, GROUPS, "--rows")
    preset_names = _names(presets, tuple(PRESETS), "--presets")
    kinds = _names(faults, FAULT_KINDS, "--faults")
    seed_list = range(first_seed, first_seed + seeds)
    speeds_m_s = list(dict.fromkeys(float(v) for v in speeds_m_s))  # 0.4 and 0.40: one speed
    jobs = [
        Job("landing", row, p, s)
        for row in landing_rows.ROWS
        if row.split(":")[0] in groups
        for p in preset_names
        for s in seed_list
    ]
    if "faults" in groups:
        jobs += [
            Job("faults", kind, p, s, v)
            for kind in kinds
            for v in speeds_m_s
            for p in preset_names
            for s in seed_list
        ]
    return jobs
