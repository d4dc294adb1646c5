"""The px4_precland strategy: the mission's choice, the hand-over to PX4's precision landing in
lockstep against the simulator's PX4 (its truth judges the landing), and the pilot winning over it."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import aiotools
import pytest
from sim_helpers import load_script
from test_safety import ScriptedVehicle, guarded

from offboard_lander.actions.px4_precland import Px4Landing, Px4Precland, camera_height_m, deck_offset_m
from offboard_lander.errors import ActionError, LanderError, LinkError, PreflightError, TakenOver
from offboard_lander.landing.core import UgvReport
from offboard_lander.mission.manager import replaced
from offboard_lander.mission.schema import MissionError, parse_mission
from offboard_lander.preflight_check import check_precland_params
from offboard_lander.trial import run_trial
from offboard_lander.vehicle.landing_target import LandingTarget
from offboard_lander.vision.transform import PoseHistory, TagObservation, VehiclePose
from sim_autopilot.world_file import parse_world

compare = load_script("compare_px4_precland")


def _mission(strategy: str, speed_m_s: float = 0.0, **landing):
    data = compare.mission_data(strategy, speed_m_s)
    data["landing"] = {**data["landing"], **landing}
    return parse_mission(data)


@pytest.mark.parametrize("strategy", ["px4_precland", "px4_precland angular"])
def test_px4s_precision_landing_takes_the_descent_once_the_tag_is_acquired(strategy):
    report = run_trial(parse_world(compare.lockstep_world("pad 0 m/s", 2)), _mission(strategy))
    m, lander = report["metrics"], report["lander"]
    assert lander["error"] is None, lander
    assert [e["phase"] for e in lander["timeline"]] == ["estimate"]  # the app's own landing stopped there
    assert report["uav"]["final_armed"] is False  # PX4 landed and disarmed
    # the truth: where PX4 put it down (its landing is PX4's, EKF drift and all: the angular form,
    # through its estimator, lands wider; compare_px4_precland.py measures both)
    assert m["touchdown_error_m"] < (0.3 if strategy == "px4_precland" else 0.5), report["uav"]["touchdowns"]
    if strategy == "px4_precland":
        assert m["success"], report["uav"]["touchdowns"]  # on the pad, gently, level, and still there


def test_a_pilot_taking_over_during_px4s_precision_landing_wins():
    world = compare.lockstep_world("pad 0 m/s", 2)
    # the hand-over about 8 s after the liftoff, the descent from about 10 s: the pilot at 14 s
    world["faults"] = [{"type": "pilot_takeover", "when": {"after_liftoff_s": 14.0}, "mode": "AUTO.LOITER"}]
    report = run_trial(parse_world(world), _mission("px4_precland"))
    assert "from PRECLAND to HOLD" in (report["lander"]["error"] or ""), report["lander"]
    assert report["uav"]["outcome"] == "hovering"  # in the pilot's Hold: the app landed nothing over it
    assert report["uav"]["final_armed"] is True


def test_px4_descending_blind_is_a_failed_landing_not_a_completed_mission():
    """The tag hidden once PX4 has the descent: PX4 loses it, falls back to a plain land where it
    is, the pad driving on: the app sees PX4 descend with no target and ends the landing (its
    emergency lands the UAV clear of the UGV)."""
    world = compare.lockstep_world("pad 0.4 m/s", 2)
    world["faults"] = [
        {"type": "occlusion", "when": {"after_liftoff_s": 10.0}, "duration_s": 200.0, "fraction": 1.0}
    ]
    report = run_trial(parse_world(world), _mission("px4_precland", 0.4))
    assert "with no target sent for 5 s" in (report["lander"]["error"] or ""), report["lander"]
    assert report["uav"]["outcome"] == "landed_on_ground", report["uav"]  # clear of the UGV


def test_the_touchdown_is_judged_by_the_camera_the_deck_carried_on_by_its_velocity():
    ugv = UgvReport(10.0, (9.0, 9.0, 0.0), (0.5, 0.0, 0.0))  # its GPS: metres off; its velocity
    seen = TagObservation(9.0, 16, (-0.4, 0.1, 0.8), (7.0, 7.0, 0.0), 0.3, 40.0)  # 1 s ago, 0.8 m up
    assert deck_offset_m(seen, ugv, 10.0) == pytest.approx(math.hypot(0.1, 0.1))  # the deck drove 0.5 m
    down_s = 0.8 / 0.3  # the rest at PX4's crawl, no longer
    assert deck_offset_m(seen, ugv, 15.0) == pytest.approx(math.hypot(-0.4 + 0.5 * down_s, 0.1))
    assert deck_offset_m(seen, ugv, 21.0) is None  # too old
    assert deck_offset_m(dataclasses.replace(seen, rel_ned_m=(0.0, 0.0, 3.0)), ugv, 10.0) is None  # too high
    assert deck_offset_m(None, ugv, 10.0) is None


def test_a_touchdown_the_camera_puts_off_the_deck_fails_the_landing_and_nothing_flies_off():
    """The same still-pad landing, the deck said to be 5 cm wide: the app's verdict is off the deck;
    the emergency finds the UAV on the ground (nothing to climb off, nothing to move)."""
    mission = _mission("px4_precland")
    mission = mission.model_copy(update={"ugv": mission.ugv.model_copy(update={"deck_radius_m": 0.06})})
    report = run_trial(parse_world(compare.lockstep_world("pad 0 m/s", 2)), mission)
    assert "from the marker's centre: off the deck" in (report["lander"]["error"] or ""), report["lander"]
    assert report["uav"]["outcome"] == "landed_on_deck"  # the truth: it stands where PX4 put it
    assert len(report["uav"]["touchdowns"]) == 1  # no lift-off after the verdict


def test_replace_cannot_change_the_landing_strategy_in_flight():
    running = _mission("offboard")
    with pytest.raises(LanderError, match="strategy"):
        replaced(running, _mission("px4_precland"))
    assert replaced(running, _mission("offboard")).landing.strategy == "offboard"


def test_the_camera_puts_the_uav_over_the_deck_and_gates_another_marker():
    seen = TagObservation(9.0, 16, (0.1, 0.0, 0.6), (5.0, 0.0, 0.0), 0.3, 40.0)
    assert camera_height_m(seen, 0.1, 10.0) == pytest.approx(0.6 - 0.1 - 0.3)  # the crawl since
    assert camera_height_m(dataclasses.replace(seen, rel_ned_m=(0.0, 0.0, 4.0)), 0.1, 9.0) is None
    px4 = Px4Landing(None, None, Px4Precland(), None)
    px4._sighting, px4._deck_vel_ne_m_s = seen, (1.0, 0.0)
    ahead = dataclasses.replace(seen, capture_time_s=10.0, local_ned_m=(6.2, 0.1, 0.0))  # 1 s on, 1 m/s
    beside = dataclasses.replace(ahead, local_ned_m=(5.0, 3.0, 0.0))
    assert px4._on_track(ahead) and not px4._on_track(beside) and px4.gated == 1
    later = dataclasses.replace(beside, capture_time_s=13.5)  # nothing passed for 4.5 s: afresh
    assert px4._on_track(later)


def test_no_landing_target_goes_to_a_vehicle_taken_over():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="PRECLAND")
    sent: list[LandingTarget] = []

    async def send(target):
        sent.append(target)

    v.send_landing_target = send
    g = guarded(v, "PRECLAND")
    target = LandingTarget(1, 16, 1, 0.0, 0.0, 5.0, 0.1, 0.1, 1.0, 2.0, 0.0, 1)

    async def main():
        with aiotools.VirtualClock().patch_loop():
            await g.send_landing_target(target)
            v.mode = "HOLD"  # the pilot
            g.state()
            with pytest.raises(TakenOver):
                await g.send_landing_target(target)

    asyncio.run(main())
    assert sent == [target]


@pytest.mark.parametrize(
    ("landing", "says"),
    [
        ({"strategy": "px4_precland", "px4_params": {"MPC_XY_P": 1.0}}, "not a precision landing's"),
        ({"strategy": "px4_precland", "px4_params": {"PLD_MAX_SRCH": 2.5}}, "integer parameter"),
        ({"strategy": "offboard", "px4_params": {"PLD_HACC_RAD": 0.5}}, "px4_precland only"),
        ({"strategy": "offboard", "target_form": "angular"}, "px4_precland only"),
        ({"strategy": "px4_land"}, "landing.strategy"),
        ({"strategy": "px4_precland", "target_form": "polar"}, "landing.target_form"),
        ({"strategy": "px4_precland", "px4_params": {"LTEST_SENS_ROT": 0}}, "after PX4 reboots"),
        (
            {"strategy": "px4_precland", "target_form": "angular", "px4_params": {"LTEST_SCALE_X": 1.2}},
            "as it is, not LTEST_SCALE_X",
        ),
    ],
)
def test_a_wrong_landing_strategy_is_a_clear_mission_error(landing, says):
    data = compare.mission_data("offboard", 0.0)
    data["landing"] = {"preset": "default", **landing}
    with pytest.raises(MissionError, match=says):
        parse_mission(data)


class Params:
    name = "uav"

    def __init__(self, has: dict[str, float], keeps: dict[str, float] | None = None):
        self.values, self.keeps, self.calls = dict(has), keeps or {}, []

    async def get_param(self, name, integer):
        self.calls.append(("get", name, integer))
        return self.values.get(name)

    async def set_param(self, name, value, integer):
        self.calls.append(("set", name, value, integer))
        self.values[name] = self.keeps.get(name, value)


def _check(uav: Params, set_params: bool, **landing) -> None:
    asyncio.run(
        check_precland_params(uav, _mission("px4_precland", 0.4, **landing), set_params, lambda s: None)
    )


ESTIMATOR = {"LTEST_SENS_ROT": 2, "LTEST_SCALE_X": 1.0, "LTEST_SCALE_Y": 1.0, "LTEST_SENS_POS_X": 0.0,
             "LTEST_SENS_POS_Y": 0.0, "LTEST_SENS_POS_Z": 0.0, "LTEST_MODE": 0}  # fmt: skip


def test_the_missions_px4_params_are_set_with_set_params_and_read_back():
    uav = Params({"PLD_HACC_RAD": 0.2, "PLD_MAX_SRCH": 3})
    _check(uav, True, px4_params={"PLD_HACC_RAD": 0.5, "PLD_MAX_SRCH": 1})
    assert uav.values == {"PLD_HACC_RAD": 0.5, "PLD_MAX_SRCH": 1}
    assert ("set", "PLD_MAX_SRCH", 1, True) in uav.calls and ("set", "PLD_HACC_RAD", 0.5, False) in uav.calls
    with pytest.raises(PreflightError, match=r"PX4 keeps 0\.3"):
        _check(Params({"PLD_HACC_RAD": 0.2}, {"PLD_HACC_RAD": 0.3}), True, px4_params={"PLD_HACC_RAD": 0.5})
    with pytest.raises(PreflightError, match="no PLD_HACC_RAD"):
        _check(Params({}), True, px4_params={"PLD_HACC_RAD": 0.5})


def test_without_set_params_nothing_is_written_and_a_difference_stops_the_flight():
    uav = Params({"PLD_HACC_RAD": 0.2})
    with pytest.raises(PreflightError, match=r"PLD_HACC_RAD is 0\.2, the mission asks 0\.5.*--set-params"):
        _check(uav, False, px4_params={"PLD_HACC_RAD": 0.5})
    assert not [c for c in uav.calls if c[0] == "set"]
    _check(Params({"PLD_HACC_RAD": 0.5}), False, px4_params={"PLD_HACC_RAD": 0.5})  # as asked: flies


@pytest.mark.parametrize(
    ("has", "says"),
    [
        ({}, "no landing_target_estimator"),
        ({**ESTIMATOR, "LTEST_SENS_ROT": 0}, "LTEST_SENS_ROT is 0"),
        ({**ESTIMATOR, "LTEST_SCALE_X": 1.2}, "LTEST_SCALE_X is 1.2"),
        ({**ESTIMATOR, "LTEST_MODE": 1}, "static target"),
    ],
)
def test_the_angular_form_needs_px4s_estimator_as_it_is_encoded_for(has, says):
    with pytest.raises(PreflightError, match=says):
        _check(Params(has), True, target_form="angular")
    _check(Params(ESTIMATOR), False, target_form="angular")  # as encoded for: flies


def test_landing_targets_that_fail_to_go_out_end_the_landing_only_after_an_outage():
    class Clock:
        t = 0.0

        def now(self):
            return self.t

    class Refusing:
        async def send_landing_target(self, target):
            raise LinkError("uav: LANDING_TARGET not sent (CONNECTION_ERROR)")

    clock, poses = Clock(), PoseHistory()
    poses.add(VehiclePose(0.0, 0.0, 0.0, 0.0, (0.0, 0.0, -5.0)))
    px4 = Px4Landing(Refusing(), clock, Px4Precland(), poses)
    px4.handed_over_s = 0.0
    obs = TagObservation(0.0, 16, (0.1, 0.0, 5.0), (0.1, 0.0, 0.0), 0.3, 40.0)

    async def main():
        for t in (0.0, 1.0, 2.0):  # ridden out: PX4 holds a target for PLD_BTOUT
            clock.t = t
            await px4.send(obs)
        clock.t = 2.5
        with pytest.raises(ActionError, match="not sent for 2 s"):
            await px4.send(obs)

    asyncio.run(main())
    assert px4.sent == 0
