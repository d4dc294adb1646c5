"""The gain search: Optuna's TPE sampler over the horizontal PID gains (and optionally the vertical
gain and the descent rate), each candidate scored by lockstep landings over scenarios and seeds.

One trial is one pure function of (world, mission, seed), passed in as ``trial_fn`` (the CLI gives
the simulator's lockstep runner) and run on an engine (a local pool or Ray: bench/engines.py).
Candidates are asked one at a time and their trials run in parallel, so a fixed seed gives the same
search; the study lives in Optuna's storage, so it resumes and can be shared.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import socket
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import optuna
from optuna.exceptions import StorageInternalError
from optuna.trial import TrialState
from sqlalchemy.exc import IntegrityError, OperationalError, ProgrammingError, SQLAlchemyError

from ..bench.cache import check_code_version, code_version, json_safe
from ..errors import SweepError
from ..mission.schema import Mission
from .metrics import BAND_M

log = logging.getLogger(__name__)

PAPER_PID = {"kp_per_s": 0.45, "ki_per_s2": 0.05, "kd_s": 0.5}
PID_SPACE = {"kp_per_s": (0.2, 5.0), "ki_per_s2": (0.0, 2.0), "kd_s": (0.0, 1.5)}
VERTICAL_SPACE = {"vertical_gain_per_s": (0.3, 3.0), "follow_descent_rate_m_s": (0.1, 1.5)}
FAILURE_PENALTY = 10.0
OPEN_ATTEMPTS = 5
RETRY_S = 1.0
SQLITE_LOCK_WAIT_S = 60.0
PROBLEM_WAIT_S = 10.0  # for the process that created a study to record its problem
ALIVE = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)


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
        self.study = open_study(storage, study_name, seed, self._problem(), self.start)

    def _problem(self) -> dict:
        """What the scores depend on, as JSON: a study resumes only on the same. The mission without
        what does not fly in lockstep (its name, the connections, the camera's URL), its calibration
        file by its content; the scenarios in any order; the code's version."""
        mission = self.mission.model_dump(mode="json", exclude={"name": True, "ugv": {"connection"},
                                          "uav": {"connection": True, "camera": {"url"}}})  # fmt: skip
        calibration = self.mission.uav.camera.calibration
        if calibration is not None:
            mission["uav"]["camera"]["calibration"] = _file_digest(calibration)
        worlds = sorted(json.dumps(w, sort_keys=True, default=str) for w in self.worlds)
        problem = {"mission": mission, "worlds": worlds, "seeds": sorted(self.seeds), "space": self.space,
                   "code": code_version()}  # fmt: skip
        return json.loads(json.dumps(problem, sort_keys=True, default=str))

    def evaluate(self, params: dict[str, float], seeds: list[int] | None = None) -> tuple[float, list[dict]]:
        """The mean trial score of ``params`` over every world and seed (in parallel)."""
        m = with_params(self.mission, params)
        jobs = [(w, m, s) for w in self.worlds for s in (seeds or self.seeds)]
        trials = self.engine.map(self.trial_fn, jobs)
        for t in trials:
            check_code_version(t)  # a worker elsewhere, with other code: its scores would not compare
        return statistics.fmean(trial_score(t) for t in trials), trials

    def run(self, budget: int, progress: Callable[[Candidate, Candidate], None] | None = None) -> TuneResult:
        """Score candidates until the study holds ``budget`` (with another process at work, up to
        one more each). A Ctrl-C fails the candidate in hand and keeps the rest; any other error
        fails it too, and goes on up."""
        interrupted, trial = False, None
        history = self.scored()
        try:
            while len(history) < budget:
                trial = None
                trial = self.study.ask()
                trial.set_user_attr("owner", OWNER)
                trial.set_user_attr("by", f"{OWNER['host']} pid {OWNER['pid']}")
                for name, (lo, hi) in self.space.items():
                    trial.suggest_float(name, lo, hi)
                score, trials = self.evaluate({k: float(v) for k, v in trial.params.items()})
                trial.set_user_attr("trials", [json_safe(t) for t in trials])
                self.study.tell(trial, score)
                history = self.scored()  # every process's, this one's new candidate among them
                if progress is not None:
                    progress(next(c for c in history if c.number == trial.number), min(history, key=_score))
        except KeyboardInterrupt:
            interrupted = True
            log.warning("interrupted: keeping the candidates scored")
        finally:  # the candidate in hand, on any way out (a no-op once it is told)
            if trial is not None:
                self.study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
        history = self.scored()
        if not history:
            raise KeyboardInterrupt  # interrupted before any candidate was scored: nothing to write
        start = next((c for c in history if c.start), None) or Candidate(-1, dict(self.start), math.nan)
        return TuneResult(start, min(history, key=_score), history, interrupted)

    def scored(self) -> list[Candidate]:
        """The study's scored candidates (every process's), by number."""
        done = self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        return sorted((_candidate(t) for t in done), key=_number)


def _candidate(t: optuna.trial.FrozenTrial) -> Candidate:
    a = t.user_attrs
    return Candidate(t.number, dict(t.params), float(t.value), a.get("trials", []), bool(a.get("start")))


def _number(c: Candidate) -> int:
    return c.number


def _score(c: Candidate) -> float:
    return c.score


def _file_digest(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return str(path)


def open_study(
    storage: str | None, name: str, seed: int, problem: dict, start: dict[str, float]
) -> optuna.Study:
    """The study ``name`` in ``storage``, created or resumed (SweepError: a storage that does not
    open, or a study begun on another problem), the start candidate queued until it is scored.

    The process that creates the study records its problem; one that finds it made waits for that
    record, then compares. The sampler's seed moves on with the study's length: a resumed study
    does not ask its first candidates again."""
    for attempt in range(OPEN_ATTEMPTS):
        try:
            study, created = _open(storage, name, seed)
            break
        except (OperationalError, IntegrityError, ProgrammingError, StorageInternalError) as err:
            # two processes creating the tables at once (SQLite: locked; PostgreSQL: a duplicate type)
            if attempt == OPEN_ATTEMPTS - 1:
                raise SweepError(f"--storage {storage}: {err}") from None
            log.warning("--storage %s: %s; again in %.0f s", storage, getattr(err, "orig", err), RETRY_S)
            time.sleep(RETRY_S)
        except (ImportError, ValueError, RuntimeError, SQLAlchemyError, optuna.exceptions.OptunaError) as err:
            raise SweepError(f"--storage {storage}: {err}") from None
    if created:
        study.set_user_attr("problem", problem)
    deadline = time.monotonic() + PROBLEM_WAIT_S
    while (old := study.user_attrs.get("problem")) is None and not created and time.monotonic() < deadline:
        time.sleep(0.2)  # made a moment ago by another process, its problem not yet written
    if old != problem:
        what = "it records none"
        if isinstance(old, dict):
            what = ", ".join(k for k in problem if old.get(k) != problem[k]) + " differ"
        raise SweepError(f"study {name!r} in {storage} tunes another problem ({what}): "
                         "give another --study or --storage")  # fmt: skip
    _fail_orphans(study)
    starts = [t for t in study.get_trials(deepcopy=False) if t.user_attrs.get("start")]
    if created or (starts and not any(t.state in ALIVE for t in starts)):  # new, or its start cut short
        study.enqueue_trial(dict(start), user_attrs={"start": True})
    return study


def _open(storage: str | None, name: str, seed: int) -> tuple[optuna.Study, bool]:
    """The study, and whether this call created it."""
    rdb = None
    if storage:  # SQLite shared by processes: wait for its lock rather than fail (sqlite3's timeout)
        engine_kwargs = (
            {"connect_args": {"timeout": SQLITE_LOCK_WAIT_S}} if storage.startswith("sqlite") else None
        )
        rdb = optuna.storages.RDBStorage(storage, engine_kwargs=engine_kwargs)
    exists = rdb is not None and name in optuna.get_all_study_names(rdb)
    asked = len(rdb.get_all_trials(rdb.get_study_id_from_name(name), deepcopy=False)) if exists else 0
    sampler_seed = int(np.random.SeedSequence([seed, asked]).generate_state(1)[0])
    sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=5, constant_liar=True)
    try:
        return optuna.create_study(storage=rdb, study_name=name, direction="minimize", sampler=sampler), True
    except optuna.exceptions.DuplicatedStudyError:  # made by another process (or an earlier run)
        return optuna.load_study(study_name=name, storage=rdb, sampler=sampler), False


def _process_start(pid: int) -> str | None:
    """When process ``pid`` started (Linux: /proc/PID/stat's 22nd field, in clock ticks since boot);
    None when there is no such process, or no /proc to ask."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rpartition(")")[2].split()[19]


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


# this process, as a candidate's owner: a machine (its host name and its boot) and a process on it
# (its pid and when it started: a pid reused since is another process)
OWNER = {"host": socket.gethostname(), "boot": _boot_id(), "pid": os.getpid(),
         "started": _process_start(os.getpid())}  # fmt: skip


def _fail_orphans(study: optuna.Study) -> None:
    """Fail the candidates that a process of this machine (since its boot) left in flight when it
    was killed: they would stay "running" for ever (Optuna's ask-and-tell keeps no heartbeat)."""
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = t.user_attrs.get("owner")
        if not isinstance(owner, dict) or (owner.get("host"), owner.get("boot")) != (
            OWNER["host"],
            OWNER["boot"],
        ):
            continue  # another machine's (or one unknown): only a process there can tell
        pid = owner.get("pid")
        if (
            not OWNER["boot"]
            or not isinstance(pid, int)
            or (pid != OWNER["pid"] and _process_start(pid) == owner.get("started"))
        ):
            continue  # still running (this process has asked nothing yet: one of its pid is a predecessor's)
        log.warning("candidate #%d: its process (pid %s) is gone: failed", t.number, pid)
        with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError, ValueError):  # told meanwhile
            study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
