"""The direction of the house: the simulator stands alone. Nothing under sim_autopilot/ imports
offboard_lander (the app drives the simulator through sim_autopilot/inprocess.py and MAVLink, never the
other way), read from the source and from a fresh interpreter that imports every simulator module."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SIM = Path(__file__).parents[1] / "sim_autopilot"


def imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_no_simulator_source_imports_the_app():
    offenders = {
        str(path.relative_to(SIM.parent)): sorted(
            m for m in imported_modules(path) if m.split(".")[0] == "offboard_lander"
        )
        for path in sorted(SIM.rglob("*.py"))
    }
    assert not {k: v for k, v in offenders.items() if v}


def test_every_simulator_module_imports_without_the_app():
    modules = [
        ".".join(path.relative_to(SIM.parent).with_suffix("").parts).removesuffix(".__init__")
        for path in sorted(SIM.rglob("*.py"))
    ]
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'offboard_lander'))\n"
    )
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120, cwd=SIM.parent)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"
    assert len(modules) > 30  # every module, not none


def test_the_detector_of_app_imports_finds_one():
    probe = SIM.parent / "tests" / "data" / "imports_the_app.py"
    assert "offboard_lander.trial" in imported_modules(probe)


def test_the_flight_path_loads_no_simulator_code():
    """`fly` against a real PX4 needs none of the simulator: only the in-process drivers and the trial
    (lockstep, `trial`, `tune`, the benchmarks) and the `sim` command import it."""
    code = (
        "import sys\n"
        "import offboard_lander.cli, offboard_lander.fly, offboard_lander.mission.manager\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'sim_autopilot'))\n"
    )
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120, cwd=SIM.parent)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


ALLOWED_SIM_IMPORTERS = {  # the `sim` and `trial` commands, the drivers and trial of lockstep, the benchmark
    "offboard_lander/bench/fault_rows.py",
    "offboard_lander/bench/landing_rows.py",
    "offboard_lander/cli.py",
    "offboard_lander/trial.py",
    "offboard_lander/vehicle/inprocess.py",
    "offboard_lander/vision/inprocess_source.py",
}


def test_only_the_drivers_and_the_trial_import_the_simulator():
    """The flight path (landing/, actions/, mission/, vision/, vehicle/) never reaches for the
    simulator, lazily or not, and nothing but cli.py and the benchmark's rows reach for the trial."""
    app = SIM.parent / "offboard_lander"
    sim_importers, trial_importers = set(), set()
    for path in sorted(app.rglob("*.py")):
        name = str(path.relative_to(SIM.parent))
        modules = imported_modules(path)
        source = path.read_text()
        if any(m.split(".")[0] == "sim_autopilot" for m in modules) or "import_module(" in source:
            sim_importers.add(name)
        if (
            "offboard_lander.trial" in modules
            or "from .trial import" in source
            or "from ..trial import" in source
        ):
            trial_importers.add(name)
    assert sim_importers == ALLOWED_SIM_IMPORTERS
    rows = {"offboard_lander/bench/fault_rows.py", "offboard_lander/bench/landing_rows.py"}
    assert trial_importers <= {"offboard_lander/cli.py", *rows}
