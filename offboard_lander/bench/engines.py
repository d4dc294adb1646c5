"""Where a sweep's trials run: a local process pool, or a Ray cluster, behind one small interface.

A trial is a pure function of its arguments (a top-level function, picklable), so an engine only maps
it over argument tuples and hands the results back as they finish, tagged with their index. One trial
holds one core: OpenCV's own threads would compete with the other trials.

Ray (`pip install 'offboard-lander[cluster]'`): with no address, a Ray instance on this machine for the
run; ``auto`` or ``HOST:PORT``, the cluster `ray start --head` began (every machine of it with the same
offboard-lander installed: bench/jobs.py refuses a result from other code).
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import BrokenExecutor, ProcessPoolExecutor, as_completed
from typing import Any

import cv2

from ..errors import SweepError

log = logging.getLogger(__name__)

ENGINES = ("local", "ray")
SPAWN = multiprocessing.get_context("spawn")
PROBE_TIMEOUT_S = 5.0
WORKER_DIED = "a worker process died (out of memory?): the finished trials are kept"


def _worker() -> None:
    """A trial's process: OpenCV on one thread, and the app's log kept off the terminal (a trial's
    failure is in its result; a sweep's hundreds would bury the progress bar)."""
    cv2.setNumThreads(1)
    root = logging.getLogger()
    if not root.handlers:
        root.addHandler(logging.NullHandler())


def _pool_worker() -> None:
    """A pool's worker, deaf to Ctrl-C and SIGTERM besides (sent to the whole process group by a
    terminal or a scheduler): the sweep, in the main process, stops it."""
    _worker()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _call(fn: Callable, args: tuple) -> Any:
    _worker()  # a Ray worker has no initializer: set it per task (cheap)
    return fn(*args)


class Engine:
    """Runs ``fn(*args)`` for each tuple of ``jobs``, ``workers`` at once."""

    name = ""
    workers = 1

    def imap_unordered(self, fn: Callable, jobs: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """(index in ``jobs``, result), in the order they finish; what is left is cancelled on exit."""
        raise NotImplementedError

    def map(self, fn: Callable, jobs: Sequence[tuple]) -> list:
        out: list = [None] * len(jobs)
        for i, result in self.imap_unordered(fn, jobs):
            out[i] = result
        return out

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalEngine(Engine):
    """A process pool on this machine. A Ctrl-C stops the sweep in the main process at once: the
    trials not begun are cancelled, those in flight abandoned with their workers."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        # spawned, not forked: a fork of a process with threads (tqdm's, a caller's) can deadlock
        self._pool = ProcessPoolExecutor(workers, mp_context=SPAWN, initializer=_pool_worker)

    def imap_unordered(self, fn, jobs):
        try:
            futures = {self._pool.submit(fn, *args): i for i, args in enumerate(jobs)}
        except BrokenExecutor:
            raise SweepError(WORKER_DIED) from None
        try:
            for f in as_completed(futures):
                yield futures[f], _result(f.result, jobs[futures[f]])
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        workers = list(getattr(self._pool, "_processes", {}).values())  # CPython's pool keeps them there
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in workers:  # a trial in flight is not waited for: it flies again on a resume
            process.kill()
        for process in workers:
            process.join(timeout=10)


class RayEngine(Engine):
    """Ray tasks of one CPU each, at most ``workers`` in flight (default: the cluster's CPUs)."""

    name = "ray"

    def __init__(self, address: str | None, workers: int | None) -> None:
        try:
            import ray  # noqa: PLC0415 (an optional extra, loaded only for this engine)
        except ImportError:
            raise SweepError("--engine ray needs Ray: pip install 'offboard-lander[cluster]'") from None
        self._ray = ray
        quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
        if address not in (None, "auto"):
            _answers(address)
        try:
            if address is None:  # a Ray instance on this machine, for this run
                ray.init(num_cpus=workers or os.cpu_count() or 1, **quiet)
            else:
                ray.init(address=address, **quiet)
        except Exception as err:  # Ray raises ConnectionError, ValueError, RuntimeError, its own...
            where = f"--address {address}" if address else "a local Ray instance"
            raise SweepError(f"{where}: Ray did not start or connect ({err})") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = min(workers, cpus) if workers else cpus
        self._task = ray.remote(num_cpus=1)(_call)
        log.info("Ray: %d CPU(s) in the cluster, %d trial(s) at once", cpus, self.workers)

    def imap_unordered(self, fn, jobs):
        ray = self._ray
        todo = iter(enumerate(jobs))
        pending: dict = {}  # an object ref -> the job's index

        def submit_next() -> None:
            nxt = next(todo, None)
            if nxt is not None:
                pending[self._task.remote(fn, nxt[1])] = nxt[0]

        for _ in range(self.workers):
            submit_next()
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    submit_next()
                    yield i, _result(functools.partial(ray.get, ref), jobs[i])
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        self._ray.shutdown()  # stops the instance it started; only disconnects from a cluster


def _result(get: Callable[[], Any], args: tuple) -> Any:
    """A finished job's result; its failure in the worker (a trial that raised, a worker that died)
    as a SweepError naming the job."""
    try:
        return get()
    except BrokenExecutor:
        raise SweepError(WORKER_DIED) from None
    except Exception as err:  # Ray's RayTaskError, WorkerCrashedError, ... among them
        job = args[0] if len(args) == 1 else f"seed {args[-1]} of {args[0]}"  # tune's: (world, mission, seed)
        raise SweepError(f"{job}: the trial failed in a worker: {err!r}") from None


def _answers(address: str) -> None:
    """Whether a Ray head listens at HOST:PORT (Ray itself retries an absent one for minutes)."""
    rest = address.removeprefix("ray://")
    host, _, port = rest.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")  # [::1]:6379
    if "://" in rest or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SweepError(f"--address {address}: give auto, or the Ray head's HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT_S).close()
    except OSError as err:
        raise SweepError(f"--address {address}: no Ray head answers there ({err}); "
                         "is `ray start --head` running?") from None  # fmt: skip


def open_engine(name: str, address: str | None, workers: int | None) -> Engine:
    """The engine ``name`` ('local' or 'ray'); ``address`` only for Ray."""
    if name == "local":
        if address is not None:
            raise SweepError("--address is for --engine ray")
        return LocalEngine(workers or os.cpu_count() or 1)
    if name == "ray":
        return RayEngine(address, workers)
    raise SweepError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}")
