"""The finished trials of a sweep, kept as they arrive so that an interrupted run resumes.

One JSON line per trial, appended and flushed as it finishes: a run killed mid-write loses at most its
last line (skipped on reading, with a warning). A trial's key is its job (bench/jobs.py: suite,
scenario, preset, seed) and the code version: a digest of every source and data file of the two
packages, with the interpreter and the numerical libraries a trial's figures depend on. A trial
flown by other code is flown again, never reused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import platform
import sys
from pathlib import Path

import cv2
import numpy as np

from ..errors import SweepError

log = logging.getLogger(__name__)

PACKAGES = ("offboard_lander", "sim_autopilot")  # siblings, in a checkout as in site-packages


@functools.cache
def code_version() -> str:
    """This installation's version of the code: the packages' ``digest``, with Python's version, the
    machine's architecture and NumPy's and OpenCV's versions (a trial's numbers depend on them)."""
    python = ".".join(map(str, sys.version_info[:2]))
    runtime = f"python {python} {platform.machine()} numpy {np.__version__} cv2 {cv2.__version__}"
    return digest(Path(__file__).resolve().parents[2], runtime)


def digest(root: Path, runtime: str = "") -> str:
    """A digest of ``runtime`` and the .py and .yaml files (their paths and bytes) of the packages
    under ``root``, 12 hex digits."""
    h = hashlib.sha256(runtime.encode())
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in (".py", ".yaml") and "__pycache__" not in path.parts:
                data = path.read_bytes()
                h.update(f"\0{path.relative_to(root).as_posix()}\0{len(data)}\0".encode())
                h.update(data)
    return h.hexdigest()[:12]


def check_code_version(result: dict) -> None:
    """SweepError if ``result`` was flown by other code than this machine's (a cluster's worker with
    another installation): its figures would not compare."""
    theirs = result.get("code_version")
    if theirs is not None and theirs != code_version():
        raise SweepError(f"a worker flew code version {theirs}, this machine has {code_version()}: "
                         "install the same offboard-lander on every machine of the cluster")  # fmt: skip


def json_safe(value):
    """``value`` for strict JSON: NaN and infinity as null, in nested dicts and lists too."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


class TrialCache:
    """Finished trials by key, from ``path`` if it exists; each new one appended to it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._done: dict[str, dict] = {}
        try:
            cut = self._read() if path.exists() else False
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("a")
            if cut:
                self._file.write("\n")  # a line cut by a kill: the next one starts on its own
        except (OSError, UnicodeDecodeError) as err:
            raise SweepError(f"--cache {path}: {err}") from None

    def _write(self, line: str) -> None:
        try:
            self._file.write(line)
            self._file.flush()
        except OSError as err:
            raise SweepError(f"--cache {self.path}: {err}") from None

    def _read(self) -> bool:
        """Load the finished trials; whether the file ends in a line cut short (no line break)."""
        text = self.path.read_text()
        for n, line in enumerate(text.splitlines(), 1):
            try:
                entry = json.loads(line)
                self._done[entry["key"]] = entry["result"]
            except (ValueError, KeyError, TypeError):
                log.warning("%s line %d: not a finished trial (a run cut mid-write?): skipped", self.path, n)
        return bool(text) and not text.endswith("\n")

    def __len__(self) -> int:
        return len(self._done)

    def get(self, key: str) -> dict | None:
        return self._done.get(key)

    def put(self, key: str, result: dict) -> None:
        self._done[key] = result
        self._write(json.dumps({"key": key, "result": result}) + "\n")

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TrialCache:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
