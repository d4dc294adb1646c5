"""The MissionManager in lockstep: actions in order, failures, and the online commands (pause/resume,
replace, emergency land), with the truth from the simulated world. And the command channel's parser."""

from __future__ import annotations

import asyncio
import json

import aiotools
import pytest

from offboard_lander.actions.flight import banded_vd
from offboard_lander.mission.commands import CommandServer, handle, send_command
from offboard_lander.mission.manager import MissionManager, Outcome, Vision
from offboard_lander.mission.schema import parse_mission
from offboard_lander.trial import lockstep
from sim_autopilot.inprocess import SimVehicle
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world

TAKEOFF = {"action": "takeoff", "altitude_m": 5.0, "expected_s": 20}


def mission(*uav, ugv=(), **extra):
    return parse_mission(
        {"version": 1, "uav": {"actions": list(uav)}, "ugv": {"actions": list(ugv)}, **extra}
    )


def run_lockstep(world_data: dict, body):
    """Run ``body(ls)`` in virtual time against a fresh world; its result."""
    world = World(parse_world(world_data))

    async def main():
        with aiotools.VirtualClock().patch_loop():
            async with lockstep(world, mission(TAKEOFF)) as ls:  # the default camera and marker
                return await body(ls)

    return asyncio.run(main()), world


def manager_for(ls, m, **kw) -> MissionManager:
    return MissionManager(m, ls.vehicles, ls.clock, Vision(ls.camera, ls.vision), **kw)


def test_actions_run_in_order_both_robots_at_once():
    m = mission(
        TAKEOFF,
        {"action": "goto", "north_m": 4.0, "east_m": -3.0, "altitude_m": 5.0, "expected_s": 15},
        {"action": "hold", "duration_s": 2.0, "expected_s": 2},
        {"action": "land", "expected_s": 20},
        ugv=[{"action": "ugv_goto", "north_m": 6.0, "east_m": 0.0, "speed_m_s": 1.0, "expected_s": 20}],
    )

    async def body(ls):
        return await manager_for(ls, m).run()

    result, world = run_lockstep(
        {"ugv": {"motion": None}, "uav": {"start": {"on_ugv": False, "north_m": -3}}}, body
    )
    assert result.outcome is Outcome.COMPLETED, result.reason
    uav_done = [d for d in result.done if d.startswith("uav")]
    assert uav_done == ["uav: takeoff", "uav: goto", "uav: hold", "uav: land"]
    assert "ugv: ugv_goto" in result.done
    assert world.ugv_body.north_m == pytest.approx(6.0, abs=0.6)  # the truth: the UGV drove there
    touchdown = world.recorder.touchdowns[-1]
    assert not world.uav.armed and abs(world.uav_body.truth.pos_ned_m[0] - (-3 + 4)) < 1.0, touchdown


def test_velocity_steps_fly_each_setpoint_and_stop_descending_at_the_floor():
    steps = [
        {"north_m_s": 0.5, "duration_s": 6},  # 3 m north
        {"east_m_s": -0.5, "up_m_s": -1.0, "duration_s": 6},  # 3 m west; 6 m down, but stops at 2 m
    ]
    m = mission(TAKEOFF, {"action": "velocity", "steps": steps, "min_altitude_m": 2.0, "expected_s": 12})
    modes, start = set(), []

    async def body(ls):
        def on_state(doing, uav, ugv, sp):
            modes.add((doing, uav.flight_mode))
            if doing == "velocity" and not start:
                start.append(ls.world.uav_body.truth.pos_ned_m.copy())

        return await manager_for(ls, m, on_state=on_state).run(), ls.world

    exact = {"start": {"on_ugv": False}, "estimator_error": {"enabled": False}}  # the floor is the estimate's
    (result, world), _ = run_lockstep({"ugv": {"motion": None}, "uav": exact}, body)
    assert result.outcome is Outcome.COMPLETED, result.reason
    n, e, _ = world.uav_body.truth.pos_ned_m - start[0]
    assert n == pytest.approx(3.0, abs=0.6) and e == pytest.approx(-3.0, abs=0.6)  # the truth flew the steps
    assert 1.8 < -world.uav_body.truth.pos_ned_m[2] < 2.6  # slowed down to the floor (asked: 6 m down)
    assert world.uav.armed and world.uav.nav_mode.name == "HOLD"  # and ends in Hold
    assert ("velocity", "OFFBOARD") in modes


