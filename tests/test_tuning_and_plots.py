"""Tuning (the paper's metrics, the optimiser, the CLI's outputs) and the plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from sim_helpers import run_cli

from offboard_lander.mission.schema import load_mission, parse_mission
from offboard_lander.plot import FLIGHT_PANELS, plot_bench, plot_flight
from offboard_lander.tuning.metrics import overshoot_m, settling_time_s
from offboard_lander.tuning.search import FAILURE_PENALTY, PAPER_PID, Tuner, trial_score

LAND = Path(__file__).parents[1] / "missions" / "land.yaml"


# -- metrics on synthetic traces -----------------------------------------------------------------------
def test_settling_time_of_a_first_order_decay():
    t = np.arange(0, 10, 0.01)
    err = [(2.0 * math.exp(-x / 1.5), 0.0) for x in t]  # 2 m decaying with tau 1.5 s
    assert settling_time_s(list(t), err, band_m=0.1) == pytest.approx(1.5 * math.log(20), abs=0.02)
    assert overshoot_m(err) == 0.0  # it never passes the tag


def test_overshoot_and_settling_of_a_damped_oscillation():
    t = np.arange(0, 20, 0.01)
    zeta, wn = 0.3, 2.0
    wd = wn * math.sqrt(1 - zeta**2)
    k = zeta / math.sqrt(1 - zeta**2)  # the error of a second-order step response
    err = [(math.exp(-zeta * wn * x) * (math.cos(wd * x) + k * math.sin(wd * x)), 0.0) for x in t]
    expected = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))  # its classic percent overshoot
    assert overshoot_m(err) == pytest.approx(expected, rel=0.01)
    rotated = [(0.6 * n, 0.8 * n) for n, _ in err]  # the same, along another direction
    assert overshoot_m(rotated) == pytest.approx(expected, rel=0.01)
    settle = settling_time_s(list(t), err, 0.1)
    assert 3.0 < settle < -math.log(0.1) / (zeta * wn) + 0.1  # inside the envelope's bound


def test_a_trace_that_never_settles_and_a_failed_trial_score_worst():
    t = [0.0, 1.0, 2.0]
    assert settling_time_s(t, [(1.0, 0.0)] * 3) == math.inf
    assert trial_score({"success": False}) == FAILURE_PENALTY
    good = {"success": True, "touchdown_error_m": 0.05, "settling_time_s": 3.0, "overshoot_m": 0.2,
            "land_to_touchdown_s": 15.0}  # fmt: skip
    assert trial_score(good) == pytest.approx(0.5 + 0.3 + 0.4 + 0.5)
    assert trial_score({**good, "settling_time_s": math.inf}) > trial_score(good)


# -- the optimiser on a known objective -------------------------------------------------------------------
def synthetic_trial(world: dict, mission, seed: int) -> dict:
    """A landing whose touchdown error is smallest at kp 2, ki 0.5, kd 0.4 (the optimiser must find it)."""
    pid = mission.landing.params().pid
    miss = (pid.kp_per_s - 2.0) ** 2 + (pid.ki_per_s2 - 0.5) ** 2 + (pid.kd_s - 0.4) ** 2
    return {"success": True, "touchdown_error_m": 0.02 + 0.05 * miss + 0.001 * seed, "settling_time_s": 2.0,
            "overshoot_m": 0.1, "land_to_touchdown_s": 15.0}  # fmt: skip


class InThread:
    """An engine (bench/engines.py) that runs each job here, in order."""

    name, workers = "here", 1

    def map(self, fn, jobs):
        return [fn(*job) for job in jobs]


def test_the_search_starts_from_the_papers_gains_improves_and_is_reproducible():
    mission = load_mission(LAND)
    runs = []
    for _ in range(2):
        runs.append(Tuner(mission, [{}], [1, 2], synthetic_trial, InThread(), seed=7).run(25))
    first, second = runs
    assert first.start.params == PAPER_PID
    assert first.best.score < first.start.score
    best = first.best.params
    assert abs(best["kp_per_s"] - 2.0) < 1.0 and abs(best["kd_s"] - 0.4) < 0.6
    assert [c.params for c in first.history] == [c.params for c in second.history]  # a fixed seed


# -- the tune command, on a tiny budget of real lockstep landings -----------------------------------------
def test_tune_on_a_tiny_budget_writes_gains_a_mission_loads(tmp_path):
    out = tmp_path / "gains.yaml"
    args = ["tune", "--speeds", "0", "--seeds", "1", "--held-out", "0", "--budget", "2", "--workers", "2",
            "--seed", "3", "--out", str(out)]  # fmt: skip
    proc = run_cli(*args, timeout_s=400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    record = json.loads(out.with_suffix(".json").read_text())
    scores = [c["score"] for c in record["candidates"]]
    assert record["candidates"][0]["params"] == PAPER_PID and len(scores) == 2
    best = next(c for c in record["candidates"] if c["number"] == record["best"])
    assert best["score"] == min(scores) <= scores[0]  # at least as good as the start
    snippet = yaml.safe_load(out.read_text())
    mission = parse_mission({**yaml.safe_load(LAND.read_text()), **snippet})  # the mission loads it
    assert mission.landing.params().pid.kp_per_s == pytest.approx(best["params"]["kp_per_s"], abs=1e-3)
    # the study is in the storage beside the output: a bigger budget resumes it, the first two kept
    budget = args.index("--budget") + 1
    more = run_cli(*args[:budget], "3", *args[budget + 1 :], timeout_s=400)
    assert more.returncode == 0 and "2 candidate(s) already scored" in more.stdout, more.stdout + more.stderr
    resumed = json.loads(out.with_suffix(".json").read_text())["candidates"]
    assert resumed[:2] == record["candidates"] and len(resumed) == 3
    other = run_cli(*args[:2], "0.4", *args[3:], timeout_s=60)  # another problem (--speeds): refused
    assert other.returncode == 2 and "tunes another problem (worlds differ)" in other.stderr, other.stderr
    bad = run_cli("tune", "--speeds", "fast", "--out", str(out))
    assert bad.returncode == 2 and "--speeds" in bad.stderr and "Traceback" not in bad.stderr


# -- plots ----------------------------------------------------------------------------------------------
def test_a_lockstep_flight_log_plots_the_papers_panels(tmp_path):
    log, png = tmp_path / "flight.csv", tmp_path / "flight.png"
    proc = run_cli("trial", "--mission", str(LAND), "--seed", "5", "--log", str(log), timeout_s=300)
    assert proc.returncode == 0, proc.stderr
    fig = plot_flight(log, png)
    assert png.stat().st_size > 20_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert [ax.get_title() for ax in fig.axes] == list(FLIGHT_PANELS)
    pos, vel, _err, _ = fig.axes
    labels = [line.get_label() for line in pos.get_lines()]
    assert "UAV north" in labels and "UGV north (truth)" in labels
    true_vn = next(line for line in vel.get_lines() if line.get_label() == "UGV north (truth)").get_ydata()
    assert np.nanmedian(true_vn) == pytest.approx(0.4, abs=0.01)  # the default world's UGV speed
    phases = {p.get_label() for p in pos.patches}
    assert {"search", "estimate", "follow", "descend"} <= phases
    cli = run_cli("plot", str(log), "-o", str(tmp_path / "cli.png"))
    assert cli.returncode == 0 and (tmp_path / "cli.png").exists()
    not_a_log = tmp_path / "x.csv"
    not_a_log.write_text("a,b\n")
    bad = run_cli("plot", str(not_a_log))
    assert bad.returncode == 2 and "not a flight log" in bad.stderr and "Traceback" not in bad.stderr


def test_the_benchmark_plot_has_success_and_error_versus_speed(tmp_path):
    rows = [
        {"row": f"paper: {v:.1f} m/s north", "preset": p, "success": 1.0, "touchdown_median_m": 0.03,
         "touchdown_p95_m": 0.06}
        for v in (0.0, 0.4, 1.0) for p in ("paper", "default")
    ]  # fmt: skip
    result = tmp_path / "bench.json"
    result.write_text(json.dumps({"results": [], "summary": rows}))
    fig = plot_bench(result, tmp_path / "bench.png")
    ok_ax, err_ax = fig.axes
    assert ok_ax.get_title() == "Landed on the deck" and err_ax.get_title() == "Touchdown error, all trials"
    assert [list(line.get_xdata()) for line in ok_ax.get_lines()] == [[0.0, 0.4, 1.0]] * 2
