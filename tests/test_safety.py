"""Safety rules of the flight path, in virtual time: the pilot always wins (a mode change by anyone
else ends the run and the app sends that vehicle nothing more), the emergency runs every step
whatever the one before did and treats the UAV first, a second Ctrl-C cannot cut it short, it never
holds on a deck, and ``replace`` applies or refuses what it cannot change in flight, by name.

The emergency's rules are checked against scripted vehicles (what PX4 accepts or refuses is set
per test); the takeover and the interrupts against the simulated world in lockstep, whose truth
(mode, armed, position) is what the assertions read."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import aiotools
import pytest
import yaml
from test_mission_manager import TAKEOFF, manager_for, mission, run_lockstep

from offboard_lander.actions.common import OFFBOARD_START_TRIES, start_offboard
from offboard_lander.clock import LoopClock
from offboard_lander.errors import CommandRefused, LanderError, LinkError, ModeNotSeen, TakenOver
from offboard_lander.interrupts import Interrupts
from offboard_lander.landing.core import Phase
from offboard_lander.mission.emergency import Report, make_uav_safe, stop_ugv
from offboard_lander.mission.manager import Outcome
from offboard_lander.mission.schema import parse_mission
from offboard_lander.vehicle.authority import (
    MODE_REPORT_SKEW_S,
    MODE_SETTLE_MAX_S,
    ON_GROUND_GRACE_S,
    GuardedVehicle,
)
from offboard_lander.vehicle.geo import global_from_local, local_ned_m
from offboard_lander.vehicle.interface import GeoPosition, VehicleState
from sim_autopilot.modes import FlightMode

HERE = GeoPosition(47.3977, 8.5456, 488.0)
MISSION = Path(__file__).parents[1] / "missions" / "land.yaml"
GOTO_FAR = {"action": "goto", "north_m": 40.0, "east_m": 0.0, "altitude_m": 5.0, "expected_s": 30}


class ScriptedVehicle:
    """A vehicle whose answers a test sets: every call lands in the shared ``log`` in order."""

    def __init__(self, name: str, log: list[str], *, mode: str = "OFFBOARD", armed: bool = True,
                 in_air: bool = True, landed_state: str = "IN_AIR", refuse: tuple = (),
                 vz_m_s: float = 0.0, unanswered: tuple = (), deaf: tuple = ()):  # fmt: skip
        self.name, self.log, self.refuse, self.vz_m_s, self.t_s = name, log, refuse, vz_m_s, 0.0
        self.mode, self.armed, self.in_air, self.landed_state = mode, armed, in_air, landed_state
        self.unanswered, self.deaf = unanswered, deaf
        self.failsafe = False  # CURRENT_MODE: a failsafe flies another mode than the intended one
        self.heartbeat: tuple[bool, str] | None = None  # the last HEARTBEAT's (armed, mode)
        self.mode_t_s: float | None = None  # when the mode was heard (None: with the state, at t_s)
        self.pos_ned_m = (0.0, 0.0, -5.0)
        self.last_velocity_ned_m_s = None

    def state(self) -> VehicleState:
        here = global_from_local(HERE, *self.pos_ned_m)
        return VehicleState(
            self.t_s, self.pos_ned_m, (0.0, 0.0, self.vz_m_s), 0.0, 0.0, 0.3, here, HERE, HERE,
            self.armed, self.in_air, self.landed_state, self.mode, failsafe=self.failsafe,
            heartbeat=self.heartbeat, mode_t_s=self.mode_t_s,
        )  # fmt: skip

    async def _do(self, what: str, mode: str | None = None) -> None:
        self.log.append(f"{self.name} {what}")
        if what in self.deaf:  # never heard
            raise LinkError(f"{self.name}: no answer to {what}")
        if what in self.refuse:
            raise CommandRefused(f"{self.name}: {what} refused (DENIED)")
        if mode is not None:
            self.mode = mode

    async def goto_location(self, target: GeoPosition):
        await self._do("goto", "HOLD")
        self.pos_ned_m = local_ned_m(HERE, target.lat_deg, target.lon_deg, target.alt_amsl_m)
        if "goto" in self.unanswered:  # obeyed, its acknowledgement lost
            raise LinkError(f"{self.name}: no answer to goto")

    async def arm(self):
        await self._do("arm")
        self.armed = True

    async def disarm(self):
        await self._do("disarm")
        self.armed = False

    async def hold(self):
        await self._do("hold", "HOLD")

    async def takeoff(self, altitude_m):
        await self._do("takeoff")

    async def land(self):
        await self._do("land", "LAND")

    async def return_to_launch(self):
        await self._do("return", "RETURN_TO_LAUNCH")

    async def start_offboard(self):
        await self._do("offboard start", "OFFBOARD")

    async def stop_offboard(self):
        await self._do("offboard stop", "HOLD")

    async def set_velocity_ned(self, vel, yaw_rad):
        self.log.append(f"{self.name} setpoint {tuple(vel)}")

    async def set_position_ned(self, pos, yaw_rad):
        self.log.append(f"{self.name} position setpoint {tuple(round(x, 2) for x in pos)}")

    def last_status_text(self, since_s):
        return None


def guarded(v: ScriptedVehicle, commanded_mode: str | None = "OFFBOARD") -> GuardedVehicle:
    """The vehicle as the manager holds it, the app in command in ``commanded_mode``."""
    g = GuardedVehicle(v)
    if commanded_mode is not None:
        g._allowed = frozenset({commanded_mode})
    return g


def emergency(uav: GuardedVehicle, ugv: GuardedVehicle | None = None, **kw) -> tuple[bool, Report]:
    async def main():
        with aiotools.VirtualClock().patch_loop():
            report = Report()
            landing = await make_uav_safe(uav, LoopClock(), report, **kw)
            await stop_ugv(ugv, report)
            return landing, report

    return asyncio.run(main())


# -- the emergency's steps -----------------------------------------------------------------------------
def test_a_refused_hold_still_gets_a_zero_setpoint_first_and_the_land_after():
    log: list[str] = []
    landing, report = emergency(guarded(ScriptedVehicle("uav", log, refuse=("hold",))))
    assert log == ["uav setpoint (0.0, 0.0, 0.0)", "uav hold", "uav land"]
    assert landing and "uav hold failed" in " ".join(report) and report[-1] == "uav land accepted"


def test_a_refused_land_falls_back_to_return_and_both_refused_is_said():
    log: list[str] = []
    landing, _ = emergency(guarded(ScriptedVehicle("uav", log, refuse=("land",))))
    assert landing and log[-2:] == ["uav land", "uav return"]
    log.clear()
    landing, report = emergency(guarded(ScriptedVehicle("uav", log, refuse=("land", "return"))))
    assert not landing and "refused both Land and Return" in report[-1]


def test_the_uav_is_made_safe_before_the_ugv_is_stopped():
    log: list[str] = []
    uav = guarded(ScriptedVehicle("uav", log))
    ugv = guarded(ScriptedVehicle("ugv", log))
    emergency(uav, ugv)
    assert [line.split()[0] for line in log] == ["uav"] * 3 + ["ugv"] * 2, log
    assert log[-1] == "ugv hold"


def test_armed_on_the_ground_lands_and_the_emergency_never_disarms_off_the_deck():
    log: list[str] = []  # a failure between the arm and the climb: PX4 must not finish the takeoff
    grounded = ScriptedVehicle("uav", log, mode="TAKEOFF", in_air=False, landed_state="ON_GROUND")
    landing, _ = emergency(guarded(grounded, "TAKEOFF"))
    assert log == ["uav land"] and landing  # PX4 lands (and disarms) where it stands
    # PX4's land detector can say landed while it hovers: a disarm would drop it
    log.clear()
    false_landed = ScriptedVehicle("uav", log, mode="OFFBOARD", in_air=False, landed_state="ON_GROUND")
    landing, _ = emergency(guarded(false_landed, "OFFBOARD"))
    assert "uav disarm" not in log and log == ["uav land"], log


def test_on_the_deck_the_emergency_is_disarm_or_nothing_never_hold():
    log: list[str] = []
    on_deck = ScriptedVehicle("uav", log, mode="LAND", refuse=("disarm",))  # PX4: not landed yet
    _, report = emergency(guarded(on_deck, "LAND"), on_deck=True)
    assert log == ["uav disarm"], log  # no hold, no setpoint, no second land
    assert "never Hold on the deck" in report[-1]


def test_the_last_centimetres_land_at_once_without_a_hold():
    log: list[str] = []
    emergency(guarded(ScriptedVehicle("uav", log)), land_now=True)
    assert log == ["uav land"]


def test_a_vehicle_taken_over_gets_nothing_at_all():
    log: list[str] = []
    uav = guarded(ScriptedVehicle("uav", log))
    uav.inner.mode = "POSCTL"  # the pilot's RC switch
    uav.state()
    assert uav.taken_over is not None and uav.taken_over.mode == "POSCTL"
    landing, report = emergency(uav)
    assert log == [] and not landing and "nothing sent" in report[0]
    with pytest.raises(LanderError, match="taken over"):
        asyncio.run(uav.set_velocity_ned((1.0, 0.0, 0.0), 0.0))
    assert log == []


def test_the_apps_own_mode_changes_are_not_takeovers_and_a_refusal_changes_nothing():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD", refuse=("offboard start",))
    g = guarded(v, "HOLD")
    with pytest.raises(CommandRefused):
        asyncio.run(g.start_offboard())
    v.mode = "LAND"  # nobody asked for it
    g.state()
    assert g.taken_over is not None and g.taken_over.expected == ("HOLD",)
    v2 = ScriptedVehicle("uav", log, mode="HOLD", armed=False, in_air=False, landed_state="ON_GROUND")
    g2 = GuardedVehicle(v2)
    asyncio.run(g2.arm())
    v2.armed, v2.in_air, v2.landed_state = True, True, "IN_AIR"
    g2.state()
    asyncio.run(g2.land())
    v2.mode, v2.in_air, v2.landed_state = "LAND", False, "ON_GROUND"  # landed
    g2.state()
    v2.mode = "HOLD"  # PX4's own switch on disarm, shown at once on CURRENT_MODE ...
    v2.t_s = 0.9
    g2.state()
    assert ON_GROUND_GRACE_S - 0.6 > 2.5  # the disarm's 1 Hz heartbeat and the next lost, on a lossy link
    v2.t_s = ON_GROUND_GRACE_S - 0.6  # ... while the disarm shows at the next heartbeat: here the
    g2.state()  # third, two were lost
    v2.armed, v2.t_s = False, ON_GROUND_GRACE_S - 0.5
    g2.state()
    assert g2.taken_over is None and not g2.in_command


def test_a_mode_change_on_the_ground_that_no_disarm_explains_is_a_takeover():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD", armed=False, in_air=False, landed_state="ON_GROUND")
    g = GuardedVehicle(v)
    asyncio.run(g.arm())
    v.armed = True
    g.state()
    v.mode = "POSCTL"  # the pilot, before the app's takeoff
    g.state()
    with pytest.raises(LanderError, match="taken over"):  # the app's takeoff would override the pilot
        asyncio.run(g.takeoff(5.0))
    assert log == ["uav arm"]
    v2 = ScriptedVehicle("uav", log, mode="HOLD", armed=False, in_air=False, landed_state="ON_GROUND")
    g2 = GuardedVehicle(v2)
    asyncio.run(g2.arm())
    v2.armed = True
    g2.state()
    v2.mode = "POSCTL"
    g2.state()
    v2.t_s = ON_GROUND_GRACE_S - 0.1
    g2.state()
    assert g2.taken_over is None  # a moment for a disarm to explain it (three heartbeats) ...
    v2.t_s = ON_GROUND_GRACE_S + 0.1
    g2.state()
    assert g2.taken_over is not None and g2.taken_over.mode == "POSCTL"  # ... and none came


def test_on_the_ground_a_heartbeat_showing_it_armed_in_the_pilots_mode_is_a_takeover_at_once():
    """CURRENT_MODE shows a mode the app did not ask for while PX4 reports the vehicle on the ground:
    PX4's own switch on a disarm not yet shown, or the pilot's. One HEARTBEAT tells them apart (the
    armed bit and the mode of one vehicle_status; PX4 switches only once disarmed)."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="LAND", in_air=False, landed_state="ON_GROUND")
    g = guarded(v, "LAND")
    v.mode, v.heartbeat = "POSCTL", (True, "LAND")  # CURRENT_MODE first; the heartbeat before it
    g.state()
    assert g.taken_over is None  # a disarm may explain it yet
    v.t_s, v.heartbeat = 1.0, (True, "POSCTL")  # the next heartbeat: still armed, in the pilot's mode
    g.state()
    assert g.taken_over is not None and g.taken_over.mode == "POSCTL"  # well inside the grace
    v2 = ScriptedVehicle("uav", log, mode="LAND", in_air=False, landed_state="ON_GROUND")
    g2 = guarded(v2, "LAND")
    v2.mode, v2.heartbeat = "HOLD", (True, "LAND")
    g2.state()
    v2.t_s, v2.armed, v2.heartbeat = 1.0, False, (False, "HOLD")  # PX4's own switch, with its disarm
    g2.state()
    assert g2.taken_over is None and not g2.in_command


