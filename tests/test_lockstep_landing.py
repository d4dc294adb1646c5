"""Landings in lockstep: the app's own actions, the real detector on rendered frames, virtual time.

Ground truth comes from the simulator's report, never from what the lander believes.
"""

from pathlib import Path

import pytest
import yaml

from offboard_lander.mission.schema import load_mission
from offboard_lander.trial import run_trial
from sim_autopilot.fault_spec import Occlusion
from sim_autopilot.world_file import bundled_world, load_world, parse_world

TOUCHDOWN_BOUND_M = 0.10  # the bound for these scenarios
MISSION = Path(__file__).parents[1] / "missions" / "land.yaml"
CAR_MISSION = Path(__file__).parents[1] / "missions" / "land_car.yaml"


def trial(world: str, seed: int, **world_update) -> dict:
    cfg = load_world(bundled_world(world)).model_copy(update={"seed": seed, **world_update})
    return run_trial(cfg, load_mission(MISSION))


@pytest.mark.parametrize("world", ["ugv_0_0", "ugv_0_4"])
def test_lands_on_the_deck(world):
    report = trial(world, seed=3)
    m = report["metrics"]
    assert report["lander"]["error"] is None, report["lander"]["timeline"]
    assert m["success"], report["uav"]["touchdowns"]
    assert m["touchdown_error_m"] < TOUCHDOWN_BOUND_M
    assert m["estimate_converge_s"] < 2.5
    assert report["uav"]["final_armed"] is False  # PX4 finished the landing and disarmed
    phases = [e["phase"] for e in report["lander"]["timeline"]]
    assert phases[:2] == ["estimate", "follow"] and phases[-2:] == ["touchdown", "done"]


def test_tag_hidden_for_2_s_while_descending_is_re_acquired_not_landed_blind():
    clean = trial("ugv_0_4", seed=3)
    descend = next(e["t_s"] for e in clean["lander"]["timeline"] if e["phase"] == "descend")
    hidden = {"type": "occlusion", "when": {"at_s": descend + 2.0}, "duration_s": 2.0, "fraction": 1.0}
    report = trial("ugv_0_4", seed=3, faults=[Occlusion(**hidden)])
    timeline = report["lander"]["timeline"]
    reasons = [e["reason"] for e in timeline]
    assert any(r.startswith("tag lost at") for r in reasons), timeline
    assert any(r.endswith("re-acquired") for r in reasons), timeline
    lost = next(e["t_s"] for e in timeline if e["phase"] == "reacquire")
    assert descend + 2.0 < lost < descend + 4.0
    touchdowns = report["uav"]["touchdowns"]
    assert all(td["time_s"] > descend + 4.0 for td in touchdowns)  # no landing while it could not see
    assert report["metrics"]["success"]


@pytest.mark.parametrize(
    "segment",
    [
        {"type": "constant", "speed_m_s": 10.0, "duration_s": 3600},
        {"type": "turn", "speed_m_s": 5.0, "rate_deg_s": 9.55, "duration_s": 3600},  # a 30 m radius
    ],
    ids=["10 m/s straight", "5 m/s on a 30 m radius"],
)
def test_lands_on_a_car(segment):
    """missions/land_car.yaml on sim_autopilot/worlds/car.yaml: the UAV chases the car from its roof
    and lands back on it, the tracker driven by the car's reported acceleration in the turn."""
    world = yaml.safe_load(bundled_world("car").read_text())
    world["seed"] = 3
    world["ugv"]["motion"]["segments"] = [segment]
    report = run_trial(parse_world(world), load_mission(CAR_MISSION))
    m = report["metrics"]
    assert report["lander"]["error"] is None, report["lander"]["timeline"]
    assert m["success"], (m["not_landed_because"], report["uav"]["touchdowns"])
    assert m["touchdown_error_m"] < TOUCHDOWN_BOUND_M and m["touchdown_rel_speed_m_s"] <= 0.5
    assert report["uav"]["final_armed"] is False
