import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own helper modules

import pytest
from machine_share import CAMERA_FLIGHT, machine
from wheel_install import Installed, build_and_install

WHEEL_BUILD = 4  # of machine_share.SLOTS: pip takes a core


def _shared(tmp_path_factory, worker_id: str) -> Path | None:
    """The folder this run's pytest-xdist workers share; None without workers."""
    return None if worker_id == "master" else tmp_path_factory.getbasetemp().parent


@pytest.fixture(autouse=True)
def _share_the_machine(request, tmp_path_factory, worker_id):
    """A real-time test holds its share of the machine while it runs (tests/machine_share.py); the
    lockstep and unit tests, a core each, run in a phase of their own."""
    folder = _shared(tmp_path_factory, worker_id)
    marked = request.node.get_closest_marker
    if folder is None or not (marked("realtime") or marked("install")):
        yield
        return
    share = marked("slots")
    with machine(folder, share.args[0] if share else CAMERA_FLIGHT):
        yield


@pytest.fixture(scope="session")
def installed_wheel(tmp_path_factory, worker_id) -> Installed:
    """The wheel, built once per run and installed into a fresh virtual environment; with workers,
    by the first that needs it (a core: 4 of the slots), found by the others."""
    folder = _shared(tmp_path_factory, worker_id)
    if folder is None:
        return build_and_install(tmp_path_factory.mktemp("wheel"))
    with machine(folder, WHEEL_BUILD):
        built, done = folder / "wheel", folder / "wheel.log"  # the log written once it is installed
        if not done.exists():
            installed = build_and_install(built)
            done.write_text(installed.log)
            return installed
        return Installed(built / "venv", done.read_text())
