"""The gain search: Optuna's TPE sampler over the horizontal PID gains (and optionally the vertical
gain and the descent rate), each candidate scored by lockstep landings over scenarios and seeds.

One trial is one pure function of (world, mission, seed), passed in as ``trial_fn`` (the CLI gives
the simulator's lockstep runner): the sweep can move to a cluster engine unchanged. Candidates are
asked one at a time and their trials run in parallel, so a fixed seed gives the same search.
"""

from __future__ import annotations

import logging
import math
import statistics
from collections.abc import Callable
from concurrent.futures import BrokenExecutor, Executor
from dataclasses import dataclass, field

import optuna

from ..mission.schema import Mission
from .metrics import BAND_M

log = logging.getLogger(__name__)

PAPER_PID = {"kp_per_s": 0.45, "ki_per_s2": 0.05, "kd_s": 0.5}
PID_SPACE = {"kp_per_s": (0.2, 5.0), "ki_per_s2": (0.0, 2.0), "kd_s": (0.0, 1.5)}
VERTICAL_SPACE = {"vertical_gain_per_s": (0.3, 3.0), "follow_descent_rate_m_s": (0.1, 1.5)}
FAILURE_PENALTY = 10.0


def trial_score(m: dict) -> float:
    """Lower is better: a failed landing costs FAILURE_PENALTY; then the touchdown error (in units
    of the 0.1 m band), settling time (per 10 s), overshoot (per 0.5 m), time to land (per 30 s)."""
    if not m.get("success"):
        return FAILURE_PENALTY

    def capped(key: str, cap: float) -> float:
        v = m.get(key, math.nan)
        return cap if v is None or not math.isfinite(v) else min(v, cap)

    return (
        capped("touchdown_error_m", 1.0) / BAND_M
        + capped("settling_time_s", 60.0) / 10.0
        + capped("overshoot_m", 5.0) / 0.5
        + capped("land_to_touchdown_s", 120.0) / 30.0
    )


@dataclass
class Candidate:
    number: int
    params: dict[str, float]
    score: float
    trials: list[dict] = field(default_factory=list)


@dataclass
class TuneResult:
    start: Candidate
    best: Candidate
    history: list[Candidate]
    interrupted: bool = False


def landing_overrides(mission: Mission, params: dict[str, float]) -> dict:
    """The mission's landing overrides with a candidate's values folded in."""
    over = dict(mission.landing.overrides)
    pid = {k: params[k] for k in PID_SPACE if k in params}
    if pid:
        over["pid"] = {**over.get("pid", {}), **pid}
    over.update({k: params[k] for k in VERTICAL_SPACE if k in params})
    return over


def with_params(mission: Mission, params: dict[str, float]) -> Mission:
    landing = mission.landing.model_copy(update={"overrides": landing_overrides(mission, params)})
    return mission.model_copy(update={"landing": landing})


class Tuner:
    def __init__(
        self,
        mission: Mission,
        worlds: list[dict],
        seeds: list[int],
        trial_fn: Callable[[dict, Mission, int], dict],
        pool: Executor,
        seed: int = 0,
        tune_vertical: bool = False,
        start: dict[str, float] | None = None,
    ):
        self.mission, self.worlds, self.seeds = mission, worlds, seeds
        self.trial_fn, self.pool = trial_fn, pool
        self.space = {**PID_SPACE, **(VERTICAL_SPACE if tune_vertical else {})}
        current = mission.landing.params()
        self.start = start or {
            **PAPER_PID,
            **({k: float(getattr(current, k)) for k in VERTICAL_SPACE} if tune_vertical else {}),
        }
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=5)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.study = optuna.create_study(direction="minimize", sampler=sampler)
        self.study.enqueue_trial(dict(self.start))

    def evaluate(self, params: dict[str, float], seeds: list[int] | None = None) -> tuple[float, list[dict]]:
        """The mean trial score of ``params`` over every world and seed (in parallel)."""
        m = with_params(self.mission, params)
        futures = [
            self.pool.submit(self.trial_fn, w, m, s) for w in self.worlds for s in (seeds or self.seeds)
        ]
        trials = [f.result() for f in futures]
        return statistics.fmean(trial_score(t) for t in trials), trials

    def _ask(self) -> optuna.Trial:
        trial = self.study.ask()
        for name, (lo, hi) in self.space.items():
            trial.suggest_float(name, lo, hi)
        return trial

    def run(self, budget: int, progress: Callable[[Candidate, Candidate], None] | None = None) -> TuneResult:
        history: list[Candidate] = []
        best: Candidate | None = None
        interrupted = False
        try:
            for _ in range(budget):
                trial = self._ask()
                params = {k: float(v) for k, v in trial.params.items()}
                score, trials = self.evaluate(params)
                self.study.tell(trial, score)
                cand = Candidate(trial.number, params, score, trials)
                history.append(cand)
                if best is None or score < best.score:
                    best = cand
                if progress is not None:
                    progress(cand, best)
        except (KeyboardInterrupt, BrokenExecutor):  # Ctrl-C reaches the workers as well
            interrupted = True
            log.warning("interrupted: keeping the best of %d candidates", len(history))
        if not history:
            raise KeyboardInterrupt
        return TuneResult(history[0], best, history, interrupted)
