"""Faults in the simulator (the world file's `faults:`): their schema, their triggers, what each does
to the world, and the ground-truth outcome of a flight. Real time and lockstep step the same world,
so each is tested once, on the world."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from sim_helpers import airborne, run_until, world
from vision_helpers import detector, pose_uav

from offboard_lander.actions.common import STALE_TELEMETRY_S, StaleWatch
from offboard_lander.bench import fault_rows
from offboard_lander.errors import ActionError, FrameDecodeError
from offboard_lander.mission.schema import load_mission
from offboard_lander.mission.vision import vision_pipeline
from offboard_lander.trial import run_trial
from offboard_lander.vehicle.inprocess import InProcessVehicle
from offboard_lander.vision.detector import best_detection
from offboard_lander.vision.frames import Frame, TimeBase
from offboard_lander.vision.pipeline import FROZEN_REASON, UNDECODABLE_REASON, WRONG_SIZE_REASON
from offboard_lander.vision.transform import VehiclePose
from sim_autopilot.errors import WorldFileError
from sim_autopilot.inprocess import SimVehicle
from sim_autopilot.modes import FlightMode
from sim_autopilot.multicopter import Contact
from sim_autopilot.outcome import outcome
from sim_autopilot.world import GROUND
from sim_autopilot.world_file import parse_world

MISSION = Path(__file__).parents[1] / "missions" / "land.yaml"

# the issue's own examples
EXAMPLES = [
    {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": -5.0, "east_m": 8.0},
    {"type": "camera_freeze", "when": {"below_height_m": 2.0}, "duration_s": 1.0},
    {"type": "camera_black", "when": {"after_liftoff_s": 25.0}, "duration_s": 0.5},
    {"type": "camera_drop", "when": {"below_height_m": 3.0}, "duration_s": 1.0},
    {"type": "occlusion", "when": {"below_height_m": 1.0}, "duration_s": 0.8, "fraction": 0.4},
    {
        "type": "gps_jump",
        "target": "ugv",
        "when": {"at_s": 30.0},
        "north_m": 3.0,
        "east_m": 0.0,
        "duration_s": 8.0,
    },
    {"type": "ekf_reset", "target": "uav", "when": {"below_height_m": 5.0}, "north_m": -0.5, "east_m": 0.3},
    {"type": "link_loss", "target": "uav", "when": {"below_height_m": 3.0}, "duration_s": 1.5},
    {
        "type": "packet_loss",
        "target": "uav",
        "when": {"after_liftoff_s": 2.0},
        "duration_s": 30.0,
        "fraction": 0.2,
    },
    {"type": "ugv_brake", "when": {"below_height_m": 2.0}, "decel_m_s2": 2.0},
    {"type": "ugv_turn", "when": {"below_height_m": 2.0}, "rate_deg_s": 20.0, "duration_s": 4.0},
    {"type": "gust", "when": {"below_height_m": 1.5}, "north_m_s": 3.0, "east_m_s": 0.0, "duration_s": 1.5},
    {"type": "battery_critical", "when": {"below_height_m": 4.0}},
    {"type": "pilot_takeover", "when": {"below_height_m": 3.0}, "mode": "AUTO.LOITER"},
]


def test_the_issues_examples_parse():
    cfg = parse_world({"faults": EXAMPLES})
    assert [f.type for f in cfg.faults] == [e["type"] for e in EXAMPLES]


@pytest.mark.parametrize(
    ("fault", "said"),
    [
        ({"type": "camera_black", "when": {}, "duration_s": 1.0}, "faults.0.camera_black.when"),
        ({"type": "camera_black", "when": {"at_s": 1, "below_height_m": 2}, "duration_s": 1}, "exactly one"),
        ({"type": "occlusion", "when": {"at_s": 1}, "duration_s": 1, "fraction": 1.5}, "fraction"),
        ({"type": "gps_jump", "when": {"at_s": 1}, "duration_s": 1}, "target"),
        ({"type": "meteor", "when": {"at_s": 1}}, "meteor"),
        ({"type": "gust", "when": {"at_s": 1}, "duration_s": float("nan")}, "duration_s"),
        ({"type": "pilot_takeover", "when": {"at_s": 1}, "mode": "MANUAL"}, "mode"),
        ({"type": "pilot_takeover", "when": {"at_s": 1}, "mode": "POSCTL"}, "mode"),  # no RC: refused
        ({"type": "false_marker", "size_m": 0.0}, "faults.0.false_marker.size_m"),
        ({"type": "false_marker", "when": {"at_s": 1}}, "faults.0.false_marker.when"),  # all flight: none
        (
            {"type": "packet_loss", "target": "uav", "when": {"at_s": 1}, "duration_s": 1, "fraction": 0},
            "fraction",
        ),
        ({"type": "battery_critical"}, "faults.0.battery_critical.when"),
    ],
)
def test_bad_faults_are_refused_by_name(fault, said):
    with pytest.raises(WorldFileError, match=said):
        parse_world({"faults": [fault]})


def test_a_false_marker_lies_on_the_ground_and_the_detector_keeps_the_one_where_the_tag_should_be():
    fake = {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": -2.0, "east_m": 2.0}
    w = world(seed=1, ugv={"motion": None, "start": {"north_m": 0.0}}, faults=[fake])
    w.run_for(0.05)
    assert _fired(w, "false_marker") == 0.0  # there from the start, no trigger
    mn, me, md = w.marker_ned_m()
    pose_uav(w, -1.0, 1.0, 6.0, 0.0, 0.0, 0.0)  # between the deck and it: both in view
    frame, cam, r = w.camera.capture(), w.camera.pose(), w.camera.renderer
    for point in ((mn, me, md), (-2.0, 2.0, 0.0)):
        u, v, _ = r.project(cam, np.array(point))
        (found,) = [
            d for d in detector(roi=False).detect(frame.image, None, np.array([u, v])) if d.marker_id == 16
        ]
        assert np.hypot(*(found.corners_px.mean(axis=0) - (u, v))) < 3.0  # that one, of the two
    plain = world(seed=1, ugv={"motion": None, "start": {"north_m": 0.0}})
    pose_uav(plain, -1.0, 1.0, 6.0, 0.0, 0.0, 0.0)
    u, v, _ = r.project(cam, np.array((-2.0, 2.0, 0.0)))
    found = [d for d in detector(roi=False).detect(plain.camera.capture().image, None, np.array([u, v]))]
    assert all(np.hypot(*(d.corners_px.mean(axis=0) - (u, v))) > 50 for d in found)  # no fault: nothing there


def _follow_estimate_error_m_s(report: dict) -> float:
    """How far the UGV-velocity estimate FOLLOW began on was from the UGV's true velocity."""
    return next(
        (e["estimate_error_m_s"] for e in report["lander"]["timeline"] if "estimate_error_m_s" in e), 0.0
    )


