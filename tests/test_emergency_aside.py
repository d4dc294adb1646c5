"""The emergency over or near the UGV moves aside before it lands: a Land straight down would set the
UAV on the UGV, which stops or drives on under it, or on its edge.

The geometry is checked on its own (pure); the steps against scripted vehicles (what PX4 accepts,
refuses or leaves unanswered is set per test); and whole flights in lockstep whose link is lost low
over the deck, judged by the simulator's ground truth."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import aiotools
import pytest
from test_safety import HERE, ScriptedVehicle, guarded

from offboard_lander.clock import LoopClock
from offboard_lander.landing.core import LandingOutput, Phase, Request
from offboard_lander.landing.estimators import UgvEstimate
from offboard_lander.mission.emergency import (
    CLEAR_ABOVE_DECK_M,
    CLEAR_ARRIVED_M,
    CLEAR_CLIMB_MAX_M,
    CLEAR_EXTRA_S,
    Report,
    UgvSeen,
    clear_of_ugv,
    make_uav_safe,
    ugv_seen_by_camera,
)
from offboard_lander.mission.schema import load_mission
from offboard_lander.trial import run_trial
from offboard_lander.vehicle.geo import local_ned_m
from offboard_lander.vehicle.interface import VehicleState
from sim_autopilot.outcome import unsafe_reasons
from sim_autopilot.world_file import parse_world

MISSION = Path(__file__).parents[1] / "missions" / "land.yaml"
CLEAR_M = 2.5
X500_HALF_SPAN_M = 0.75 / 2  # the default world's UAV (sim_autopilot/airframes.py)
DECK_ALT_M = HERE.alt_amsl_m + 0.39


def uav_at(north_m: float, east_m: float, height_m: float) -> VehicleState:
    """Hovering ``height_m`` above the deck, at (north, east) of the local frame (origin HERE)."""
    v = ScriptedVehicle("uav", [])
    v.pos_ned_m = (north_m, east_m, HERE.alt_amsl_m - DECK_ALT_M - height_m)
    return v.state()


def move(uav: VehicleState, ugv: UgvSeen) -> tuple[float, float, float] | None:
    """Where clear_of_ugv sends the UAV, as (north, east, height above the deck), or None."""
    aside = clear_of_ugv(uav, ugv, CLEAR_M)
    if aside is None:
        return None
    to = aside.to
    n, e, _ = local_ned_m(uav.origin, to.lat_deg, to.lon_deg, to.alt_amsl_m)
    return n, e, to.alt_amsl_m - ugv.deck_alt_amsl_m


def seen(rel_ne_m, yaw_deg=0.0, speed_m_s=1.0, stops=True, deck_alt_m=DECK_ALT_M) -> UgvSeen:
    yaw = math.radians(yaw_deg)
    vel = (speed_m_s * math.cos(yaw), speed_m_s * math.sin(yaw))
    return UgvSeen(rel_ne_m, yaw, vel, deck_alt_m, stops, "GPS")


# -- where to -------------------------------------------------------------------------------------------
AIM_M = CLEAR_M + CLEAR_ARRIVED_M  # arrived within CLEAR_ARRIVED_M of it: at least the clearance away


@pytest.mark.parametrize("east_of_centre_m, to_east_m", [(0.2, AIM_M), (-0.3, -AIM_M), (0.0, AIM_M)])
def test_over_a_deck_driving_north_it_moves_straight_east_or_west_to_the_clearance(
    east_of_centre_m, to_east_m
):
    uav = uav_at(10.0, 4.0 + east_of_centre_m, 0.5)
    n, e, h = move(uav, seen((0.0, east_of_centre_m)))
    assert n == pytest.approx(10.0, abs=1e-6)  # along the track: where it is
    assert e - 4.0 == pytest.approx(to_east_m, abs=1e-6)  # aside: beyond the clearance from the centre line
    assert h == pytest.approx(CLEAR_ABOVE_DECK_M, abs=1e-6)  # climbing to it, from 0.5 m


def test_heading_east_aside_is_north_or_south_and_a_higher_uav_keeps_its_height():
    uav = uav_at(0.0, 0.0, 6.0)
    n, e, h = move(uav, seen((0.4, -0.2), yaw_deg=90.0))  # 0.4 m north of the track: to its left
    assert n == pytest.approx(AIM_M - 0.4, abs=1e-6) and e == pytest.approx(0.0, abs=1e-6)
    assert h == pytest.approx(6.0, abs=1e-6)  # never lower than it is


@pytest.mark.parametrize(
    "rel_ne_m, speed_m_s, moves",
    [
        ((0.0, CLEAR_M + 0.1), 1.0, False),  # beside the track, clear of it
        ((-CLEAR_M - 0.1, 0.0), 1.0, False),  # behind the UGV, clear of it
        ((CLEAR_M + 0.5, 0.0), 1.0, True),  # ahead: the UGV may still brake that far (1 m at 1 m/s)
        ((CLEAR_M + 0.5, 0.0), 0.0, False),  # ahead of a UGV standing still
        ((CLEAR_M + 1.5, 0.0), 1.0, False),  # further ahead than it can go
    ],
)
def test_only_a_uav_over_near_or_ahead_of_the_ugv_moves(rel_ne_m, speed_m_s, moves):
    assert (move(uav_at(0.0, 0.0, 3.0), seen(rel_ne_m, speed_m_s=speed_m_s)) is not None) is moves


def test_ahead_of_a_ugv_the_app_does_not_stop_it_moves_aside_of_all_the_way_it_drives():
    ahead = seen((3.0, 0.0), speed_m_s=0.4, stops=False)  # 0.4 m/s for 10 s: 4 m ahead in its way
    assert move(uav_at(0.0, 0.0, 3.0), ahead) is not None
    assert move(uav_at(0.0, 0.0, 3.0), seen((3.0, 0.0), speed_m_s=0.4, stops=True)) is None  # it stops


def test_the_climb_is_bounded_whatever_altitude_gps_gives_the_deck():
    *_, h = move(uav_at(0.0, 0.0, 0.5), seen((0.0, 0.0), deck_alt_m=DECK_ALT_M + 20.0))
    assert h == pytest.approx(0.5 - 20.0 + CLEAR_CLIMB_MAX_M, abs=1e-6)  # 3 m up, not 21.5


def landing_output(error_ne_m, height_m, est_vel=(0.4, 0.0), converged=True) -> LandingOutput:
    est = UgvEstimate(10.0, (0.0, 0.0), est_vel, 0.05, 30, converged)
    return LandingOutput(
        10.0, Phase.DESCEND, (0, 0, 0), 0.0, Request.NONE, error_ne_m, height_m, est, None, True
    )


def test_the_camera_places_the_ugv_by_the_tag_minus_the_uav_and_the_deck_by_its_height():
    uav = uav_at(5.0, 5.0, 0.8)
    gps = seen((1.5, -1.0), speed_m_s=1.0)  # GPS metres off
    by_camera = ugv_seen_by_camera(gps, uav, landing_output((0.0, 0.3), 1.2))  # the tag 0.3 m east
    assert by_camera.rel_ne_m == (-0.0, -0.3) and by_camera.placed_by == "the camera"
    assert by_camera.deck_alt_amsl_m == pytest.approx(uav.position.alt_amsl_m - 1.2)
    assert by_camera.vel_ne_m_s == (0.4, 0.0) and by_camera.yaw_rad == gps.yaw_rad
    _, e, _ = move(uav, by_camera)
    assert e - 5.0 == pytest.approx(-(AIM_M - 0.3), abs=1e-6)  # the UAV is west of the deck: west
    unconverged = ugv_seen_by_camera(gps, uav, landing_output((0.0, 0.3), 1.2, converged=False))
    assert unconverged.vel_ne_m_s == gps.vel_ne_m_s  # an estimate not converged is not used


def test_an_unknown_ugv_position_moves_nothing():
    assert move(uav_at(0.0, 0.0, 1.0), seen((math.nan, 0.0))) is None


# -- the steps --------------------------------------------------------------------------------------------
def emergency_aside(uav, to, **kw) -> tuple[bool, Report, float]:
    async def main():
        with aiotools.VirtualClock().patch_loop():
            report, clock = Report(), LoopClock()
            t0 = clock.now()
            landing = await make_uav_safe(uav, clock, report, clear_to=to, **kw)
            return landing, report, clock.now() - t0

    return asyncio.run(main())


def aside_of(v: ScriptedVehicle, east_m: float = 2.0):
    return clear_of_ugv(v.state(), seen((0.0, AIM_M - east_m), speed_m_s=0.0), CLEAR_M)


def test_over_the_ugv_it_stops_following_moves_aside_then_lands_and_never_holds_over_it():
    log: list[str] = []
    v = ScriptedVehicle("uav", log)
    landing, _, took_s = emergency_aside(guarded(v), aside_of(v))
    assert log == ["uav setpoint (0.0, 0.0, 0.0)", "uav goto", "uav land"], log
    assert landing and v.pos_ned_m[1] == pytest.approx(2.0, abs=1e-6)
    assert took_s < 1.0  # there at once: no wait


class ClimbingVehicle(ScriptedVehicle):
    """Flies to a position setpoint at once, its telemetry fresh after it."""

    async def set_position_ned(self, pos, yaw_rad):
        await super().set_position_ned(pos, yaw_rad)
        self.pos_ned_m, self.t_s = tuple(pos), 1e9


def test_low_over_a_moving_deck_it_climbs_off_with_the_decks_velocity_before_it_stops_or_moves_aside():
    """0.3 m over a deck driving north at 1 m/s: a zero-velocity stop (or PX4's reposition) from
    there brakes against the deck sliding under it. First a position 1.5 m above the deck, ahead by
    the deck's way in the 1.2 s the climb takes (a position: re-sent by MAVSDK, it ends in a hover);
    the stop and the move aside only once telemetry shows it there."""
    log: list[str] = []
    v = ClimbingVehicle("uav", log)
    v.pos_ned_m = (0.0, 0.0, HERE.alt_amsl_m - DECK_ALT_M - 0.3)
    aside = clear_of_ugv(v.state(), seen((0.0, 0.1), speed_m_s=1.0), CLEAR_M)
    assert aside.deck_vel_ne_m_s == pytest.approx((1.0, 0.0))
    landing, _, _ = emergency_aside(guarded(v), aside)
    up = round(HERE.alt_amsl_m - DECK_ALT_M - CLEAR_ABOVE_DECK_M, 2)
    climb = f"uav position setpoint (1.2, 0.0, {up})"
    assert log[:3] == [climb, "uav setpoint (0.0, 0.0, 0.0)", "uav goto"], log
    assert landing and log[-1] == "uav land"
    high = ScriptedVehicle("uav", [])  # 4.6 m above it: no climb first
    assert clear_of_ugv(high.state(), seen((0.0, 0.1), speed_m_s=1.0), CLEAR_M).deck_vel_ne_m_s is None


def test_a_move_aside_obeyed_but_unanswered_lands_once_it_is_seen_aside():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, unanswered=("goto",))  # a lost downlink: obeyed, no answer
    landing, report, took_s = emergency_aside(guarded(v), aside_of(v))
    assert log[-2:] == ["uav goto", "uav land"] and landing and took_s < 1.0
    assert "unanswered" in " ".join(report)


def test_a_move_aside_never_heard_is_asked_again_then_holds_and_never_lands_by_the_ugv():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, deaf=("goto",))  # the link lost both ways: never there
    landing, report, took_s = emergency_aside(guarded(v), aside_of(v))
    assert log[-3:] == ["uav goto", "uav goto", "uav hold"] and "uav land" not in log and not landing
    assert (
        2 * (2.0 + CLEAR_EXTRA_S) - 0.3 <= took_s <= 2 * (2.0 + CLEAR_EXTRA_S) + 0.5
    )  # each: 2 m at 1 m/s + margin
    assert "land it by hand" in report[-2]


def test_a_refused_move_aside_holds_and_never_lands_on_the_ugv():
    log: list[str] = []
    v = ScriptedVehicle("uav", log, refuse=("goto",))
    landing, report, _ = emergency_aside(guarded(v), aside_of(v))
    assert not landing and "uav land" not in log and log[-1] == "uav hold"
    assert "land it by hand" in " ".join(report)


def test_an_emergency_land_command_lands_at_once_even_over_the_ugv():
    log: list[str] = []
    v = ScriptedVehicle("uav", log)
    landing, _, _ = emergency_aside(guarded(v), aside_of(v), land_now=True)
    assert landing and log == ["uav land"]


# -- whole flights, judged by the ground truth ---------------------------------------------------------------
@pytest.mark.parametrize(
    "speed_m_s, seed, below_m, lost_s",
    [(0.0, 117, 3.29, 1.39), (0.0, 107, 2.78, 0.65), (0.4, 113, 1.03, 0.89), (0.4, 110, 1.44, 0.73)],
)
def test_a_link_lost_low_over_the_deck_ends_clear_of_the_ugv_never_beside_it(
    speed_m_s, seed, below_m, lost_s
):
    """The telemetry stale for more than 0.5 s, low over a deck: the emergency moves aside, the UGV
    placed by the camera's last view of the deck (not by GPS, metres off), and lands on the ground
    beyond the clearance from the UGV's centre line, never on the deck's edge or beside it."""
    motion = {"segments": [{"type": "constant", "speed_m_s": speed_m_s, "duration_s": 3600}]}
    fault = {"type": "link_loss", "target": "uav", "when": {"below_height_m": below_m}, "duration_s": lost_s}
    report = run_trial(
        parse_world({"seed": seed, "ugv": {"motion": motion}, "faults": [fault]}), load_mission(MISSION)
    )
    uav = report["uav"]
    assert report["faults"][0]["fired_s"] is not None
    assert "telemetry stale" in (report["lander"]["error"] or "")
    assert uav["outcome"] == "landed_on_ground", (uav["outcome"], uav["unsafe_because"])
    assert "placed by the camera" in " ".join(report["lander"]["emergency"]), report["lander"]["emergency"]
    half_width_m = 0.67 / 2  # the default world's UGV
    # the clearance from the UAV's footprint (the x500's half-span) to the UGV's; PX4 within 0.3 m
    assert uav["touchdowns"][-1]["ugv_clearance_m"] >= CLEAR_M - half_width_m - X500_HALF_SPAN_M - 0.3


@pytest.mark.parametrize(
    "speed_m_s, seed, below_m, lost_s",
    [(1.0, 109, 0.17, 2.56), (1.0, 113, 0.48, 1.56), (0.4, 106, 0.47, 1.82)],
)
def test_a_link_lost_both_ways_in_the_last_half_metre_leaves_px4s_failsafe_alone(
    speed_m_s, seed, below_m, lost_s
):
    """Lost both ways just over the deck, with COM_OBL_RC_ACT 5 as the preflight recommends: nothing
    the emergency sends arrives, PX4 flies the last setpoint for COM_OF_LOSS_T, then its failsafe Hold.
    The emergency's first setpoint climbs off the deck (a position); MAVSDK re-sends it. When the link
    is back, either the app sees PX4's failsafe first (CURRENT_MODE: HOLD, intending OFFBOARD, not the
    Hold of its own unanswered reposition) and sends nothing more, or the re-sent climb has ended that
    Hold first and the emergency goes on from above the deck. (Asking for the move aside again from
    PX4's Hold flew these same seeds into the deck at 1.1-1.55 m/s or 33 degrees of tilt.)"""
    motion = {"segments": [{"type": "constant", "speed_m_s": speed_m_s, "duration_s": 3600}]}
    fault = {"type": "link_loss", "target": "uav", "when": {"below_height_m": below_m}, "duration_s": lost_s,
             "both_ways": True}  # fmt: skip
    world = {"seed": seed, "uav": {"params": {"COM_OBL_RC_ACT": 5}}, "ugv": {"motion": motion},
             "faults": [fault]}  # fmt: skip
    report = run_trial(parse_world(world), load_mission(MISSION))
    uav, emergency, error = report["uav"], report["lander"]["emergency"], report["lander"]["error"]
    assert report["faults"][0]["fired_s"] is not None
    # while the app flies it, nothing unsafe. After it, PX4's failsafe Hold flies: over a 1 m/s deck
    # it may touch it (seed 113: at 1.1 m/s, 1 s after the app had let go), and the outcome says so
    ended_s = report["lander"]["ended_s"]
    assert not unsafe_reasons([t for t in uav["touchdowns"] if t["time_s"] <= ended_s], 0.0), uav
    assert not [t for t in uav["ugv_strikes_s"] if t <= ended_s], uav
    assert emergency[0].startswith("uav climb"), emergency
    if "a PX4 failsafe flies it" in error:
        assert emergency[-1] == "uav: taken over during the emergency, nothing more sent", emergency
        assert not any(step.startswith("uav land") for step in emergency), emergency
    else:
        assert "telemetry stale" in error, error
        assert emergency[-1] == "uav land accepted", emergency  # from aside of the UGV
        assert uav["touchdowns"][-1]["ugv_clearance_m"] >= CLEAR_M - 0.67 / 2 - X500_HALF_SPAN_M - 0.3
