"""The gain search: Optuna's TPE sampler over the horizontal PID gains (and optionally the vertical
gain and the descent rate), each candidate scored by lockstep landings over scenarios and seeds.

One trial is one pure function of (world, mission, seed), passed in as ``trial_fn`` (the CLI gives
the simulator's lockstep runner) and run on an engine (a local pool or Ray: bench/engines.py).
Candidates are asked one at a time and their trials run in parallel, so a fixed seed gives the same
search; the study lives in Optuna's storage, so it resumes and can be shared.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import statistics
import time
from collections.abc import Callable
from concurrent.futures import BrokenExecutor
from dataclasses import dataclass, field

import optuna
from optuna.trial import TrialState
from sqlalchemy.exc import OperationalError, SQLAlchemyError

from ..errors import SweepError
from ..mission.schema import Mission
from .metrics import BAND_M

log = logging.getLogger(__name__)

PAPER_PID = {"kp_per_s": 0.45, "ki_per_s2": 0.05, "kd_s": 0.5}
PID_SPACE = {"kp_per_s": (0.2, 5.0), "ki_per_s2": (0.0, 2.0), "kd_s": (0.0, 1.5)}
VERTICAL_SPACE = {"vertical_gain_per_s": (0.3, 3.0), "follow_descent_rate_m_s": (0.1, 1.5)}
FAILURE_PENALTY = 10.0
OPEN_ATTEMPTS = 5
SQLITE_WAIT = {"connect_args": {"timeout": 60}}
SCORER = f"{socket.gethostname()} pid {os.getpid()}"  # who scored a candidate, in a shared study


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
    start: bool = False  # the search's first candidate (the paper's gains)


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
    """The search over ``trial_fn`` landings on ``engine`` (bench/engines.py), its study in Optuna's
    ``storage`` (an RDB URL; None: in memory) under ``study_name``.

    A study resumes: the candidates already scored count toward ``budget``, and several processes
    (on several machines, through one PostgreSQL or MySQL URL) can share it. It is refused when it
    was begun on another problem (mission, scenarios, seeds or space): its scores would not compare.
    """

    def __init__(
        self,
        mission: Mission,
        worlds: list[dict],
        seeds: list[int],
        trial_fn: Callable[[dict, Mission, int], dict],
        engine,
        seed: int = 0,
        tune_vertical: bool = False,
        start: dict[str, float] | None = None,
        storage: str | None = None,
        study_name: str = "tune",
    ):
        self.mission, self.worlds, self.seeds = mission, worlds, seeds
        self.trial_fn, self.engine = trial_fn, engine
        self.space = {**PID_SPACE, **(VERTICAL_SPACE if tune_vertical else {})}
        current = mission.landing.params()
        self.start = start or {
            **PAPER_PID,
            **({k: float(getattr(current, k)) for k in VERTICAL_SPACE} if tune_vertical else {}),
        }
        self.study = open_study(storage, study_name, seed, self._problem())
        if not self.study.trials:
            self.study.enqueue_trial(dict(self.start), user_attrs={"start": True})

    def _problem(self) -> dict:
        """What the scores depend on, as JSON: a study resumes only on the same."""
        problem = {"mission": self.mission.model_dump(mode="json"), "worlds": self.worlds,
                   "seeds": self.seeds, "space": self.space}  # fmt: skip
        return json.loads(json.dumps(problem, sort_keys=True, default=str))

    def evaluate(self, params: dict[str, float], seeds: list[int] | None = None) -> tuple[float, list[dict]]:
        """The mean trial score of ``params`` over every world and seed (in parallel)."""
        m = with_params(self.mission, params)
        jobs = [(w, m, s) for w in self.worlds for s in (seeds or self.seeds)]
        trials = self.engine.map(self.trial_fn, jobs)
        return statistics.fmean(trial_score(t) for t in trials), trials

    def _ask(self) -> optuna.Trial:
        trial = self.study.ask()
        for name, (lo, hi) in self.space.items():
            trial.suggest_float(name, lo, hi)
        return trial

    def scored(self) -> list[Candidate]:
        """The study's scored candidates (every process's), by number."""
        done = sorted(self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=_number)
        attrs = [t.user_attrs for t in done]
        return [Candidate(t.number, dict(t.params), float(t.value), a.get("trials", []), bool(a.get("start")))
                for t, a in zip(done, attrs, strict=True)]  # fmt: skip

    def run(self, budget: int, progress: Callable[[Candidate, Candidate], None] | None = None) -> TuneResult:
        """Score candidates until the study holds ``budget`` (with another process at work, up to
        one more each); a Ctrl-C fails the candidate in hand and keeps the rest."""
        interrupted = False
        while len(self.scored()) < budget:
            trial = self._ask()
            params = {k: float(v) for k, v in trial.params.items()}
            try:
                score, trials = self.evaluate(params)
            except (KeyboardInterrupt, BrokenExecutor):  # a Ctrl-C, or a pool whose worker died
                self.study.tell(trial, state=TrialState.FAIL)
                interrupted = True
                log.warning("interrupted: keeping the %d candidates scored", len(self.scored()))
                break
            trial.set_user_attr("trials", [{k: _finite(v) for k, v in t.items()} for t in trials])
            trial.set_user_attr("by", SCORER)
            self.study.tell(trial, score)
            if progress is not None:
                history = self.scored()
                progress(next(c for c in history if c.number == trial.number), min(history, key=_score))
        history = self.scored()
        if not history:
            raise KeyboardInterrupt
        start = next((c for c in history if c.start), None) or Candidate(-1, dict(self.start), math.nan)
        return TuneResult(start, min(history, key=_score), history, interrupted)


def _number(t: optuna.trial.FrozenTrial) -> int:
    return t.number


def _score(c: Candidate) -> float:
    return c.score


def _finite(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def open_study(storage: str | None, name: str, seed: int, problem: dict) -> optuna.Study:
    """The study ``name`` in ``storage``, created or resumed (SweepError: a storage that does not
    open, or a study begun on another problem). The sampler's seed moves on with the study's length:
    a resumed study does not ask its first candidates again."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for attempt in range(OPEN_ATTEMPTS):
        try:
            study = _open(storage, name, seed)
            break
        except OperationalError as err:  # two processes creating the tables at once; SQLite busy
            if attempt == OPEN_ATTEMPTS - 1:
                raise SweepError(f"--storage {storage}: {err}") from None
            log.warning("--storage %s: %s; again in 1 s", storage, err.orig)
            time.sleep(1.0)
        except (ImportError, ValueError, SQLAlchemyError, optuna.exceptions.OptunaError) as err:
            raise SweepError(f"--storage {storage}: {err}") from None
    old = study.user_attrs.get("problem")
    if old is None:
        study.set_user_attr("problem", problem)
    elif old != problem:
        differs = ", ".join(k for k in problem if old.get(k) != problem[k])
        raise SweepError(f"study {name!r} in {storage} tunes another problem ({differs} differ): "
                         "give another --study or --storage")  # fmt: skip
    return study


def _open(storage: str | None, name: str, seed: int) -> optuna.Study:
    rdb = None
    if storage:  # SQLite shared by processes: wait for its lock rather than fail (sqlite3's timeout)
        sqlite = storage.startswith("sqlite")
        rdb = optuna.storages.RDBStorage(storage, engine_kwargs=SQLITE_WAIT if sqlite else None)
    names = {s.study_name for s in optuna.get_all_study_summaries(rdb)} if rdb else set()
    asked = len(optuna.load_study(study_name=name, storage=rdb).trials) if name in names else 0
    sampler = optuna.samplers.TPESampler(seed=seed + asked, n_startup_trials=5)
    return optuna.create_study(
        storage=rdb, study_name=name, direction="minimize", sampler=sampler, load_if_exists=True
    )
