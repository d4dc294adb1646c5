"""Mission files (version 1) and the `trial` command."""

import json
from pathlib import Path

import numpy as np
import pytest
from sim_helpers import run_cli

from offboard_lander.cli import EXIT_BAD_MISSION
from offboard_lander.errors import LinkError
from offboard_lander.flightlog import FlightLogError, read_log
from offboard_lander.fly import with_links
from offboard_lander.mission.schema import Goto, LandOnUgv, MissionError, Takeoff, load_mission
from offboard_lander.trial import trial_metrics

LAND = Path(__file__).parents[1] / "missions" / "land.yaml"
GOOD = (
    "version: 1\nuav:\n  actions:\n    - {action: takeoff, altitude_m: 7, expected_s: 20}\n"
    "    - {action: land_on_ugv, expected_s: 60}\n"
)
T = "{action: takeoff, expected_s: 5}"


def uav(actions: str, extra: str = "") -> str:
    return f"version: 1\n{extra}uav: {{actions: [{actions}]}}\n"


BAD = {
    "yaml syntax": ("version: 1\nuav: [\n", "not valid YAML"),
    "not a mapping": ("- 1\n", "YAML mapping"),
    "no version": (f"uav: {{actions: [{T}]}}\n", "version"),
    "wrong version": (uav(T).replace("version: 1", "version: 2"), "version"),
    "no actions": ("version: 1\nuav: {actions: []}\n", "no actions"),
    "top-level actions": (f"version: 1\nactions: [{T}]\n", "uav.actions or ugv.actions"),
    "unknown robot": (f"version: 1\ndrone2: {{actions: [{T}]}}\n", "unknown robot or section 'drone2'"),
    "unknown action": (uav("{action: backflip, expected_s: 5}"), "uav.actions.0"),
    "ugv action on the uav": (
        uav("{action: ugv_drive, speed_m_s: 1, duration_s: 5, expected_s: 5}"),
        "uav.actions.0",
    ),
    "missing field": (uav(f"{T}, {{action: goto, north_m: 1, altitude_m: 5, expected_s: 5}}"), "east_m"),
    "wrong type": (uav("{action: takeoff, altitude_m: high, expected_s: 5}"), "altitude_m"),
    "out of range": (uav("{action: takeoff, altitude_m: 500, expected_s: 5}"), "altitude_m"),
    "negative time": (uav("{action: takeoff, expected_s: -5}"), "expected_s"),
    "unknown field": (uav("{action: takeoff, expected_s: 5, colour: red}"), "colour"),
    "unknown preset": (uav(T, "landing: {preset: fast}\n"), "unknown preset"),
    "unknown parameter": (uav(T, "landing: {overrides: {warp: 9}}\n"), "warp"),
    "parameter out of range": (
        uav(T, "landing: {overrides: {descent_speed_m_s: -1}}\n"),
        "descent_speed_m_s",
    ),
    "parameters at odds": (
        uav(T, "landing: {overrides: {contact_speed_m_s: 0.5}}\n"),
        "contact_speed_m_s (0.5) must be at most half touchdown_speed_m_s",
    ),
    "land not last": (uav(f"{T}, {{action: land_on_ugv, expected_s: 5}}, {T}"), "last action"),
    "no takeoff first": (uav("{action: land_on_ugv, expected_s: 5}"), "takeoff"),
    "bad system id": ("version: 1\nuav: {system_id: 0, actions: [" + T + "]}\n", "uav.system_id"),
    "bad emergency": ("version: 1\nuav: {emergency: pray, actions: [" + T + "]}\n", "uav.emergency"),
    "velocity steps outlast expected_s": (
        uav(f"{T}, {{action: velocity, steps: [{{north_m_s: 1, duration_s: 8}}], expected_s: 5}}"),
        "more than expected_s",
    ),
    "velocity with no steps": (
        uav(f"{T}, {{action: velocity, steps: [], expected_s: 5}}"),
        "at least 1 item",
    ),
    "velocity floor over ceiling": (
        uav(
            f"{T}, {{action: velocity, steps: [{{duration_s: 1}}], min_altitude_m: 9, max_altitude_m: 8, "
            "expected_s: 5}"
        ),
        "min_altitude_m must be below max_altitude_m",
    ),
    "velocity too fast a climb": (
        uav(f"{T}, {{action: velocity, steps: [{{up_m_s: 9, duration_s: 1}}], expected_s: 5}}"),
        "uav.actions.1.velocity.steps.0.up_m_s",
    ),
    "velocity before takeoff": (
        uav("{action: velocity, steps: [{north_m_s: 1, duration_s: 1}], expected_s: 5}"),
        "takeoff",
    ),
    "bad ugv speed": (
        "version: 1\nugv: {actions: [{action: ugv_drive, speed_m_s: 50, duration_s: 5, expected_s: 5}]}\n",
        "ugv.actions.0.ugv_drive.speed_m_s",
    ),
}


def test_the_shipped_mission_is_the_papers_run():
    m = load_mission(LAND)
    assert [type(a) for a in m.uav.actions] == [Takeoff, Goto, LandOnUgv] and not m.ugv.actions
    goto = m.uav.actions[1]
    assert (goto.north_m, goto.east_m, goto.altitude_m) == (-10.0, 20.0, 7.0)
    assert m.uav.actions[2].timeout_s == pytest.approx(60 * 1.5 + 10)  # the expected time with a margin
    assert m.landing.params().preset == "default"


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_missions_name_the_field(tmp_path, case):
    text, expected = BAD[case]
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(path) in str(err.value) and expected in str(err.value)


