"""The project as a user installs it: a wheel built from a copy of the sources, installed (with its
dependencies, from the package index or pip's cache) into a fresh virtual environment."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("offboard_lander", "sim_autopilot", "pyproject.toml", "README.md", "LICENSE")  # tracked files only
# this machine's pip configuration names local package folders that may be missing: pip's words
# about its own configuration, not about this project
PIP_CONFIG_NOTE = re.compile(r"^WARNING: Location '[^']*' is ignored: it is neither a file nor a directory")


@dataclass(frozen=True)
class Installed:
    venv: Path
    log: str  # what building and installing printed

    @property
    def cli(self) -> Path:
        return self.venv / "bin" / "offboard-lander"

    @property
    def python(self) -> Path:
        return self.venv / "bin" / "python"


def _run(*args: str | Path, cwd: Path | None = None) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONDONTWRITEBYTECODE")}
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False)
    out = done.stdout + done.stderr
    if done.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, args))} failed ({done.returncode}):\n{out}")
    return out


def build_and_install(tmp: Path) -> Installed:
    src = tmp / "src"
    tracked = subprocess.run(["git", "ls-files", "-z", *SOURCES], cwd=ROOT, capture_output=True, check=True)
    for name in tracked.stdout.decode().split("\0"):
        if name:
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    wheels, venv = tmp / "wheels", tmp / "venv"
    # -v: pip shows the build backend's own output (its warnings) only when verbose
    log = _run(sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--wheel-dir", wheels, src)
    (wheel,) = wheels.glob("offboard_lander-*.whl")
    log += _run(sys.executable, "-m", "venv", venv)
    # --no-compile: the dependencies' bytecode is not what is tested, and it is a third of the time
    pip = (venv / "bin" / "python", "-m", "pip", "install", "--disable-pip-version-check", "--no-compile")
    log += _run(*pip, wheel)
    return Installed(venv, log)


def warnings_in(log: str) -> list[str]:
    lines = (line.strip() for line in log.splitlines())
    return [x for x in lines if re.search(r"warn|deprecat", x, re.I) and not PIP_CONFIG_NOTE.match(x)]