def test_banded_vd_keeps_a_velocity_step_between_its_floor_and_ceiling():
    assert banded_vd(0.5, 10.0, 2.0, 30.0) == 0.5  # well inside: as asked
    assert banded_vd(1.0, 2.3, 2.0, 30.0) == pytest.approx(0.3)  # near the floor: slowed to 1/s x 0.3 m
    assert banded_vd(1.0, 1.5, 2.0, 30.0) == pytest.approx(-0.5)  # below it: back up
    assert banded_vd(0.0, 0.0, 2.0, 30.0) == pytest.approx(-1.0)  # ... at most 1 m/s
    assert banded_vd(-3.0, 29.5, 2.0, 30.0) == pytest.approx(-0.5)  # near the ceiling
    assert banded_vd(0.0, 31.0, 2.0, 30.0) == pytest.approx(1.0)  # above it: back down
    assert banded_vd(-2.0, 31.0, 2.0, 30.0) == pytest.approx(1.0)  # whatever the step asks


def test_velocity_steps_on_the_ground_fail_and_nothing_takes_off():
    m = mission(
        TAKEOFF,
        {"action": "land", "expected_s": 20},
        {"action": "velocity", "steps": [{"up_m_s": 1.0, "duration_s": 5}], "expected_s": 5},
    )

    async def body(ls):
        return await manager_for(ls, m).run(), ls.world

    (result, world), _ = run_lockstep({"ugv": {"motion": None}, "uav": {"start": {"on_ugv": False}}}, body)
    assert result.outcome is Outcome.FAILED and "need the vehicle in the air" in result.reason
    assert len(world.recorder.liftoffs_s) == 1  # the takeoff's only
    assert -world.uav_body.truth.pos_ned_m[2] < 0.1


def test_an_action_that_times_out_fails_the_run_and_the_emergency_lands():
    m = mission(TAKEOFF, {"action": "hold", "duration_s": 60, "expected_s": 1})  # timeout 11.5 s

    async def body(ls):
        return await manager_for(ls, m).run()

    result, world = run_lockstep({"ugv": {"motion": None}}, body)
    assert result.outcome is Outcome.FAILED and "hold took longer than its timeout" in result.reason
    assert world.recorder.touchdowns and not world.uav.armed  # held, then landed


def test_pause_resume_replace_and_emergency_land_commands():
    m = mission(
        TAKEOFF, {"action": "goto", "north_m": 30.0, "east_m": 0.0, "altitude_m": 5.0, "expected_s": 30}
    )
    new = mission(
        TAKEOFF,  # a mission file of its own: its takeoff is skipped, the UAV is in the air already
        {"action": "goto", "north_m": 0.0, "east_m": 8.0, "altitude_m": 5.0, "expected_s": 30},
        {"action": "hold", "duration_s": 60, "expected_s": 60},
    )
    seen: dict = {}

    async def body(ls):
        manager = manager_for(ls, m)
        run = asyncio.create_task(manager.run())
        uav, clock = ls.vehicles["uav"], ls.clock
        while not (uav.state().pos_ned_m[0] > 5.0):  # on its way north
            await clock.sleep_until(clock.now() + 0.1)
        seen["pause"] = manager.command("pause")
        await clock.sleep_until(clock.now() + 6.0)  # PX4's Hold brakes and settles
        seen["paused_at"] = uav.state().pos_ned_m
        seen["paused_mode"] = uav.state().flight_mode
        await clock.sleep_until(clock.now() + 3.0)
        seen["still_at"] = uav.state().pos_ned_m
        with pytest.raises(Exception, match="already paused"):
            manager.command("pause")
        seen["resume"] = manager.command("resume")
        await clock.sleep_until(clock.now() + 3.0)
        seen["resumed_at"] = uav.state().pos_ned_m
        seen["replace"] = manager.command("replace", new)
        while not (abs(uav.state().pos_ned_m[1] - 8.0) < 0.5 and abs(uav.state().vel_ned_m_s[1]) < 0.2):
            await clock.sleep_until(clock.now() + 0.1)
        seen["land"] = manager.command("land")
        return await run

    result, world = run_lockstep({"ugv": {"motion": None}}, body)
    assert "paused" in seen["pause"] and seen["paused_mode"] == "HOLD"
    assert abs(seen["still_at"][0] - seen["paused_at"][0]) < 0.5  # holding, not flying on
    assert seen["resumed_at"][0] > seen["still_at"][0] + 2.0  # the goto runs again after resume
    assert "replaced" in seen["replace"]
    assert result.outcome is Outcome.ABORTED and "emergency land" in result.reason
    # the first goto was replaced; the replacement's takeoff was skipped (in the air), its goto flown
    # until the emergency land interrupted it
    assert result.done == ["uav: takeoff", "uav: takeoff"]
    assert not world.uav.armed and abs(world.uav_body.truth.pos_ned_m[1] - 8.0) < 1.0  # landed there