def test_trial_rejects_a_bad_mission_without_a_traceback(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(BAD["unknown action"][0])
    proc = run_cli("trial", "--mission", str(path))
    assert (
        proc.returncode == EXIT_BAD_MISSION and "actions.0" in proc.stderr and "Traceback" not in proc.stderr
    )


def test_trial_flies_the_mission_in_lockstep_and_reports_the_truth(tmp_path):
    report, log = tmp_path / "r.json", tmp_path / "flight.csv"
    proc = run_cli(
        "trial", "--mission", str(LAND), "--seed", "3", "--report", str(report), "--log", str(log),
        timeout_s=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["success"] and summary["touchdown_error_m"] < 0.10
    data = json.loads(report.read_text())
    assert data["uav"]["touchdowns"][-1]["on_ugv_deck"]
    assert (tmp_path / "good.yaml").write_text(GOOD) and load_mission(tmp_path / "good.yaml")
    # the flight log: one row per 100 Hz tick of the whole flight, the actions and then the landing's
    # phases in order, the truth beside them
    cols = read_log(log)
    t = np.array(cols["t_s"], dtype=float)
    assert np.all(np.diff(t) >= 0) and np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-3)
    assert np.max(np.diff(t)) < 0.025 and len(t) > 0.98 * (t[-1] - t[0]) / 0.01  # no holes
    phases = [p for p in dict.fromkeys(cols["phase"]) if p != "idle"]
    assert phases == ["takeoff", "goto", "search", "estimate", "follow", "descend", "touchdown", "done"]
    climbing = np.array(cols["phase"]) == "takeoff"
    assert -float(np.array(cols["true_uav_d_m"])[climbing].astype(float).min()) > 6.0  # up to about 7 m
    assert not any(np.array(cols["sp_vn_m_s"])[climbing])  # PX4 flies the takeoff: no setpoints
    going = np.array(cols["phase"]) == "goto"  # the goto's velocity setpoints, towards (-10, 20) m
    sp_n, sp_e = (np.array(cols[c])[going][10:-10].astype(float) for c in ("sp_vn_m_s", "sp_ve_m_s"))
    assert np.median(sp_n) < -0.5 and np.median(sp_e) > 1.0
    reasons = [r for r in cols["transition"] if r]
    assert reasons == [e["reason"] for e in data["lander"]["timeline"]]
    follow = np.array(cols["phase"]) == "follow"
    est_vn = np.array(cols["est_vn_m_s"])[follow].astype(float)
    true_vn = np.array(cols["true_ugv_vn_m_s"])[follow].astype(float)
    assert np.median(np.abs(est_vn - true_vn)) < 0.15


def test_trial_refuses_a_log_in_a_missing_folder(tmp_path):
    proc = run_cli("trial", "--mission", str(LAND), "--log", str(tmp_path / "nowhere" / "f.csv"))
    assert proc.returncode == 2 and "--log" in proc.stderr and "Traceback" not in proc.stderr


def test_read_log_rejects_a_file_that_is_not_a_flight_log(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(FlightLogError, match="not a flight log"):
        read_log(path)


def _mission_with_bad_calibration(tmp_path) -> str:
    cal = tmp_path / "cal.yaml"
    cal.write_text("not a calibration")
    text = LAND.read_text().replace("latency_s: 0.03}", f"latency_s: 0.03, calibration: {cal}}}")
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return str(path)


def test_fly_refuses_a_bad_calibration_file_before_connecting(tmp_path):
    proc = run_cli(
        "fly", "--mission", _mission_with_bad_calibration(tmp_path), "--connection", "udpin://127.0.0.1:9"
    )
    assert proc.returncode == 2 and "cal.yaml" in proc.stderr and "Traceback" not in proc.stderr
    assert "connecting" not in proc.stdout


def test_trial_builds_the_missions_vision_and_refuses_a_bad_calibration_file(tmp_path):
    proc = run_cli("trial", "--mission", _mission_with_bad_calibration(tmp_path))
    assert proc.returncode == 2 and "cal.yaml" in proc.stderr and "Traceback" not in proc.stderr


def test_the_command_lines_overrides_are_checked_as_the_files_values_are():
    m = load_mission(LAND)
    pad = with_links(
        m, "udpin://127.0.0.1:14542", "udpin://0.0.0.0:14600", None, system_id=3, deck_height_m=0
    )
    assert pad.uav.system_id == 3 and pad.ugv.deck_height_m == 0 and pad.ugv.connection.endswith(":14600")
    for bad in (float("nan"), float("inf"), -0.1):
        with pytest.raises(LinkError, match="deck_height_m"):
            with_links(m, None, None, None, deck_height_m=bad)
    with pytest.raises(LinkError, match="both have system id 2"):
        with_links(m, None, None, None, system_id=2)


def test_the_metrics_carry_how_the_run_ended_beside_its_first_touchdown():
    """The benchmark names a failed landing "unsafe" by the truth's outcome (a UAV that touched the
    car's roof gently, then slid off it at speed)."""
    td = {"time_s": 41.7, "on_ugv_deck": True, "footprint_on_deck": True, "rel_speed_m_s": 0.3,
          "tilt_deg": 21.0, "on_deck_after_s": True, "marker_distance_m": 0.035}  # fmt: skip
    uav = {"touchdowns": [td], "outcome": "unsafe", "unsafe_because": ["hit the ground"]}
    report = {"lander": {"land_command_s": 14.0, "timeline": [], "error": "failed: camera"}, "uav": uav}
    m = trial_metrics(report, None)
    assert not m["success"] and m["not_landed_because"] == ["the lander failed"]
    assert m["outcome"] == "unsafe" and m["unsafe_because"] == ["hit the ground"]
