"""`offboard-lander tune`: scenarios from worlds x speeds, the search on an engine (a process pool or
Ray) with a progress bar and its study in Optuna's storage, the held-out comparison, and the outputs
(a YAML landing section, a JSON record)."""

from __future__ import annotations

import datetime
import json
import logging
import math
from collections.abc import Callable
from pathlib import Path

import yaml
from tqdm import tqdm

from ..bench.cache import json_safe
from ..errors import SweepError
from ..mission.schema import Mission
from .search import Candidate, Tuner, TuneResult, landing_overrides

log = logging.getLogger(__name__)

HELD_OUT_FIRST_SEED = 1000


def scenarios(worlds: list[dict], speeds: list[float] | None) -> list[dict]:
    """Each world as it is (speeds None), or with its UGV driving north at each speed."""
    if speeds is None:
        return worlds
    out = []
    for w in worlds:
        for v in speeds:
            ugv = dict(w.get("ugv", {}))
            motion = {
                **(ugv.get("motion") or {}),
                "segments": [{"type": "constant", "speed_m_s": v, "duration_s": 3600}],
            }
            out.append({**w, "ugv": {**ugv, "motion": motion}})
    return out


def run_tuning(
    mission: Mission, worlds: list[dict], speeds: list[float] | None, seeds: int, held_out: int, budget: int,
    engine, sampler_seed: int, vertical: bool, out_path: Path, storage: str, study_name: str,
    trial_fn: Callable, echo: Callable[[str], None],
) -> TuneResult:  # fmt: skip
    scen = scenarios(worlds, speeds)
    tuner = Tuner(mission, scen, list(range(1, seeds + 1)), trial_fn, engine, sampler_seed, vertical,
                  storage=storage, study_name=study_name)  # fmt: skip
    already = len(tuner.scored())
    echo(f"tuning on {len(scen)} scenario(s) x {seeds} seed(s), {budget} candidates, on {engine.name} "
         f"({engine.workers} at once); study {study_name!r} in {storage}"
         + (f", resumed: {already} candidate(s) already scored (--seed steers only those still to ask)"
            if already else ""))  # fmt: skip
    with tqdm(total=budget, initial=min(already, budget), desc="candidates") as bar:

        def progress(cand: Candidate, best: Candidate) -> None:
            bar.update(1)
            bar.set_postfix(score=f"{cand.score:.3f}", best=f"{best.score:.3f}")

        result = tuner.run(budget, progress)
    # after a Ctrl-C: keep what was found, skip the held-out runs
    held = [] if result.interrupted else list(range(HELD_OUT_FIRST_SEED, HELD_OUT_FIRST_SEED + held_out))
    start_held = tuner.evaluate(result.start.params, held)[0] if held else math.nan
    best_held = tuner.evaluate(result.best.params, held)[0] if held else math.nan
    s, b = result.start, result.best
    echo(f"start (the paper's gains) {s.params}: score {s.score:.3f}; held-out {start_held:.3f}")
    echo(f"best #{b.number} {_rounded(b.params)}: score {b.score:.3f}; held-out {best_held:.3f}")
    study = {"storage": storage, "name": study_name}
    _write(out_path, mission, result, seeds, scen, held, start_held, best_held, study)
    echo(f"wrote {out_path} and {out_path.with_suffix('.json')}")
    return result


def _rounded(params: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 4) for k, v in params.items()}


def _write(out_path, mission, result, seeds, scen, held, start_held, best_held, study) -> None:
    b = result.best
    head = (
        f"# offboard-lander tune, {datetime.date.today()}: best of {len(result.history)} candidates on "
        f"{len(scen)} scenario(s) x {seeds} seed(s)\n"
        f"# score {b.score:.3f} (the paper's gains: {result.start.score:.3f}); "
        f"held-out seeds {held[0] if held else '-'}..{held[-1] if held else '-'}: "
        f"{best_held:.3f} (paper's: {start_held:.3f}). Lower is better.\n"
        "# Paste as the mission file's landing section.\n"
    )
    overrides = landing_overrides(mission, _rounded(b.params))
    body = yaml.safe_dump(
        {"landing": {"preset": mission.landing.preset, "overrides": overrides}}, sort_keys=False
    )
    record = {
        "interrupted": result.interrupted,
        "study": study,
        "scenarios": scen,
        "seeds": seeds,
        "held_out": {"seeds": held, "start": start_held, "best": best_held},
        "best": b.number,
        "candidates": [{"number": c.number, "params": c.params, "score": c.score, "trials": c.trials}
                       for c in result.history],
    }  # fmt: skip
    try:
        out_path.write_text(head + body)
        out_path.with_suffix(".json").write_text(json.dumps(json_safe(record), indent=1) + "\n")
    except OSError as err:
        raise SweepError(f"--out {out_path}: {err}") from None