def test_a_false_marker_on_the_ground_is_never_chased():
    """Beside the UGV's way, within the acquisition gate: every seed's landing ends on the deck. On
    a seed whose approach meets the fake before the deck (which depends on the approach's details;
    at least one of three does), its track is dropped (it lies still, the UGV reports 0.4 m/s), and
    the same seed with the landing's gates off chases it: it follows the still fake, its estimate of
    the UGV's velocity off by most of the UGV's 0.4 m/s (the truth's figure), where the gated
    landing's was close."""
    motion = {"segments": [{"type": "constant", "speed_m_s": 0.4, "duration_s": 3600}]}
    fake = {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": 7.5, "east_m": -1.0}
    mission = load_mission(MISSION)
    gates_off = {"acquire_gate_m": 1e3, "track_velocity_mismatch_m_s": 1e3}
    landing = mission.landing.model_copy(update={"overrides": gates_off})
    ungated = mission.model_copy(update={"landing": landing})
    shown = []
    for seed in (101, 102, 103):
        world_cfg = parse_world({"seed": seed, "ugv": {"motion": motion}, "faults": [fake]})
        report = run_trial(world_cfg, mission)
        assert report["uav"]["outcome"] == "landed_on_deck", (seed, report["uav"]["outcome"])
        assert report["metrics"]["touchdown_error_m"] < 0.1
        (seen,) = report["faults"]
        said = " ".join(str(e) for e in report["lander"]["timeline"])
        if "not its deck" in said and seen["in_view_frames"] > 10:  # the truth's count: it was in view
            gated, chased = (
                _follow_estimate_error_m_s(report),
                _follow_estimate_error_m_s(run_trial(world_cfg, ungated)),
            )
            shown.append((seed, gated, chased))
    assert any(gated < 0.15 and chased > 0.3 for _, gated, chased in shown), shown


def _fired(w, kind):
    return next((f["fired_s"] for f in w.faults.report() if f["type"] == kind), None)


def test_a_height_trigger_fires_once_near_the_marker_not_anywhere_that_low():
    w = airborne(
        world(faults=[{"type": "ugv_brake", "when": {"below_height_m": 2.0}, "decel_m_s2": 2.0}]), 5.0
    )
    pose_uav(w, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, vel=(0.0, 0.0, 0.5))
    w.run_for(0.02)
    assert _fired(w, "ugv_brake") is None  # down to 1.5 m, but 30 m from the marker (within_m: 3 m)
    pose_uav(w, *w.marker_ned_m()[:2], 1.5, 0.0, 0.0, 0.0, vel=(0.0, 0.0, 0.5))  # coming down
    w.run_for(0.02)
    t = _fired(w, "ugv_brake")
    assert t is not None
    w.run_for(1.0)
    assert _fired(w, "ugv_brake") == t and len(w.faults.fired) == 1  # once


def test_time_and_liftoff_triggers():
    w = world(
        faults=[
            {"type": "gust", "when": {"at_s": 1.0}, "duration_s": 1.0, "north_m_s": 2.0},
            {"type": "gust", "when": {"after_liftoff_s": 2.0}, "duration_s": 1.0, "east_m_s": 2.0},
        ]
    )
    airborne(w)
    fired = [f["fired_s"] for f in w.faults.report()]
    liftoff = w.recorder.first_liftoff_s
    assert fired[0] == pytest.approx(1.0, abs=0.011)
    assert fired[1] == pytest.approx(liftoff + 2.0, abs=0.011)


def _frames(w, seconds):
    """Every frame the camera would give over ``seconds`` (none where it is not due)."""
    out = []
    for _ in range(round(seconds * 100)):
        w.run_for(0.01)
        if w.camera.due(w.time_s):
            out.append(w.camera.capture())
    return out


def _over_the_marker(faults):
    w = world(seed=1, ugv={"motion": None, "start": {"north_m": 0.0}}, faults=faults)
    mn, me, _ = w.marker_ned_m()
    pose_uav(w, mn, me, 2.0, 0.0, 0.0, 0.0)
    return w


def test_a_frozen_camera_sends_the_same_image_with_fresh_stamps():
    w = _over_the_marker([{"type": "camera_freeze", "when": {"at_s": 0.5}, "duration_s": 0.5}])
    frames = _frames(w, 1.5)
    during = [f for f in frames if 0.51 <= f.capture_time_s < 1.0]
    after = [f for f in frames if f.capture_time_s >= 1.05]
    assert len(during) >= 10
    assert all(np.array_equal(f.image, during[0].image) for f in during)
    assert len({f.capture_time_s for f in during}) == len(during) and len({f.seq for f in during}) == len(
        during
    )
    assert not np.array_equal(after[0].image, after[1].image)  # live again: the sensor noise changes


def test_a_black_camera_sends_black_frames_and_a_dropped_one_sends_none():
    black = _frames(
        _over_the_marker([{"type": "camera_black", "when": {"at_s": 0.5}, "duration_s": 0.5}]), 1.2
    )
    assert all(
        f.image.max() == 0 for f in black if 0.51 <= f.capture_time_s < 1.0
    )  # fired on the tick after 0.5
    assert all(f.image.max() > 0 for f in black if f.capture_time_s >= 1.0)
    dropped = _frames(
        _over_the_marker([{"type": "camera_drop", "when": {"at_s": 0.5}, "duration_s": 0.5}]), 1.2
    )
    times = [f.capture_time_s for f in dropped]
    assert (
        not [t for t in times if 0.51 <= t < 1.0]
        and [t for t in times if t >= 1.0]
        and [t for t in times if t < 0.5]
    )


@pytest.mark.parametrize(("fraction", "seen"), [(0.3, True), (1.0, False)])
def test_an_occlusion_covers_that_share_of_the_marker(fraction, seen):
    """Covered from its left edge: a third covered, a marker is still found (the nested one, or
    enough of the big one); covered whole, nothing is."""
    w = _over_the_marker(
        [{"type": "occlusion", "when": {"at_s": 0.2}, "duration_s": 1.0, "fraction": fraction}]
    )
    frames = [f for f in _frames(w, 0.6) if f.capture_time_s >= 0.25]
    det = detector(roi=False)
    found = [best_detection(det.detect(f.image)) is not None for f in frames]
    clean = best_detection(det.detect(_frames(_over_the_marker([]), 0.2)[-1].image))
    assert clean is not None
    assert all(found) if seen else not any(found)


def test_a_ugv_gps_jump_moves_its_report_for_its_duration_only():
    w = world(
        ugv={"gps": {"sigma_m": 0.0, "vel_sigma_m_s": 0.0}},  # the jump alone
        faults=[
            {"type": "gps_jump", "target": "ugv", "when": {"at_s": 1.0}, "north_m": 3.0, "duration_s": 2.0}
        ],
    )
    ugv = SimVehicle(w, "ugv")
    w.run_for(0.5)
    before = ugv.reported().pos_ned_m
    w.run_for(1.0)
    during = ugv.reported().pos_ned_m
    w.run_for(2.0)
    after = ugv.reported().pos_ned_m
    assert during[0] - before[0] == pytest.approx(3.0, abs=0.05)
    assert after[0] - before[0] == pytest.approx(0.0, abs=0.05)


def test_an_ekf_reset_jumps_the_uavs_frame_for_good_and_hold_flies_its_delta():
    """PX4 in Hold re-projects its global setpoint into the local frame every cycle (FlightTaskAuto's
    reset handler only re-seeds its smoothing): after the estimate jumps by the delta, the vehicle
    flies back to where it believes the hold point is, moving by minus the delta."""
    fault = {"type": "ekf_reset", "target": "uav", "when": {"at_s": 30.0}, "north_m": -0.5, "east_m": 0.3}
    w = airborne(world(faults=[fault]))
    run_until(w, lambda: w.time_s >= 29.5, 20, "just before the reset")
    uav = SimVehicle(w, "uav")
    seen0, true0 = np.array(uav.reported().pos_ned_m), w.uav_body.truth.pos_ned_m.copy()
    w.run_for(0.6)
    jumped = np.array(uav.reported().pos_ned_m)
    w.run_for(10.0)
    seen1, true1 = np.array(uav.reported().pos_ned_m), w.uav_body.truth.pos_ned_m.copy()
    assert np.linalg.norm((jumped - seen0)[:2] - (-0.5, 0.3)) < 0.15  # the jump, before Hold has moved
    assert np.allclose((seen1 - seen0)[:2], (0.0, 0.0), atol=0.1)  # back on its hold point, as it sees it
    assert np.allclose((true1 - true0)[:2], (0.5, -0.3), atol=0.1)  # by truly moving minus the delta


def test_a_ugv_brake_stops_it_at_that_deceleration_beyond_its_drives_limit():
    data = {
        "motion": {
            "segments": [{"type": "constant", "speed_m_s": 1.0, "duration_s": 3600}],
            "start": {"at_s": 0.0},
        }
    }
    w = world(ugv=data, faults=[{"type": "ugv_brake", "when": {"at_s": 5.0}, "decel_m_s2": 2.5}])
    run_until(w, lambda: w.time_s >= 5.0, 10, "the brake")
    assert w.ugv_body.speed_m_s == pytest.approx(1.0, abs=0.01)
    w.run_for(0.2)
    assert w.ugv_body.speed_m_s == pytest.approx(0.5, abs=0.05)  # 2.5 m/s^2 (its drive: 1 m/s^2)
    w.run_for(2.0)
    assert w.ugv_body.speed_m_s == 0.0


def test_a_ugv_turn_turns_it_at_that_rate_for_its_duration():
    data = {
        "motion": {
            "segments": [{"type": "constant", "speed_m_s": 1.0, "duration_s": 3600}],
            "start": {"at_s": 0.0},
        }
    }
    w = world(
        ugv=data, faults=[{"type": "ugv_turn", "when": {"at_s": 2.0}, "rate_deg_s": 20.0, "duration_s": 3.0}]
    )
    run_until(w, lambda: w.time_s >= 2.0, 10, "the turn")
    h0 = w.ugv_body.heading_rad
    w.run_for(3.0)
    h1 = w.ugv_body.heading_rad
    w.run_for(2.0)
    assert math.degrees(h1 - h0) == pytest.approx(60.0, abs=4.0)
    assert math.degrees(w.ugv_body.heading_rad - h1) == pytest.approx(0.0, abs=3.0)


def test_a_gust_pushes_a_hovering_uav_downwind():
    calm = airborne(world())
    gusty = airborne(
        world(faults=[{"type": "gust", "when": {"at_s": 30.0}, "north_m_s": 4.0, "duration_s": 1.5}])
    )
    for w in (calm, gusty):
        run_until(w, lambda w=w: w.time_s >= 31.0, 20, "in the gust")
    assert gusty.uav_body.truth.pos_ned_m[0] - calm.uav_body.truth.pos_ned_m[0] > 0.1


def test_a_pilot_takeover_switches_the_uav_to_the_pilots_mode():
    w = airborne(world(faults=[{"type": "pilot_takeover", "when": {"at_s": 30.0}, "mode": "AUTO.LAND"}]))
    run_until(w, lambda: w.time_s >= 30.1, 20, "the takeover")
    assert w.uav.nav_mode is FlightMode.LAND


def test_a_lost_link_freezes_what_the_vehicle_reports_in_process():
    w = world(faults=[{"type": "link_loss", "target": "uav", "when": {"at_s": 1.0}, "duration_s": 1.0}])
    uav = SimVehicle(w, "uav")
    stamps = []
    for _ in range(250):
        w.run_for(0.01)
        stamps.append(uav.reported().t_s)
    assert max(stamps[95:195]) <= 1.01 and stamps[-1] > 2.4  # stale through the loss, fresh after it


@pytest.mark.parametrize("target", ["uav", "ugv"])
def test_a_lost_link_is_seen_stale_by_the_app_within_half_a_second(target):
    """The app's own check (actions/common.StaleWatch, on the app's view of the vehicle) fails the
    action 0.5 s after the last report that got through, never sooner; the fault fires at 1 s."""
    w = world(faults=[{"type": "link_loss", "target": target, "when": {"at_s": 1.0}, "duration_s": 2.0}])

    class WorldClock:
        def now(self) -> float:
            return w.time_s

    vehicle = InProcessVehicle(w, target)
    watch, seen_stale_s = StaleWatch(vehicle, WorldClock()), None
    while seen_stale_s is None and w.time_s < 3.0:
        w.run_for(0.01)
        vehicle.mavsdk_tick(w.time_s)
        try:
            watch.check(vehicle.state())
        except ActionError as err:
            assert "telemetry stale for more than 0.5 s" in str(err)
            seen_stale_s = w.time_s
    assert _fired(w, "link_loss") == pytest.approx(1.0, abs=0.011)
    assert seen_stale_s is not None and STALE_TELEMETRY_S == 0.5
    assert 1.0 + 0.5 - 0.05 <= seen_stale_s <= 1.0 + 0.5 + 0.03, seen_stale_s  # its last report: 10-50 ms old


def _packet_loss(at_s: float, duration_s: float, fraction: float) -> dict:
    return {"type": "packet_loss", "target": "uav", "when": {"at_s": at_s}, "duration_s": duration_s,
            "fraction": fraction}  # fmt: skip


def test_packet_loss_loses_that_share_of_the_reports_in_process_for_its_duration_only():
    w = world(faults=[_packet_loss(1.0, 2.0, 0.3)])
    uav, ugv = SimVehicle(w, "uav"), SimVehicle(w, "ugv")
    fresh = {"before": [], "during": [], "after": [], "ugv": []}
    for _ in range(400):
        w.run_for(0.01)
        phase = "before" if w.time_s < 1.0 else "during" if w.time_s < 3.0 else "after"
        fresh[phase].append(uav.reported().t_s == w.time_s)
        fresh["ugv"].append(ugv.reported().t_s == w.time_s)
    share = {k: sum(v) / len(v) for k, v in fresh.items()}
    assert share["before"] == 1.0 and share["after"] == 1.0 and share["ugv"] == 1.0, share
    assert 0.6 < share["during"] < 0.8, share  # 0.3 of them lost
    assert all(uav.reported() is uav.reported() for _ in range(5))  # one draw a tick, not a call


def test_packet_loss_drops_that_share_of_the_setpoints_in_process():
    w = world(faults=[_packet_loss(0.0, 60.0, 0.5)])
    uav = SimVehicle(w, "uav")
    w.run_for(0.01)
    arrived = 0
    for _ in range(400):
        before = w.uav._sp_last_s
        uav.velocity_setpoint((0.0, 0.0, 0.0), 0.0)
        arrived += w.uav._sp_last_s != before
        w.run_for(0.01)
    assert 0.4 < arrived / 400 < 0.6


def test_a_link_lost_both_ways_hears_nothing_and_px4s_offboard_loss_acts():
    fault = {
        "type": "link_loss",
        "target": "uav",
        "when": {"at_s": 40.0},
        "duration_s": 3.0,
        "both_ways": True,
    }
    w = airborne(world(faults=[fault]))
    uav = SimVehicle(w, "uav")
    for _ in range(20):
        uav.velocity_setpoint((0.0, 0.0, 0.0), 0.0)
        w.run_for(0.05)
    assert uav.set_mode(FlightMode.OFFBOARD).result.name == "ACCEPTED"
    while w.time_s < 40.1:
        uav.velocity_setpoint((0.0, 0.0, 0.0), 0.0)
        w.run_for(0.05)
    assert uav.set_mode(FlightMode.HOLD).result is None and w.uav.nav_mode is FlightMode.OFFBOARD  # unheard
    for _ in range(30):  # 1.5 s of setpoints that never arrive: COM_OF_LOSS_T (1 s) passes
        uav.velocity_setpoint((0.0, 0.0, 0.0), 0.0)
        w.run_for(0.05)
    assert w.uav.nav_mode is FlightMode.POSCTL  # PX4's offboard-loss failsafe (COM_OBL_RC_ACT 0)


def td(**kw):
    base = {
        "time_s": 10.0,
        "on_ugv_deck": True,
        "rel_speed_m_s": 0.4,
        "tilt_deg": 2.0,
        "ugv_clearance_m": 0.0,
    }
    return {**base, **kw}


@pytest.mark.parametrize(
    ("touchdowns", "grounded", "on_deck", "away", "expected"),
    [
        ([td()], True, True, 10.0, "landed_on_deck"),
        ([td(on_ugv_deck=False, ugv_clearance_m=3.0)], True, False, 10.0, "landed_on_ground"),
        ([], False, False, 10.0, "hovering"),
        ([td(rel_speed_m_s=1.3)], True, True, 10.0, "unsafe"),  # onto the deck too hard
        ([td(tilt_deg=35.0)], True, True, 10.0, "unsafe"),
        ([td(on_ugv_deck=False, ugv_clearance_m=0.2)], True, False, 10.0, "unsafe"),  # beside the deck
        ([td(on_ugv_deck=False, rel_speed_m_s=2.5, ugv_clearance_m=5.0)], True, False, 10.0, "unsafe"),
        ([], False, False, 60.0, "unsafe"),  # gone far from the UGV
    ],
)
def test_the_outcome_of_a_flight(touchdowns, grounded, on_deck, away, expected):
    verdict, why = outcome(touchdowns, grounded, on_deck, away)
    assert verdict == expected and bool(why) == (expected == "unsafe"), why


def test_the_report_names_the_outcome_and_every_fault_with_when_it_fired():
    w = airborne(world(faults=EXAMPLES[1:3]))
    report = w.recorder.report()
    assert report["uav"]["outcome"] == "hovering"
    assert [f["type"] for f in report["faults"]] == ["camera_freeze", "camera_black"]
    assert report["faults"][0]["fired_s"] is None  # never below 2 m near the marker


def test_a_trial_the_app_does_not_end_within_its_own_timeouts_is_hung(monkeypatch):
    """Lockstep's bound is the mission's action timeouts and the emergency's: a run still going then
    is hung (here the bound is cut to 3 s, a run that cannot end so soon)."""
    mission = load_mission(MISSION)
    monkeypatch.setattr("offboard_lander.trial.EMERGENCY_MAX_S", 3.0 - mission.timeouts_s)
    report = run_trial(parse_world({}), mission)
    assert report["uav"]["outcome"] == "hung" and report["lander"]["hung"]
    assert report["sim_time_s"] < 3.0 + 3.5  # the bound, and the world's run on after the app


def test_the_vision_pipeline_calls_a_repeated_image_frozen_not_a_tag_standing_still():
    w = _over_the_marker([{"type": "camera_freeze", "when": {"at_s": 0.3}, "duration_s": 0.5}])
    pipeline = vision_pipeline(load_mission(MISSION), in_thread=False)
    reasons = []
    for f in _frames(w, 1.2):
        pipeline.poses.add(VehiclePose(f.capture_time_s, 0.0, 0.0, 0.0, (0.0, 0.0, -2.0)))
        result = asyncio.run(pipeline.process(Frame(f.seq, f.capture_time_s, f.image, TimeBase.VEHICLE)))
        reasons.append((f.capture_time_s, result.reason))
    frozen = [t for t, r in reasons if r == FROZEN_REASON]
    assert frozen and min(frozen) > 0.3 and max(frozen) < 0.81  # every repeat of the first frozen image
    assert all(r == "tag" for t, r in reasons if t < 0.3 or t > 0.85)


def test_a_frame_of_another_size_than_the_calibration_is_never_measured():
    """A camera that changes its resolution would have its tags placed by the wrong intrinsics."""
    w = _over_the_marker([])
    pipeline = vision_pipeline(load_mission(MISSION), in_thread=False)
    f = next(iter(_frames(w, 0.1)))
    pipeline.poses.add(VehiclePose(f.capture_time_s, 0.0, 0.0, 0.0, (0.0, 0.0, -2.0)))
    bigger = cv2.resize(f.image, (1280, 960))  # the same view, twice the pixels: the tag would be "nearer"
    results = [asyncio.run(pipeline.process(Frame(f.seq, f.capture_time_s, image, TimeBase.VEHICLE)))
               for image in (bigger, f.image)]  # fmt: skip
    assert [r.reason for r in results] == [WRONG_SIZE_REASON, "tag"]
    assert results[0].observation is None


def test_a_corrupt_frame_is_no_detection_and_the_next_good_one_is_measured():
    """A frame the source cannot decode (a torn JPEG on the wire) is a frame without a tag, never
    the end of the stream."""
    w = _over_the_marker([])
    pipeline = vision_pipeline(load_mission(MISSION), in_thread=False)
    good = [Frame(f.seq, f.capture_time_s, f.image, TimeBase.VEHICLE) for f in _frames(w, 0.2)][:2]
    for f in good:
        pipeline.poses.add(VehiclePose(f.capture_time_s, 0.0, 0.0, 0.0, (0.0, 0.0, -2.0)))

    class Torn:  # a good frame, a corrupt one, a good one
        def __init__(self):
            self.items = [
                good[0],
                FrameDecodeError("a frame of 1000 bytes is not a decodable image"),
                good[1],
            ]

        async def read(self, timeout_s):
            item = self.items.pop(0)
            if isinstance(item, Exception):
                raise item
            return item

    async def three():
        out = []
        async for result in pipeline.results(Torn()):
            out.append(result)
            if len(out) == 3:
                return out

    results = asyncio.run(three())
    assert [r.reason for r in results] == ["tag", UNDECODABLE_REASON, "tag"]
    assert results[1].observation is None and results[2].observation is not None


@pytest.mark.parametrize(
    "fault",
    [
        {"type": "camera_freeze", "when": {"below_height_m": 2.0}, "duration_s": 1.0},
        {"type": "camera_black", "when": {"below_height_m": 2.0}, "duration_s": 1.0},
        {"type": "camera_drop", "when": {"below_height_m": 2.0}, "duration_s": 1.0},
        {"type": "camera_drop", "when": {"below_height_m": 2.0}, "duration_s": 2.5},  # reads time out
    ],
    ids=lambda f: f"{f['type']}_{f['duration_s']}",
)
def test_a_camera_fault_low_in_the_descent_ends_on_the_deck(fault):
    """A second without the camera at 2 m: the landing coasts, climbs, re-acquires; it lands on the
    deck, never beside it."""
    motion = {"segments": [{"type": "constant", "speed_m_s": 0.4, "duration_s": 3600}]}
    world_cfg = parse_world({"ugv": {"motion": motion}, "seed": 3, "faults": [fault]})
    report = run_trial(world_cfg, load_mission(MISSION))
    assert report["faults"][0]["fired_s"] is not None
    why = (report["uav"]["unsafe_because"], report["lander"]["error"])
    assert report["uav"]["outcome"] == "landed_on_deck", why
    assert report["metrics"]["touchdown_error_m"] < 0.15


def _fault_matrix():
    return fault_rows


def test_the_fault_matrix_draws_valid_faults_the_same_for_the_same_seed():
    fm = _fault_matrix()
    for kind in fm.FAULTS:
        drawn = [fm.fault_for(kind, seed) for seed in range(1, 21)]
        assert drawn == [fm.fault_for(kind, seed) for seed in range(1, 21)]  # reproducible
        assert len({json.dumps(d, sort_keys=True) for d in drawn}) >= 18  # and drawn per seed (rounded)
        parse_world({"faults": drawn})  # every one valid
    assert fm.fault_for("none", 1) is None


def test_the_fault_matrix_goals_miss_any_unsafe_hung_or_crashed_trial_and_a_deck_rate_under_90():
    """Only an unsafe trial in the configuration fly refuses to arm with is left out of the goals."""
    fm = _fault_matrix()

    def row(fault, speed, clears=False, on_deck=20, **bad):
        return {"fault": fault, "speed_m_s": speed, "trials": 20, "landed_on_deck": on_deck,
                "clears_in_2_s": clears, "unsafe": 0, "hung": 0, "crash": 0, **bad}  # fmt: skip

    refused = next(iter(fm.REFUSED_BY_PREFLIGHT))
    assert fm.goals_met([row("none", 0.4, clears=True), row(refused, 1.0, unsafe=3)]) == []
    assert fm.goals_met([row(refused, 0.0, unsafe=1)])  # a still deck: flown, so judged
    assert fm.goals_met([row(refused, 1.0, hung=1)]) and fm.goals_met([row(refused, 1.0, crash=1)])
    assert fm.goals_met([row("gust", 0.4, clears=True, unsafe=1)])
    assert fm.goals_met([row("gust", 0.4, clears=True, on_deck=17)])  # 85 %
    assert not fm.goals_met([row("ugv_turn", 0.4, on_deck=10)])  # no deck goal for a turn


def _report(outcome="unsafe", why=(), touchdowns=(), bounces=(), strikes=(), ended_s=40.0, hung=False):
    uav = {
        "outcome": outcome, "unsafe_because": list(why), "touchdowns": list(touchdowns),
        "bounce_contacts": list(bounces), "ugv_strikes_s": list(strikes), "max_distance_from_ugv_m": 5.0,
    }  # fmt: skip
    return {"uav": uav, "lander": {"ended_s": ended_s, "hung": hung}}


@pytest.mark.parametrize(
    ("report", "while_app"),
    [
        (_report(touchdowns=[td(time_s=41.0, rel_speed_m_s=1.3)]), False),  # a hard touch after the app
        (_report(touchdowns=[td(time_s=40.0, rel_speed_m_s=1.3)]), True),  # at its very end: the app's
        (_report(touchdowns=[td(time_s=30.0)], bounces=[td(time_s=30.3, tilt_deg=40.0)]), True),  # a bounce
        (_report(strikes=[39.0]), True),
        (_report(strikes=[42.0]), False),
        (_report(hung=True, touchdowns=[td(time_s=99.0, rel_speed_m_s=1.3)]), True),  # hung: the app's
        (_report(why=["left in the air in OFFBOARD: no one flies it"]), True),
    ],
)
def test_the_fault_matrix_tells_an_unsafe_end_after_the_app_from_one_while_it_flew(report, while_app):
    assert _fault_matrix()._unsafe_while_app_flew(report) is while_app


def test_the_fault_matrix_readme_table_adds_up_a_faults_speeds_and_a_false_marker_fires_when_in_view():
    fm = _fault_matrix()
    trial = {"seed": 1, "error_m": math.nan, "land_s": math.nan, "fired_s": 1.0}
    results = [
        {**trial, "fault": "gust", "speed_m_s": 0.0, "outcome": "landed_on_deck", "error_m": 0.02},
        {**trial, "fault": "gust", "speed_m_s": 1.0, "outcome": "landed_on_deck", "error_m": 0.05},
        {**trial, "fault": "gust", "speed_m_s": 1.0, "outcome": "unsafe", "unsafe_while_app_flew": True},
        {**trial, "fault": "gust", "speed_m_s": 1.0, "outcome": "unsafe", "unsafe_while_app_flew": False},
        {**trial, "fault": "gust", "speed_m_s": 1.0, "outcome": "hung"},
    ]
    rows = fm.summarise(results)
    (line,) = [row for row in fm.markdown_by_fault(rows).splitlines() if row.startswith("| gust")]
    assert line == "| gust | 5 | 2 | 0 | 0 | 2 (1 after the app) | 1 | 0.035 / 0.050 |", (
        line
    )  # median of medians
    fast = next(r for r in rows if r["speed_m_s"] == 1.0)  # every unsafe trial misses, after the app too
    assert fm.goals_met([{**fast, "hung": 0, "clears_in_2_s": False}]) == [
        "gust at 1.0 m/s: 2 unsafe, 0 hung, 0 crashed"
    ]
    unseen = {"type": "false_marker", "fired_s": 0.0, "first_in_view_s": None}
    assert fm._fired_s(unseen) is None and fm._fired_s({**unseen, "first_in_view_s": 12.5}) == 12.5
    assert fm._fired_s({"type": "gust", "fired_s": 3.0}) == 3.0


def test_a_height_trigger_waits_for_the_flight_not_the_rest_on_the_deck_before_it():
    w = world(
        uav={"start": {"on_ugv": True}},
        ugv={"motion": None, "start": {"north_m": 0.0}},
        faults=[{"type": "gust", "when": {"below_height_m": 2.0}, "duration_s": 1.0, "north_m_s": 1.0}],
    )
    w.run_for(3.0)  # on the deck, 0 m above it, at the marker
    assert _fired(w, "gust") is None


def test_a_height_trigger_fires_coming_down_through_it_not_climbing_away():
    w = world(
        uav={"start": {"on_ugv": True}},
        ugv={"motion": None, "start": {"north_m": 0.0}},
        faults=[{"type": "gust", "when": {"below_height_m": 2.0}, "duration_s": 1.0, "north_m_s": 1.0}],
    )
    airborne(w, 5.0)  # up through 2 m near the marker
    assert _fired(w, "gust") is None
    w.uav.params.set("MPC_LAND_SPEED", 0.7)
    assert w.uav.land().name == "ACCEPTED"
    run_until(w, lambda: _fired(w, "gust") is not None, 30, "the gust on the way down")
    assert w.ugv_body.shape.height_m + 1.9 < -w.uav_body.truth.pos_ned_m[2] < w.ugv_body.shape.height_m + 2.0


@pytest.mark.parametrize("kind", ["camera_freeze", "camera_drop"])
def test_a_camera_dead_for_longer_than_its_outage_fails_the_landing_safely(kind):
    """8 s stuck or silent at 2 m: the landing coasts, climbs, then fails on the camera (not on the
    tag) and the emergency holds and lands; nothing unsafe."""
    motion = {"segments": [{"type": "constant", "speed_m_s": 0.4, "duration_s": 3600}]}
    fault = {"type": kind, "when": {"below_height_m": 2.0}, "duration_s": 8.0}
    report = run_trial(
        parse_world({"ugv": {"motion": motion}, "seed": 3, "faults": [fault]}), load_mission(MISSION)
    )
    assert "no live frame" in (report["lander"]["error"] or ""), report["lander"]["error"]
    assert report["uav"]["outcome"] in ("landed_on_ground", "landed_on_deck", "hovering"), report["uav"]


def test_a_bounce_is_judged_as_any_touchdown_and_the_tilt_is_the_one_at_contact():
    """A hop off the deck's edge and a fall beside it: the bounce's own contact makes it unsafe; the
    tilt reported is the attitude as it touched, not the level pose it settles into."""
    w = world()
    deck = w._surface_at(w.ugv_body.north_m, w.ugv_body.east_m)
    w.recorder.touchdown(10.0, Contact(deck, (0.0, 0.0, 0.4), tilt_deg=35.0))
    w.recorder.liftoff(10.1)
    w.recorder.touchdown(10.4, Contact(GROUND, (0.0, 0.0, 2.8)))  # 0.3 s later: a bounce
    td = w.recorder.touchdowns
    assert len(td) == 1 and td[0].bounces == 1 and td[0].tilt_deg == 35.0
    verdict, why = w.recorder.outcome()
    assert verdict == "unsafe" and any("2.80 m/s" in y for y in why) and any("tilted" in y for y in why), why


@pytest.mark.parametrize(("beyond_edge_m", "struck"), [(0.3, True), (0.45, False)])
def test_the_uavs_footprint_beside_the_deck_lower_than_its_top_has_hit_the_ugv(beyond_edge_m, struck):
    """The x500's rotors span 0.75 m: on the ground with its centre 0.3 m past the deck's front edge
    it is under the deck (it hit the UGV, or the UGV ran into it); 0.45 m past, clear of it."""
    half_length_m = 0.99 / 2  # the default world's UGV, at 30 m north, heading north
    w = world(uav={"start": {"on_ugv": False, "north_m": 30.0 + half_length_m + beyond_edge_m}})
    assert w.recorder.uav_radius_m == 0.75 / 2
    w.run_for(0.1)
    verdict, why = w.recorder.outcome()
    assert bool(w.recorder.ugv_strikes_s) == struck, w.recorder.ugv_strikes_s
    assert (verdict == "unsafe") == struck and (not struck or "hit the UGV beside its deck" in why[0]), why


@pytest.mark.parametrize(
    ("strikes", "offboard", "grounded", "expected"),
    [
        ((12.5,), False, True, "unsafe"),  # hit the UGV's side, then landed clear of it
        ((), True, False, "unsafe"),  # the app gone, the UAV in the air in OFFBOARD: no one flies it
        ((), False, False, "hovering"),  # in the air, in a mode of PX4's own
        ((), True, True, "landed_on_ground"),  # OFFBOARD on the ground (armed, idle): nothing flies
    ],
)
def test_a_strike_or_a_uav_left_flying_in_offboard_is_unsafe(strikes, offboard, grounded, expected):
    touchdowns = [td(on_ugv_deck=False, ugv_clearance_m=3.0)] if grounded else []
    verdict, why = outcome(touchdowns, grounded, False, 10.0, strikes, offboard)
    assert verdict == expected and bool(why) == (expected == "unsafe"), why


@pytest.mark.parametrize(
    ("fault", "px4_mode", "ends"),
    [
        (
            {"type": "battery_critical"},
            "AUTO.LOITER",
            "hovering",
        ),  # PX4's failsafe: Hold for 5 s, then Return
        ({"type": "pilot_takeover", "mode": "AUTO.LOITER"}, "AUTO.LOITER", "hovering"),
        # PX4 lands straight down, the deck drives on: where it lands is the pilot's doing
        ({"type": "pilot_takeover", "mode": "AUTO.LAND"}, "AUTO.LAND", None),
    ],
)
def test_a_battery_failsafe_or_a_pilot_in_the_descent_wins_and_the_app_sends_nothing_more(
    fault, px4_mode, ends
):
    """At 1.5 m over the moving deck, in DESCEND: the app ends its control with the mode change (no
    setpoint, no emergency command after it) and PX4's mode is the one the vehicle ends in."""
    motion = {"segments": [{"type": "constant", "speed_m_s": 0.4, "duration_s": 3600}]}
    faults = [{**fault, "when": {"below_height_m": 1.5}}]
    report = run_trial(
        parse_world({"seed": 3, "ugv": {"motion": motion}, "faults": faults}), load_mission(MISSION)
    )
    fired_s = report["faults"][0]["fired_s"]
    phases = [e for e in report["lander"]["timeline"] if e["t_s"] <= fired_s]
    assert fired_s is not None and phases[-1]["phase"] == "descend", (fired_s, phases[-1:])
    assert "taken over" in report["lander"]["error"], report["lander"]["error"]
    assert report["lander"]["emergency"] == ["uav: left to whoever took it over, nothing sent"]
    assert report["uav"]["last_setpoint_s"] <= fired_s + 0.03  # the setpoints stopped with it
    assert report["uav"]["final_mode"] == px4_mode, report["uav"]["final_mode"]
    assert ends is None or report["uav"]["outcome"] == ends, report["uav"]
