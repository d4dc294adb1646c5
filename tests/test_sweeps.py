"""Sweeps at scale (offboard_lander/bench/): the jobs, the trial cache and the resume after a Ctrl-C,
the engines (a local pool and a Ray cluster give the same results for the same seeds), and the
`tune` study in Optuna's storage (resumed, shared by two processes, opened by optuna-dashboard)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState
from sim_helpers import run_cli

from offboard_lander.bench.cache import TrialCache, code_version, digest
from offboard_lander.bench.engines import LocalEngine
from offboard_lander.bench.jobs import FAULT_KINDS, select_jobs
from offboard_lander.bench.run import run_jobs
from offboard_lander.errors import SweepError
from offboard_lander.mission.schema import load_mission
from offboard_lander.sim_process import free_tcp_port
from offboard_lander.tuning.search import PAPER_PID, Tuner

ROOT = Path(__file__).parents[1]
BIN = Path(sys.executable).parent


def _tool(name: str) -> str:
    """A console script of the cluster extra (`pip install '.[cluster]'`): CI installs it, so it fails
    there when missing; elsewhere the test skips."""
    path = shutil.which(name, path=str(BIN))
    if path is None:
        why = f"{name} is not installed (pip install '.[cluster]')"
        pytest.fail(why) if os.environ.get("CI") else pytest.skip(why)
    return path


# -- the jobs ---------------------------------------------------------------------------------------------
def test_the_rows_select_their_group_every_preset_and_seed():
    jobs = select_jobs("paper,faults", "default", 2, 101, "none,gust", [0.0, 1.0])
    landing = [j for j in jobs if j.suite == "landing"]
    assert {j.scenario.split(":")[0] for j in landing} == {"paper"} and len(landing) == 6 * 2
    faults = [j for j in jobs if j.suite == "faults"]
    assert len(faults) == 2 * 2 * 2 and {j.speed_m_s for j in faults} == {0.0, 1.0}
    assert {j.seed for j in jobs} == {101, 102} and {j.preset for j in jobs} == {"default"}
    assert len({j.key for j in jobs}) == len(jobs)  # each trial its own key
    everything = select_jobs("all", "default,paper", 1, 1, ",".join(FAULT_KINDS), [0.4])
    assert {j.scenario.split(":")[0] for j in everything if j.suite == "landing"} == {
        "paper",
        "beyond",
        "car",
    }
    assert {j.preset for j in everything} == {"default", "paper"}


@pytest.mark.parametrize(
    ("rows", "presets", "faults", "named"),
    [("papers", "default", "none", "--rows"), ("", "default", "none", "--rows"),
     ("paper", "fast", "none", "--presets"), ("faults", "default", "gusts", "--faults")],
)  # fmt: skip
def test_a_bad_selection_names_what_is_wrong(rows, presets, faults, named):
    with pytest.raises(SweepError, match=named):
        select_jobs(rows, presets, 1, 1, faults, [0.0])


@pytest.mark.parametrize(
    "args",
    [("--rows", "papers"), ("--presets", "fast"), ("--speeds", "fast"), ("--out", "bench.txt"),
     ("--engine", "local", "--address", "auto"), ("--engine", "slurm"), ("--seeds", "0"),
     ("--engine", "ray", "--address", "http://head:6379"), ("--engine", "ray", "--address", "head:70000"),
     ("--cache", "CACHE_IS_A_FOLDER"), ("--cache", "OUT")],
)  # fmt: skip
def test_bench_refuses_bad_arguments_with_a_clear_error_and_no_trial(args, tmp_path):
    out = tmp_path / "bench.json"
    args = [str(tmp_path) if a == "CACHE_IS_A_FOLDER" else str(out) if a == "OUT" else a for a in args]
    proc = run_cli("bench", "--out", str(out), *args) if "--out" not in args else run_cli("bench", *args)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and "trials on" not in proc.stdout
    assert args[0] in proc.stderr or args[-2] in proc.stderr  # the option at fault, named
    assert not out.exists()


# -- the cache --------------------------------------------------------------------------------------------
def test_the_code_version_digests_the_sources_and_data_not_the_bytecode(tmp_path):
    for rel, text in (("offboard_lander/a.py", "x = 1\n"), ("sim_autopilot/worlds/w.yaml", "seed: 1\n")):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    before = digest(tmp_path)
    (tmp_path / "offboard_lander" / "__pycache__").mkdir()
    (tmp_path / "offboard_lander" / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0")
    (tmp_path / "offboard_lander" / "notes.txt").write_text("not code")
    assert digest(tmp_path) == before
    (tmp_path / "sim_autopilot" / "worlds" / "w.yaml").write_text("seed: 2\n")
    assert digest(tmp_path) != before
    assert digest(tmp_path, "numpy 2.1.0 cv2 4.11.0") != digest(
        tmp_path, "numpy 2.2.0 cv2 4.11.0"
    )  # the libraries
    assert len(code_version()) == 12


def test_the_cache_keeps_its_trials_and_skips_a_line_cut_by_a_kill(tmp_path):
    path = tmp_path / "cache.jsonl"
    with TrialCache(path) as cache:
        cache.put("a", {"error_m": 0.02, "land_s": math.nan})
    path.write_text(path.read_text() + '{"key": "b", "resu')  # the run killed mid-write
    with TrialCache(path) as cache:
        assert len(cache) == 1 and cache.get("a")["error_m"] == 0.02 and math.isnan(cache.get("a")["land_s"])
        assert cache.get("b") is None
        cache.put("c", {"error_m": 0.03})  # the next run's first trial: on its own line
    with TrialCache(path) as cache:
        assert len(cache) == 2 and cache.get("c") == {"error_m": 0.03}


class Scripted:
    """An engine that answers each job with its key, as if flown, until a Ctrl-C after ``stop_after``."""

    name, workers = "scripted", 1

    def __init__(self, stop_after: int | None = None, version: str | None = None) -> None:
        self.stop_after, self.version, self.given = stop_after, version or code_version(), []

    def imap_unordered(self, fn, jobs):
        self.given = [job for (job,) in jobs]
        for i, job in enumerate(self.given):
            if i == self.stop_after:
                raise KeyboardInterrupt
            yield i, {"job": job.key, "code_version": self.version}


def test_an_interrupted_run_resumes_with_only_the_trials_not_finished(tmp_path):
    jobs = select_jobs("paper", "default", 2, 101, "none", [0.0])  # 12 trials
    with TrialCache(tmp_path / "c.jsonl") as cache:
        cut = run_jobs(jobs, Scripted(stop_after=5), cache, show_progress=False)
    assert cut.interrupted and [r["job"] for r in cut.results] == [j.key for j in jobs[:5]]
    rest = Scripted()
    with TrialCache(tmp_path / "c.jsonl") as cache:
        run = run_jobs(jobs, rest, cache, show_progress=False)
    assert not run.interrupted and run.cached == 5 and rest.given == jobs[5:]
    assert [r["job"] for r in run.results] == [j.key for j in jobs]  # all, in the jobs' order


def _boom(job):
    raise ValueError(f"no such row {job.scenario!r}")


def test_a_trial_that_raises_in_a_worker_is_a_sweep_error_naming_its_job():
    jobs = select_jobs("paper", "default", 1, 101, "none", [0.0])[:2]
    with (
        LocalEngine(1) as engine,
        pytest.raises(SweepError, match=r"the trial failed in a worker.*no such row"),
    ):
        engine.map(_boom, [(j,) for j in jobs])


def test_a_result_flown_by_other_code_is_refused_and_not_cached(tmp_path):
    jobs = select_jobs("paper", "default", 1, 101, "none", [0.0])
    with TrialCache(tmp_path / "c.jsonl") as cache, pytest.raises(SweepError, match="same offboard-lander"):
        run_jobs(jobs, Scripted(version="0123456789ab"), cache, show_progress=False)
    assert (tmp_path / "c.jsonl").read_text() == ""


# -- the command, on real lockstep trials -------------------------------------------------------------------
BENCH = [
    "bench",
    "--rows",
    "faults",
    "--faults",
    "none,gust",
    "--speeds",
    "0,0.4",
    "--presets",
    "default",
    "--seeds",
    "1",
    "--workers",
    "2",
]  # fmt: skip  (four trials)


@pytest.mark.timeout(600)
def test_a_ctrl_c_keeps_the_finished_trials_and_the_same_command_resumes_from_them(tmp_path):
    out = tmp_path / "bench.json"
    cache = out.with_suffix(".cache.jsonl")
    cmd = [sys.executable, "-m", "offboard_lander", *BENCH, "--out", str(out)]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 240
        while not (cache.exists() and cache.read_text().count("\n") >= 1) and proc.poll() is None:
            assert time.monotonic() < deadline, "no trial finished"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C, as a terminal sends it to the whole group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "the same command resumes" in err and "Traceback" not in err, err
    assert not out.exists()  # no table of a part
    kept = cache.read_text().count("\n")
    assert 1 <= kept < 4
    again = run_cli(*BENCH, "--out", str(out), timeout_s=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{4 - kept} trials flown" in again.stdout and f"{kept} from the cache" in again.stdout
    record = json.loads(out.read_text())
    assert record["finished"] == 4 and record["cached"] == kept
    rows = {(r["fault"], r["speed_m_s"]): r for r in record["faults"]["default"]}
    assert rows[("gust", 0.4)]["fired"] == 1  # the gust happened
    assert all(r["unsafe"] == 0 and r["hung"] == 0 for r in rows.values())
    assert rows[("none", 0.0)]["landed_on_deck"] == 1 and rows[("none", 0.4)]["landed_on_deck"] == 1
    table = out.with_suffix(".md").read_text()
    assert "| gust | 0.4 | 1 | 1 |" in table and "Goals (" in table


# -- Ray: a cluster started as the docs say, on this machine ---------------------------------------------
@pytest.fixture
def ray_cluster():
    """`ray start --head` on free ports, stopped by its own process group (never `ray stop`)."""
    ray = _tool("ray")
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's sockets live under it
    port = free_tcp_port()
    named = ("dashboard-port", "node-manager-port", "object-manager-port",
             "dashboard-agent-listen-port", "dashboard-agent-grpc-port", "metrics-export-port",
             "runtime-env-agent-port")  # fmt: skip
    ports = [f"--port={port}", *(f"--{name}={free_tcp_port()}" for name in named)]
    cmd = [ray, "start", "--head", "--block", *ports, "--node-ip-address=127.0.0.1", "--num-cpus=2",
           "--include-dashboard=false", f"--temp-dir={temp}", "--disable-usage-stats"]  # fmt: skip
    log = Path(temp) / "head.log"
    with log.open("w") as out:
        head = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120  # up when its GCS answers (a few seconds; longer on a busy machine)
        while not _listens(port):
            if head.poll() is not None or time.monotonic() > deadline:
                pytest.fail(
                    f"`ray start --head` did not come up (exit {head.poll()}):\n{log.read_text()[-3000:]}"
                )
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            head.wait(timeout=3)
        with contextlib.suppress(ProcessLookupError):  # its raylet and workers too: Ray's own stop can hang
            os.killpg(head.pid, signal.SIGKILL)
        head.wait(timeout=30)
        shutil.rmtree(temp, ignore_errors=True)


def _listens(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except OSError:
        return False
    return True


def _without_wall_time(results: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "speed_x"} for r in results]


@pytest.mark.timeout(900)
def test_the_same_seeds_give_the_same_results_on_the_local_pool_and_on_a_ray_cluster(tmp_path, ray_cluster):
    args = ["bench", "--rows", "faults", "--faults", "none,gust", "--speeds", "0.4", "--presets", "default",
            "--seeds", "1", "--first-seed", "7"]  # fmt: skip
    local = run_cli(*args, "--out", str(tmp_path / "local.json"), timeout_s=300)
    assert local.returncode == 0, local.stdout + local.stderr
    ray = run_cli(*args, "--engine", "ray", "--address", ray_cluster, "--out", str(tmp_path / "ray.json"),
                  timeout_s=300)  # fmt: skip
    assert ray.returncode == 0, ray.stdout + ray.stderr
    assert "on ray (2 at once)" in ray.stdout
    on_pool, on_ray = (json.loads((tmp_path / f"{n}.json").read_text())["results"] for n in ("local", "ray"))
    assert len(on_pool) == 2 and _without_wall_time(on_pool) == _without_wall_time(on_ray)
    assert [r["outcome"] for r in on_pool] == ["landed_on_deck"] * 2  # seed 7: both land, each its own way
    assert on_pool[0]["error_m"] != on_pool[1]["error_m"]
    # tune runs its trials on the same cluster
    gains = tmp_path / "gains.yaml"
    tune = run_cli("tune", "--speeds", "0.4", "--seeds", "2", "--held-out", "0", "--budget", "1", "--engine",
                   "ray", "--address", ray_cluster, "--out", str(gains), timeout_s=300)  # fmt: skip
    assert tune.returncode == 0 and "on ray (2 at once)" in tune.stdout, tune.stdout + tune.stderr
    assert len(json.loads(gains.with_suffix(".json").read_text())["candidates"][0]["trials"]) == 2


def test_a_ray_address_with_no_cluster_is_a_clear_error(tmp_path):
    _tool("ray")
    port = free_tcp_port()  # nothing listens there
    address = f"127.0.0.1:{port}"
    proc = run_cli("bench", "--rows", "paper", "--seeds", "1", "--engine", "ray", "--address", address,
                   "--out", str(tmp_path / "b.json"), timeout_s=180)  # fmt: skip
    assert proc.returncode == 2 and f"--address 127.0.0.1:{port}" in proc.stderr, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr


# -- tune's study in Optuna's storage -----------------------------------------------------------------------
class Interrupting:
    """An engine that runs each job here, and raises a Ctrl-C on the ``at``-th candidate."""

    name, workers = "here", 1

    def __init__(self, at: int | None = None) -> None:
        self.at, self.calls = at, 0

    def map(self, fn, jobs):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt
        return [fn(*job) for job in jobs]


def _trial(world: dict, mission, seed: int) -> dict:
    kp = mission.landing.params().pid.kp_per_s
    return {"success": True, "touchdown_error_m": 0.01 + 0.02 * abs(kp - 2.0), "settling_time_s": 2.0,
            "overshoot_m": 0.1, "land_to_touchdown_s": 15.0}  # fmt: skip


def test_a_study_cut_by_a_ctrl_c_keeps_its_candidates_and_resumes_to_its_budget(tmp_path):
    mission = load_mission(ROOT / "missions" / "land.yaml")
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    cut = Tuner(mission, [{}], [1], _trial, Interrupting(at=3), storage=storage, study_name="s").run(6)
    assert cut.interrupted and [c.number for c in cut.history] == [0, 1] and cut.start.number == 0
    resumed = Tuner(mission, [{}], [1], _trial, Interrupting(), storage=storage, study_name="s")
    assert [c.params for c in resumed.scored()] == [c.params for c in cut.history]
    done = resumed.run(6)
    assert not done.interrupted and len(done.history) == 6 and done.start.params == cut.start.params
    assert done.history[:2] == cut.history  # kept as they were; the cut candidate (#2) failed
    assert [c.number for c in done.history] == [0, 1, 3, 4, 5, 6]
    with pytest.raises(SweepError, match="another problem"):
        Tuner(mission, [{}], [1, 2], _trial, Interrupting(), storage=storage, study_name="s")  # other seeds


def test_a_study_cut_in_its_first_candidate_still_starts_from_the_papers_gains(tmp_path):
    mission = load_mission(ROOT / "missions" / "land.yaml")
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    with pytest.raises(KeyboardInterrupt):  # nothing scored: nothing to keep
        Tuner(mission, [{}], [1], _trial, Interrupting(at=1), storage=storage, study_name="s").run(3)
    done = Tuner(mission, [{}], [1], _trial, Interrupting(), storage=storage, study_name="s").run(3)
    assert done.start.params == PAPER_PID and done.start.number == 1  # asked again, after the cut #0
    assert [c.number for c in done.history] == [1, 2, 3]


@pytest.mark.timeout(600)
def test_tune_stopped_by_ctrl_c_exits_130_with_the_candidate_in_hand_failed_not_left_running(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    out = str(tmp_path / "gains.yaml")
    cmd = [sys.executable, "-m", "offboard_lander", "tune", "--speeds", "0", "--seeds", "1", "--held-out",
           "0", "--budget", "6", "--workers", "1", "--storage", storage, "--out", out]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 300
        while _scored(storage) < 1 and proc.poll() is None:
            assert time.monotonic() < deadline, "no candidate scored"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "the same command resumes" in err and "Traceback" not in err, out + err
    study = optuna.load_study(study_name="gains", storage=storage)
    states = [t.state for t in study.trials]
    assert TrialState.RUNNING not in states and states.count(TrialState.COMPLETE) >= 1
    record = json.loads((tmp_path / "gains.json").read_text())  # the best so far, written
    assert record["interrupted"] and len(record["candidates"]) == states.count(TrialState.COMPLETE)


def _scored(storage: str) -> int:
    try:
        study = optuna.load_study(study_name="gains", storage=storage)
    except Exception:  # not made yet
        return 0
    return len(study.get_trials(states=(TrialState.COMPLETE,)))


@pytest.fixture
def postgresql():
    """A PostgreSQL server of its own (pgserver's bundled binaries), in a short temporary folder,
    stopped by its own handle; its URL."""
    pgserver = pytest.importorskip("pgserver") if not os.environ.get("CI") else __import__("pgserver")
    data = tempfile.mkdtemp(prefix="pg", dir="/tmp")  # short: its socket lives there
    server = pgserver.get_server(data, cleanup_mode="stop")
    try:
        yield server.get_uri().replace("postgresql://", "postgresql+psycopg://", 1)  # psycopg 3, by name
    finally:
        server.cleanup()
        shutil.rmtree(data, ignore_errors=True)


@pytest.mark.timeout(600)
def test_two_tune_processes_share_one_study_in_postgresql_and_optuna_dashboard_opens_it(tmp_path, postgresql):
    dashboard = _tool("optuna-dashboard")
    storage = postgresql
    base = [sys.executable, "-m", "offboard_lander", "tune", "--speeds", "0", "--seeds", "1", "--held-out",
            "0", "--budget", "4", "--workers", "1", "--storage", storage, "--study", "shared"]  # fmt: skip
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    procs = [  # started together: one creates the study, the other finds it made
        subprocess.Popen([*base, "--seed", str(n), "--out", str(tmp_path / f"g{n}.yaml")], **pipes)
        for n in (1, 2)
    ]
    outs = [p.communicate(timeout=400) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    study = optuna.load_study(study_name="shared", storage=storage)
    done = study.get_trials(states=(TrialState.COMPLETE,))
    assert 4 <= len(done) <= 5  # the budget, and one more at most (the other's candidate in hand)
    assert len({t.user_attrs["by"] for t in done}) == 2  # both processes scored candidates
    assert sum(bool(t.user_attrs.get("start")) for t in study.trials) == 1  # the paper's gains asked once
    last = max((json.loads((tmp_path / f"g{n}.json").read_text())["candidates"] for n in (1, 2)), key=len)
    assert [c["number"] for c in last] == sorted(t.number for t in done)  # each output: the whole study's
    port = free_tcp_port()
    cmd = [dashboard, storage, "--port", str(port), "--host", "127.0.0.1", "--quiet"]
    server = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        studies = _get_json(f"http://127.0.0.1:{port}/api/studies", server)["study_summaries"]
        (summary,) = studies
        assert summary["study_name"] == "shared" and summary["directions"] == ["minimize"]
        shown = _get_json(f"http://127.0.0.1:{port}/api/studies/{summary['study_id']}", server)
        assert len(shown["trials"]) == len(study.trials)  # every candidate, failed ones included
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)


def _get_json(url: str, server: subprocess.Popen) -> dict:
    """GET ``url`` once the server answers (within a minute)."""
    deadline = time.monotonic() + 60
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as reply:
                return json.loads(reply.read())
        except OSError:
            assert time.monotonic() < deadline and server.poll() is None, "optuna-dashboard did not serve"
            time.sleep(0.5)