def test_replace_gives_new_actions_to_a_robot_whose_own_list_had_finished():
    m = mission(
        TAKEOFF,
        {"action": "hold", "duration_s": 60, "expected_s": 60},
        ugv=[{"action": "ugv_drive", "speed_m_s": 0.5, "heading_deg": 0, "duration_s": 2, "expected_s": 2}],
    )
    new = mission(
        TAKEOFF,  # skipped: in the air already
        {"action": "land", "expected_s": 20},
        ugv=[{"action": "ugv_goto", "north_m": 5.0, "east_m": 3.0, "speed_m_s": 1.0, "expected_s": 20}],
    )

    async def body(ls):
        manager = manager_for(ls, m)
        run = asyncio.create_task(manager.run())
        clock = ls.clock
        while "ugv: ugv_drive" not in manager.result.done:  # the UGV's own list is done
            await clock.sleep_until(clock.now() + 0.1)
        await clock.sleep_until(clock.now() + 2.0)
        manager.command("replace", new)
        return await run

    result, world = run_lockstep(
        {"ugv": {"motion": None}, "uav": {"start": {"on_ugv": False, "north_m": -3}}}, body
    )
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert "ugv: ugv_goto" in result.done and "uav: land" in result.done
    assert world.ugv_body.north_m == pytest.approx(5.0, abs=0.6)  # the truth: it drove there
    assert world.ugv_body.east_m == pytest.approx(3.0, abs=0.6)
    assert not world.uav.armed


def test_the_command_parser_refuses_malformed_requests_and_changes_nothing(tmp_path):
    calls = []

    class Spy:
        def command(self, name, mission=None):
            calls.append((name, mission))
            return "ok"

        def status(self):
            return "running"

    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nuav: {actions: [{action: warp, expected_s: 1}]}\n")
    cases = {
        b"not json\n": "not a JSON object",
        b'{"command": "self-destruct"}\n': "command",
        b'{"command": "abort", "extra": 1}\n': "extra",
        b'{"command": "replace"}\n': "needs a mission",
        json.dumps({"command": "replace", "mission": str(bad)}).encode(): "warp",
        json.dumps({"command": "replace", "mission": str(tmp_path / "none.yaml")}).encode(): "cannot read",
    }
    for line, expected in cases.items():
        reply = handle(Spy(), line)
        assert reply["ok"] is False and expected in reply["error"], (line, reply)
    assert calls == []  # nothing reached the manager
    assert handle(Spy(), b'{"command": "pause"}') == {"ok": True, "reply": "ok"}
    assert handle(Spy(), b'{"command": "status"}') == {"ok": True, "reply": "running"}


async def test_the_command_channel_listens_on_loopback_and_replies_per_line():
    class Spy:
        def command(self, name, mission=None):
            return f"did {name}"

        def status(self):
            return "running"

    async with CommandServer(Spy(), 0) as server:
        assert server._server.sockets[0].getsockname()[0] == "127.0.0.1"
        assert await send_command(server.port, {"command": "abort"}) == {"ok": True, "reply": "did abort"}
        assert (await send_command(server.port, {"command": 3}))["ok"] is False


def test_a_takeoff_px4_ends_below_the_altitude_climbs_the_rest(monkeypatch):
    """PX4's navigator can take off to its MIS_TAKEOFF_ALT of before the app set it (PX4 SITL held
    at its default 2.5 m, the set acknowledged and read back): the rest is climbed by PX4's
    reposition, and the action ends at the altitude asked for (the truth's height)."""

    def stale_takeoff(self, altitude_m):  # the navigator's copy of the parameter: PX4's default
        return self._command(self.model.takeoff)

    monkeypatch.setattr(SimVehicle, "takeoff", stale_takeoff)
    m = mission(
        {"action": "takeoff", "altitude_m": 7.0, "expected_s": 25},
        {"action": "hold", "duration_s": 1.0, "expected_s": 1},
    )

    async def body(ls):
        return await manager_for(ls, m).run()

    result, world = run_lockstep({"ugv": {"motion": None}, "uav": {"start": {"on_ugv": False}}}, body)
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert world.uav.params["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)  # it did take off to 2.5 m
    assert -world.uav_body.truth.pos_ned_m[2] > 6.2  # the truth, above the ground it started on