def test_in_command_from_the_arms_ack_though_the_heartbeat_shows_it_a_second_later():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD", armed=False, in_air=False, landed_state="ON_GROUND")
    g = GuardedVehicle(v)
    asyncio.run(g.arm())  # acknowledged; MAVSDK still says disarmed until the next HEARTBEAT
    g.state()
    asyncio.run(g.takeoff(5.0))
    g.state()
    v.armed, v.in_air, v.landed_state, v.mode = True, True, "IN_AIR", "TAKEOFF"
    g.state()
    v.mode = "POSCTL"  # the pilot's switch during the climb
    g.state()
    assert (
        g.taken_over is not None and g.taken_over.mode == "POSCTL" and g.taken_over.expected == ("TAKEOFF",)
    )


def test_a_lost_acknowledgement_keeps_both_modes_the_apps():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="OFFBOARD")
    g = guarded(v, "OFFBOARD")

    async def unanswered():
        log.append("uav hold")
        v.mode = "HOLD"  # PX4 obeyed; its acknowledgement was lost
        raise LinkError("uav: no answer to hold within 10 s")

    v.hold = unanswered
    with pytest.raises(LinkError):
        asyncio.run(g.hold())
    g.state()
    assert g.taken_over is None and g.in_command
    v.mode = "OFFBOARD"  # ... or it never heard the hold: the old mode, reported well after, is the app's
    v.t_s = 5.0
    g.state()
    assert g.taken_over is None and g.in_command


