"""Bad input, generated: every mission file, world file (faults included) and command-channel line
gets a clear error of the subsystem's own type, never a traceback; `fly` exits with its bad-input
code before anything connects or arms.

The inputs are mutations of the shipped files (a leaf replaced by a value of another type, a key
dropped, an unknown key added) and arbitrary bytes, drawn by hypothesis."""

from __future__ import annotations

import copy
import json
import math
import tempfile
from pathlib import Path
from unittest import mock

import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard_lander.cli import EXIT_BAD_INPUT, EXIT_BAD_MISSION, main
from offboard_lander.errors import LanderError
from offboard_lander.mission.commands import handle
from offboard_lander.mission.schema import MissionError, load_mission, parse_mission
from sim_autopilot.errors import WorldFileError
from sim_autopilot.fault_spec import Fault
from sim_autopilot.world_file import WorldConfig, parse_world

ROOT = Path(__file__).parents[1]
MISSION = yaml.safe_load((ROOT / "missions" / "land.yaml").read_text())
WORLD = yaml.safe_load((ROOT / "sim_autopilot" / "worlds" / "default.yaml").read_text())
FAULT_TYPES = sorted(t.model_fields["type"].annotation.__args__[0] for t in Fault.__origin__.__args__)
FIELDS = ["when", "duration_s", "fraction", "target", "north_m", "east_m", "decel_m_s2", "rate_deg_s",
          "north_m_s", "east_m_s", "mode", "id", "size_m", "at_s", "below_height_m", "meteor"]  # fmt: skip
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

leaf = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**12), 10**12), st.text(max_size=12),
    st.floats(allow_nan=True, allow_infinity=True), st.just(math.nan), st.just(-1), st.just(0),
)  # fmt: skip
value = st.recursive(
    leaf, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)  # fmt: skip


def _paths(node, prefix=()):
    """Every key path into nested dicts and lists."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


@st.composite
def mutated(draw, base: dict) -> dict:
    """``base`` with one to three leaves replaced, keys dropped or unknown keys added."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for p in path[:-1]:
            parent = parent[p]
        how = draw(st.sampled_from(["replace", "drop", "add"]))
        if how == "replace":
            parent[path[-1]] = draw(value)
        elif how == "drop" and isinstance(parent, dict):
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(value)
    return doc


@st.composite
def faults(draw) -> list:
    out = []
    for _ in range(draw(st.integers(0, 3))):
        fault = {"type": draw(st.sampled_from([*FAULT_TYPES, "meteor", 3]))}
        for name in draw(st.lists(st.sampled_from(FIELDS), max_size=5, unique=True)):
            fault[name] = draw(
                st.one_of(value, st.fixed_dictionaries({"at_s": value}), st.just({"below_height_m": 2.0}))
            )
        out.append(fault)
    return out


@SETTINGS
@given(mutated(MISSION))
def test_a_mutated_mission_parses_or_is_refused_by_name(doc):
    try:
        parse_mission(doc, "land.yaml")
    except MissionError as err:
        said = str(err).split("\n")
        assert said[0].startswith("land.yaml:") and len(said) >= 2  # the file, then what is wrong where
        assert all(len(line) > 12 for line in said[1:]), said


@SETTINGS
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_any_bytes_as_a_mission_file_load_or_are_refused_by_name(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.yaml"
        path.write_bytes(data)
        try:
            load_mission(path)
        except MissionError as err:
            assert str(path) in str(err)


@SETTINGS
@given(mutated(WORLD), faults())
def test_a_mutated_world_with_any_faults_parses_or_is_refused_by_name(doc, drawn):
    if isinstance(doc, dict):
        doc["faults"] = drawn
    try:
        assert isinstance(parse_world(doc, "w.yaml"), WorldConfig)
    except WorldFileError as err:
        assert str(err).startswith("w.yaml")


def _refused_world(doc) -> bool:
    try:
        parse_world(doc)
    except WorldFileError:
        return True
    return False


@settings(max_examples=25, deadline=None)
@given(mutated(WORLD).filter(lambda d: isinstance(d, dict)), faults())
def test_demo_and_sim_with_a_bad_world_exit_with_their_code_before_anything_runs(doc, drawn):
    """`demo` (it would start the simulator and fly it) and `sim` (it would serve the vehicles): a
    refused world file exits 2 naming the file, before any simulator runs or anything arms."""
    doc["faults"] = drawn
    if not _refused_world(doc):
        return
    started = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        mock.patch("offboard_lander.demo.run_demo", lambda *a, **k: started.append("demo")),
        mock.patch("sim_autopilot.serve.serve", lambda *a, **k: started.append("sim")),
    ):
        path = Path(tmp) / "bad_world.yaml"
        path.write_text(yaml.safe_dump(doc))
        for args in (["demo", "--world", str(path)], ["sim", "--world", str(path), "--duration", "1"]):
            result = CliRunner().invoke(main, args)
            assert result.exit_code == EXIT_BAD_INPUT, (args, result.output)
            assert "Traceback" not in result.output and str(path) in result.output, result.output
    assert started == []  # no simulator served, no flight started


class _Manager:
    """What the channel asks of the MissionManager: its status, or a command it may refuse; the
    commands that reached it."""

    def __init__(self):
        self.calls = []

    def status(self) -> str:
        return "running"

    def command(self, name: str, mission=None) -> str:
        self.calls.append(name)
        if name == "resume":
            raise LanderError("not paused")
        return f"{name} accepted"


@SETTINGS
@given(
    st.binary(max_size=200)
    | st.dictionaries(st.sampled_from(["command", "mission", "x"]), value | st.sampled_from(
        ["abort", "land", "pause", "resume", "replace", "status", "/nonexistent.yaml"]), max_size=3,
    ).map(lambda d: json.dumps(d, default=str).encode())
)  # fmt: skip
def test_any_command_line_gets_a_reply_never_an_exception_and_a_refused_one_changes_nothing(line):
    manager = _Manager()
    reply = handle(manager, line)
    assert isinstance(reply["ok"], bool)
    assert reply["ok"] or (isinstance(reply["error"], str) and reply["error"])
    if not reply["ok"]:  # refused by the parser (nothing reached the manager), or by the manager itself
        assert manager.calls in ([], ["resume"]), (line, reply, manager.calls)


@settings(max_examples=25, deadline=None)
@given(mutated(MISSION).filter(lambda d: _refused(d)))  # noqa: PLW0108 (defined below)
def test_fly_with_a_bad_mission_exits_with_its_code_before_anything_connects(doc):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bad.yaml"
        path.write_text(yaml.safe_dump(doc))
        # unroutable links: had fly got as far as connecting, it would hang, not exit at once
        result = CliRunner().invoke(
            main, ["fly", "--mission", str(path), "--connection", "udpin://0.0.0.0:9"]
        )
    assert result.exit_code == EXIT_BAD_MISSION, result.output
    assert "Traceback" not in result.output and "invalid mission file" in result.output


def _refused(doc) -> bool:
    try:
        parse_mission(doc)
    except MissionError:
        return True
    return False
