import fcntl
import os
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own helper modules

import pytest
from machine_share import CAMERA_FLIGHT, machine
from wheel_install import Installed, build_and_install


def _shared() -> Path | None:
    """The folder this run's pytest-xdist workers share (one per run); None without workers."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None:
        return None
    folder = Path(tempfile.gettempdir()) / f"offboard-lander-tests-{run}"
    folder.mkdir(exist_ok=True)
    return folder


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """A real-time test holds its share of the machine (tests/machine_share.py) from before its
    setup to after its teardown, the wait outside its timeout (pytest-timeout's is inside this).
    The lockstep and unit tests, a core each, run in a phase of their own."""
    folder = _shared()
    if folder is None or not (item.get_closest_marker("realtime") or item.get_closest_marker("install")):
        return (yield)
    share = item.get_closest_marker("slots")
    with machine(folder, share.args[0] if share else CAMERA_FLIGHT):
        return (yield)


@pytest.fixture(scope="session")
def installed_wheel(tmp_path_factory) -> Installed:
    """The wheel, built once per run and installed into a fresh virtual environment; with workers,
    by the first that needs it, and found by the others. The tests that use it hold slots for the
    build (a core)."""
    folder = _shared()
    if folder is None:
        return build_and_install(tmp_path_factory.mktemp("wheel"))
    with open(folder / "wheel.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one builder; the others wait for it
        built, done = folder / "wheel", folder / "wheel.log"
        if done.exists():  # written last, whole (os.replace)
            return Installed(built / "venv", done.read_text())
        if built.exists():
            shutil.rmtree(built)  # a build that failed
        installed = build_and_install(built)
        (folder / "wheel.log.tmp").write_text(installed.log)
        os.replace(folder / "wheel.log.tmp", done)
        return installed