def test_an_acknowledged_offboard_start_never_shown_still_makes_a_switch_back_a_takeover():
    """PX4 acknowledged the start, but no report showed OFFBOARD in time (ModeNotSeen): obeyed all the
    same, so a Hold reported well after it is someone else's."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD")
    g = guarded(v, "HOLD")

    async def acknowledged_not_seen():
        log.append("uav offboard start")
        raise ModeNotSeen("uav: offboard start: still HOLD after 3 s, not OFFBOARD")

    v.start_offboard = acknowledged_not_seen
    with pytest.raises(ModeNotSeen):
        asyncio.run(g.start_offboard())
    v.t_s = 3.6
    g.state()
    assert g.taken_over is not None and g.taken_over.mode == "HOLD"


def test_a_refused_command_leaves_the_judgement_of_the_one_before_as_it_was():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="OFFBOARD", refuse=("offboard start",))
    v.t_s = 10.0
    g = guarded(v, "OFFBOARD")
    asyncio.run(g.stop_offboard())  # acknowledged at 10.0: HOLD
    v.t_s = 10.1
    with pytest.raises(CommandRefused):
        asyncio.run(g.start_offboard())
    v.t_s, v.mode = 10.7, "OFFBOARD"  # a ground station's OFFBOARD, reported well after the stop
    g.state()
    assert g.taken_over is not None and g.taken_over.mode == "OFFBOARD"


def test_a_failsafe_hold_is_a_takeover_though_the_apps_own_unanswered_goto_leads_to_hold():
    """The link lost both ways: the emergency's reposition goes unanswered (it may have been obeyed,
    so HOLD stays the app's), and PX4's offboard-loss failsafe flies Hold. Only CURRENT_MODE's
    intended mode (OFFBOARD, not HOLD) tells them apart: with it, the second reposition is never sent."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="OFFBOARD", deaf=("goto",))
    g = guarded(v, "OFFBOARD")
    with pytest.raises(LinkError):
        asyncio.run(g.goto_location(HERE))
    v.mode = "HOLD"
    g.state()
    assert g.taken_over is None  # the app's own reposition, perhaps
    v.failsafe = True  # the link is back: PX4's HOLD, its intention OFFBOARD: a failsafe flies it
    g.state()
    assert g.taken_over is not None and "failsafe" in g.taken_over.mode
    with pytest.raises(TakenOver):
        asyncio.run(g.goto_location(HERE))
    assert log == ["uav goto"]


