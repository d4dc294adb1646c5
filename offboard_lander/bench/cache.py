"""The finished trials of a sweep, kept as they arrive so that an interrupted run resumes.

One JSON line per trial, appended and flushed as it finishes: a run killed mid-write loses at most its
last line (skipped on reading, with a warning). A trial's key is its job (bench/jobs.py: suite,
scenario, preset, seed) and the code version, a digest of every source and data file of the two
packages: a trial flown by other code is flown again, never reused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
from pathlib import Path

from ..errors import SweepError

log = logging.getLogger(__name__)

PACKAGES = ("offboard_lander", "sim_autopilot")  # siblings, in a checkout as in site-packages


@functools.cache
def code_version() -> str:
    """This installation's version of the code (``digest`` of the folder holding the packages)."""
    return digest(Path(__file__).resolve().parents[2])


def digest(root: Path) -> str:
    """A digest of the .py and .yaml files (their paths and bytes) of the packages under ``root``,
    12 hex digits."""
    h = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in (".py", ".yaml") and "__pycache__" not in path.parts:
                h.update(path.relative_to(root).as_posix().encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:12]


class TrialCache:
    """Finished trials by key, from ``path`` if it exists; each new one appended to it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._done: dict[str, dict] = {}
        try:
            if path.exists():
                self._read()
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("a")
        except (OSError, UnicodeDecodeError) as err:
            raise SweepError(f"--cache {path}: {err}") from None

    def _read(self) -> None:
        for n, line in enumerate(self.path.read_text().splitlines(), 1):
            try:
                entry = json.loads(line)
                self._done[entry["key"]] = entry["result"]
            except (ValueError, KeyError, TypeError):
                log.warning("%s line %d: not a finished trial (a run cut mid-write?): skipped", self.path, n)

    def __len__(self) -> int:
        return len(self._done)

    def get(self, key: str) -> dict | None:
        return self._done.get(key)

    def put(self, key: str, result: dict) -> None:
        self._done[key] = result
        self._file.write(json.dumps({"key": key, "result": result}) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TrialCache:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
