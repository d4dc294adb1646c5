"""The project as a user installs it: shipped missions and worlds by name, from any folder, and a
wheel that installs cleanly and runs outside the checkout."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from wheel_install import Installed, warnings_in

from offboard_lander.cli import MISSION, WORLD, main
from offboard_lander.mission.schema import MissionError, load_mission, shipped_mission, shipped_missions
from sim_autopilot.world_file import bundled_worlds

PACKAGE = Path(__file__).resolve().parents[1] / "offboard_lander"


def test_the_shipped_missions_are_the_packages_own_files():
    assert {"land", "takeoff_land", "drive_and_land"} <= set(shipped_missions())
    for name in shipped_missions():
        path = shipped_mission(name)
        assert path.parent == PACKAGE / "missions"
        assert load_mission(path).uav.actions  # each one parses
    with pytest.raises(MissionError, match="no shipped mission named 'lnad'; shipped: drive_and_land"):
        shipped_mission("lnad")


def test_a_bare_name_is_a_shipped_file_unless_a_file_of_that_name_is_here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert MISSION.convert("land", None, None) == shipped_mission("land")
    assert WORLD.convert("px4_sitl", None, None).name == "px4_sitl.yaml" and "px4_sitl" in bundled_worlds()
    (tmp_path / "land").write_text("version: 1\n")
    assert MISSION.convert("land", None, None) == Path("land")  # the user's own file wins
    for path in ("land.yaml", "./takeoff", "sub/land"):  # a path is a path, shipped or not
        assert MISSION.convert(path, None, None) == Path(path)
    (tmp_path / "takeoff_land.yaml").write_text("version: 1\n")
    with pytest.raises(click.BadParameter, match=r"both a shipped mission and \./takeoff_land\.yaml here"):
        MISSION.convert("takeoff_land", None, None)  # which one is meant: said, not guessed


def test_the_default_mission_is_the_shipped_one_whatever_lies_in_the_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "land").mkdir()  # a folder named like the default: never read
    result = CliRunner().invoke(main, ["trial", "--world", "no-such-world.yaml"])
    assert result.exit_code == 2, result.output  # the world refused: the mission loaded, the shipped one
    assert "no-such-world.yaml: cannot read world file" in result.output, result.output


def test_an_unknown_name_is_refused_by_name_with_the_shipped_ones_listed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = "drive_and_land, land, land_car, takeoff_land"
    for args, listed in ((["trial", "--mission", "lnad"], shipped),
                         (["trial", "--world", "ugv_9_9"], "ugv_0_4"),
                         (["command", "replace", "lnad"], shipped)):  # fmt: skip
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 2, result.output
        assert f"'{args[-1]}': no such file, nor a shipped" in result.output and listed in result.output
        assert "Traceback" not in result.output


def test_every_command_has_a_one_line_purpose_and_examples():
    runner = CliRunner()
    top = runner.invoke(main, ["--help"])
    assert top.exit_code == 0 and "Exit codes: 0 done" in top.output
    for name, command in main.commands.items():
        purpose = command.get_short_help_str(limit=1000)
        assert purpose.endswith(".") and len(purpose) <= 65, (name, purpose)  # the list shows it whole
        text = runner.invoke(main, [name, "--help"]).output.split("Options:")[0]
        examples = [x for x in text.splitlines() if x.strip().startswith(f"offboard-lander {name} ")
                    or x.strip() == f"offboard-lander {name}"]  # fmt: skip
        assert examples, f"{name}: no example line"


@pytest.mark.install
@pytest.mark.slots(4)  # a lockstep trial: a core
def test_the_wheel_installs_without_warnings_and_runs_from_an_empty_folder(
    installed_wheel: Installed, tmp_path
):
    assert warnings_in(installed_wheel.log) == []
    imports = "import offboard_lander as o, sim_autopilot as s; print(o.__file__, s.__file__)"
    where = subprocess.run(
        [installed_wheel.python, "-c", imports],
        cwd=tmp_path, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert all(Path(p).is_relative_to(installed_wheel.venv) for p in where), where
    run = subprocess.run(  # a lockstep landing, its mission and world by name, from the installed package
        [installed_wheel.cli, "trial", "--world", "ugv_0_4", "--seed", "3"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert json.loads(run.stdout)["success"] is True
    assert list(tmp_path.iterdir()) == []  # it wrote nothing where it ran