def test_a_hold_heard_late_between_the_apps_own_stop_and_restart_of_offboard_is_not_a_takeover():
    """The goto ends in Hold and the landing restarts OFFBOARD 3 ms later; the report of that Hold,
    sent before the restart's acknowledgement, is heard after it. Only a report heard well after the
    restart counts: then a Hold is the pilot's."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="OFFBOARD")
    v.t_s = v.mode_t_s = 10.0
    g = guarded(v, "OFFBOARD")
    asyncio.run(g.stop_offboard())
    v.mode = "OFFBOARD"  # the goto's OFFBOARD, still the latest report heard
    asyncio.run(g.start_offboard())
    for t_s, mode in ((10.01, "OFFBOARD"), (10.05, "HOLD"), (10.1, "OFFBOARD"), (10.6, "OFFBOARD")):
        v.t_s = v.mode_t_s = t_s
        v.mode = mode
        g.state()
        assert g.taken_over is None, (t_s, mode)
        if mode == "HOLD":  # the position's reports go on, the next mode report is late: the Hold
            v.t_s = 10.58  # shown was heard at 10.05 all the same
            g.state()
            assert g.taken_over is None
    v.t_s = v.mode_t_s = 11.0
    v.mode = "HOLD"  # a ground station's, well after the restart
    g.state()
    assert g.taken_over is not None and g.taken_over.mode == "HOLD" and g.taken_over.expected == ("OFFBOARD",)


def test_the_old_mode_reported_while_a_command_awaits_its_answer_is_not_a_takeover():
    """Until PX4 answers, it may not have switched yet: a report of the mode before is no takeover,
    however long ago the command before this one was answered; nor does a report of the new mode
    heard then confirm it (it may be the last but one)."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="OFFBOARD")
    g = guarded(v, "OFFBOARD")
    v.t_s = 1.0
    asyncio.run(g.hold())  # answered at 1.0
    v.t_s = 10.0
    g.state()

    async def start_answered_late():
        log.append("uav offboard start")
        v.t_s = 10.2  # the manager's watch reads the state while the command waits for its answer
        g.state()
        assert g.taken_over is None
        v.mode = "OFFBOARD"

    v.start_offboard = start_answered_late
    asyncio.run(g.start_offboard())
    v.t_s = 10.3
    v.mode = "HOLD"  # the report before the switch, heard late
    g.state()
    assert g.taken_over is None


def test_a_pilot_who_switches_back_right_after_the_apps_command_still_wins():
    """A switch back to the mode the app just left, within MODE_REPORT_SKEW_S of the command: a late
    report, perhaps, until one heard later still shows it. Then it is a takeover, and the app stops."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD")
    v.t_s = 20.0
    g = guarded(v, "HOLD")
    asyncio.run(g.start_offboard())
    v.mode = "HOLD"  # the pilot's switch, 0.1 s after the acknowledgement
    for t_s in (20.1, 20.0 + MODE_REPORT_SKEW_S - 0.05):
        v.t_s = t_s
        g.state()
        assert g.taken_over is None
    v.t_s = 20.0 + MODE_REPORT_SKEW_S + 0.05
    g.state()
    assert g.taken_over is not None and g.taken_over.mode == "HOLD"
    with pytest.raises(TakenOver):
        asyncio.run(g.set_velocity_ned((1.0, 0.0, 0.0), 0.0))
    assert log == ["uav offboard start"]


class ScriptedReports:
    """A clock for the guard's waits whose sleeps let the vehicle's time go on, and hand it the mode
    reports of ``script`` ((heard at s, mode), in order) as their time comes."""

    def __init__(self, v: ScriptedVehicle, script: list[tuple[float, str]]):
        self.v, self.script = v, list(script)

    def now(self) -> float:
        return self.v.t_s

    async def sleep_until(self, t_s: float) -> None:
        self.v.t_s = max(self.v.t_s, t_s)
        while self.script and self.script[0][0] <= self.v.t_s:
            self.v.mode_t_s, self.v.mode = self.script.pop(0)


def test_a_command_never_goes_out_over_a_switch_back_too_fresh_to_judge():
    """The landing's OFFBOARD restart is acknowledged at 10.0; at 10.2 a ground station selects Hold,
    reported at once; at 10.3 the app's emergency would send its own Hold (then Land). A Hold heard
    within MODE_REPORT_SKEW_S may be a late report: the command waits for the next report (PX4's
    2 Hz), which shows the Hold still, a takeover, and nothing is sent."""
    log: list[str] = []
    v = ScriptedVehicle("uav", log, mode="HOLD")
    v.t_s = v.mode_t_s = 10.0
    g = guarded(v, "HOLD")
    g.clock = ScriptedReports(v, [(10.2, "HOLD"), (10.7, "HOLD")])
    asyncio.run(g.start_offboard())
    asyncio.run(g.clock.sleep_until(10.3))
    g.state()
    assert g.taken_over is None  # undecided
    with pytest.raises(TakenOver):
        asyncio.run(g.hold())
    assert log == ["uav offboard start"] and g.taken_over.mode == "HOLD"
    assert v.t_s - 10.3 < MODE_SETTLE_MAX_S  # decided by the next report, not the wait's bound


# -- over the simulated world, in lockstep --------------------------------------------------------------
def test_a_pilot_who_switches_to_hold_during_a_goto_wins_within_a_second():
    m = mission(TAKEOFF, GOTO_FAR, {"action": "land", "expected_s": 20})
    seen: dict = {}

    async def body(ls):
        uav, clock = ls.vehicles["uav"], ls.clock
        setpoints: list[float] = []
        fly_velocity = uav.set_velocity_ned

        async def counted(vel, yaw_rad):
            setpoints.append(clock.now())
            await fly_velocity(vel, yaw_rad)

        uav.set_velocity_ned = counted
        run = asyncio.create_task(manager_for(ls, m).run())
        while uav.state().pos_ned_m[0] < 5.0:
            await clock.sleep_until(clock.now() + 0.05)
        commands_before, seen["t0"] = len(uav.commands), clock.now()
        assert ls.world.uav.set_mode(FlightMode.HOLD).name == "ACCEPTED"  # a ground station's DO_SET_MODE
        result = await run
        seen["ended"], seen["setpoints"] = clock.now(), setpoints
        seen["commands_after"] = uav.commands[commands_before:]
        return result

    result, world = run_lockstep({"ugv": {"motion": None}}, body)
    assert result.outcome is Outcome.TAKEN_OVER and "to HOLD" in result.reason, result.reason
    assert seen["ended"] - seen["t0"] < 1.0
    assert max(seen["setpoints"]) <= seen["t0"] + 0.011  # at most the tick in progress
    assert seen["commands_after"] == []  # no stop, no hold, no land over the pilot
    assert world.uav.nav_mode is FlightMode.HOLD and world.uav.armed and not world.uav.landed


def test_a_second_interrupt_cannot_cut_the_emergency_short():
    m = mission(TAKEOFF, GOTO_FAR)
    seen: dict = {}

    async def body(ls):
        uav, clock = ls.vehicles["uav"], ls.clock
        manager = manager_for(ls, m)
        interrupts = Interrupts(asyncio.current_task())
        interrupts.route(manager.interrupt)
        run = asyncio.create_task(manager.run())
        while uav.state().pos_ned_m[0] < 5.0:
            await clock.sleep_until(clock.now() + 0.05)
        interrupts()  # Ctrl-C
        await clock.sleep_until(clock.now() + 0.02)  # inside the emergency's hold
        interrupts()  # and again
        result = await run
        seen["commands"] = list(uav.commands)
        return result

    result, world = run_lockstep({"ugv": {"motion": None}}, body)
    assert result.outcome is Outcome.INTERRUPTED
    assert result.emergency[-2:] == ["uav hold accepted", "uav land accepted"], result.emergency
    assert seen["commands"][-2:] == ["hold", "land"]  # the goto left only a zero setpoint behind
    assert world.uav.nav_mode is FlightMode.LAND  # PX4 lands it


def test_replace_applies_the_new_emergency_and_deck_and_refuses_a_new_marker_by_name():
    m = mission(TAKEOFF, GOTO_FAR)
    new = mission(TAKEOFF, {"action": "land", "expected_s": 20})
    new = new.model_copy(update={"uav": new.uav.model_copy(update={"emergency": "return"})})

    async def body(ls):
        manager = manager_for(ls, m)
        run = asyncio.create_task(manager.run())
        await ls.clock.sleep_until(ls.clock.now() + 15.0)
        other_marker = new.model_copy(update={"marker": new.marker.model_copy(update={"id": 7})})
        with pytest.raises(LanderError, match="marker cannot change in flight"):
            manager.command("replace", other_marker)
        other_camera = new.model_copy(
            update={
                "uav": new.uav.model_copy(
                    update={"camera": new.uav.camera.model_copy(update={"hfov_deg": 60})}
                )
            }
        )
        with pytest.raises(LanderError, match=r"uav\.camera"):
            manager.command("replace", other_camera)
        # a UGV drive the flight's preflight never saw: PX4's parameters were checked for no moving deck
        driven = mission(TAKEOFF, {"action": "land_on_ugv", "expected_s": 60})
        driven = driven.model_copy(update={"ugv": driven.ugv.model_copy(update={"max_speed_m_s": 2.0})})
        refused = r"replace refused: .*\(a deck at 2 m/s \(checked: none\); a horizontal speed of 8.6 m/s"
        with pytest.raises(LanderError, match=refused):
            manager.command("replace", driven)
        deeper = new.model_copy(update={"ugv": new.ugv.model_copy(update={"deck_height_m": 0.8})})
        manager.command("replace", deeper)
        applied = manager.mission
        manager.command("abort")
        await run
        return applied

    applied, _ = run_lockstep({"ugv": {"motion": None}}, body)
    assert applied.uav.emergency == "return" and math.isclose(applied.ugv.deck_height_m, 0.8)
    assert applied.marker.id == 16  # the refused replacements changed nothing


def test_an_interrupt_in_the_last_centimetres_lands_without_a_hold():
    land = parse_mission(yaml.safe_load(MISSION.read_text()))
    seen: dict = {}

    async def body(ls):
        uav, clock = ls.vehicles["uav"], ls.clock
        manager = manager_for(ls, land)
        run = asyncio.create_task(manager.run())
        while manager._landing_phase is not Phase.TOUCHDOWN:
            assert not run.done(), manager.result
            await clock.sleep_until(clock.now() + 0.01)
        seen["before"] = len(uav.commands)
        manager.interrupt()
        result = await run
        seen["after"] = uav.commands[seen["before"] :]
        await clock.sleep_until(clock.now() + 10.0)  # PX4 lands it (Ctrl-C does not wait)
        return result

    result, world = run_lockstep({}, body)
    assert result.outcome is Outcome.INTERRUPTED
    assert "hold" not in seen["after"] and seen["after"][:1] == ["land"], seen["after"]
    assert world.recorder.touchdowns and world.recorder.touchdowns[-1].on_ugv_deck


class _RefusesOffboard(ScriptedVehicle):
    """Refuses its first ``n`` offboard starts (PX4 had not seen the setpoint: a lost packet)."""

    def __init__(self, log, n: int, error=CommandRefused):
        super().__init__("uav", log, mode="HOLD")
        self.n, self.error = n, error

    async def start_offboard(self):
        self.log.append("uav offboard start")
        if self.n > 0:
            self.n -= 1
            raise self.error("uav: offboard start refused (TEMPORARILY_REJECTED)")
        self.mode = "OFFBOARD"


@pytest.mark.parametrize(("refusals", "started"), [(0, True), (2, True), (3, False)])
def test_a_refused_offboard_start_streams_the_setpoint_and_asks_again_three_times_in_all(refusals, started):
    log: list[str] = []
    v = _RefusesOffboard(log, refusals)

    async def main():
        with aiotools.VirtualClock().patch_loop():
            await start_offboard(v, LoopClock(), 0.0)

    if started:
        asyncio.run(main())
        assert v.mode == "OFFBOARD"
    else:
        with pytest.raises(CommandRefused):
            asyncio.run(main())
    starts = log.count("uav offboard start")
    assert starts == min(refusals + 1, OFFBOARD_START_TRIES)
    between = log[log.index("uav offboard start") + 1 :]
    assert refusals == 0 or between[0].startswith("uav setpoint")  # streamed before it asked again


@pytest.mark.parametrize("error", [TakenOver, LinkError])
def test_an_offboard_start_taken_over_or_unanswered_is_never_asked_again(error):
    log: list[str] = []
    v = _RefusesOffboard(log, 1, error)

    async def main():
        with aiotools.VirtualClock().patch_loop():
            await start_offboard(v, LoopClock(), 0.0)

    with pytest.raises(error):
        asyncio.run(main())
    assert log.count("uav offboard start") == 1
