"""The UAV's contact with a surface (sim_autopilot/contact.py): carried by friction, it slides when
the deck brakes harder than friction holds, bounces off a hard impact, rights itself after a tilted
touchdown and tips over after a steep one; a tipped UAV has not landed, and its flight is unsafe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_autopilot.multicopter import desaturate
from sim_autopilot.outcome import not_landed_because
from sim_autopilot.rotation import G_M_S2, exp_so3
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world

CALM = {"gust_sigma_m_s": 0.0}


def _braking_deck(decel_m_s2: float) -> tuple[float, float]:
    """The disarmed UAV on the deck at 1 m/s, the UGV braking at ``decel_m_s2``: how far it moved
    on the deck (forward), and the deck's speed left."""
    drive = {"start": {"at_s": 0.0}, "segments": [{"type": "constant", "speed_m_s": 1.0, "duration_s": 60}]}
    w = World(parse_world({"ugv": {"motion": drive}, "wind": CALM}))
    w.run_for(3.0)  # at 1 m/s, carried along
    start = w.uav_body.truth.pos_ned_m[0] - w.ugv_body.north_m
    w.ugv.brake(decel_m_s2)
    w.run_for(2.0)
    return w.uav_body.truth.pos_ned_m[0] - w.ugv_body.north_m - start, w.ugv_body.speed_m_s


def test_friction_carries_the_uav_through_a_gentle_brake_and_lets_it_slide_in_a_hard_one():
    """Friction holds up to friction x g (0.6 x 9.8 = 5.9 m/s^2): a 2 m/s^2 brake moves the UAV a
    fraction of a millimetre on the deck (its feet's give), an 8 m/s^2 one slides it forward, about
    v^2/2 x (1/(mu g) - 1/a) = 2.2 cm for a stop from 1 m/s."""
    moved_m, left = _braking_deck(2.0)
    assert left == pytest.approx(0.0, abs=1e-6) and abs(moved_m) < 0.002
    slid_m, left = _braking_deck(8.0)
    expect = 0.5 * (1 / (0.6 * G_M_S2) - 1 / 8.0)
    assert left == pytest.approx(0.0, abs=1e-6) and slid_m == pytest.approx(expect, rel=0.35)


def _drop(vel_ned_m_s: tuple[float, float, float], tilt_deg: float = 0.0) -> tuple[World, dict]:
    """The disarmed UAV let go with its lowest point 3 cm above the ground, far from the UGV, moving
    and tilted (pitched nose up): the world after 2 s, and its touchdown record."""
    w = World(parse_world({"ugv": {"motion": None}, "uav": {"start": {"on_ugv": False}}, "wind": CALM}))
    body = w.uav_body
    tr = body.truth
    tr.grounded = False
    tr.rot = exp_so3(np.array([0.0, math.radians(tilt_deg), 0.0]))
    lowest_below_cg_m = max(float((tr.rot @ p)[2]) for p in body.frame.contact_points_m())
    plane_m = body.frame.cg_above_feet_m  # the ground's contact plane, under the centre of mass at rest
    tr.pos_ned_m = np.array([10.0, 10.0, plane_m - 0.03 - lowest_below_cg_m])
    tr.vel_ned_m_s = np.array(vel_ned_m_s, dtype=float)
    w.run_for(2.0)
    return w, w.recorder.report()["uav"]["touchdowns"][0]


def test_a_gentle_touchdown_rests_and_a_hard_one_bounces():
    w, gentle = _drop((0.0, 0.0, 0.3))
    assert gentle["bounces"] == 0 and w.uav_body.truth.grounded and not gentle["tipped_over"]
    _, hard = _drop((0.0, 0.0, 2.0))
    assert hard["bounces"] >= 1 and not hard["tipped_over"]


def test_a_tilted_touchdown_rights_itself_and_a_steep_one_tips_over():
    """The feet 0.14 m out and the centre of mass 0.15 m above them: tilted 25 deg it falls back on
    all four feet; tilted 50 deg (past the 43 deg where the centre passes over its feet) it tips."""
    w, rights = _drop((0.0, 0.0, 0.3), tilt_deg=25.0)
    level_deg = math.degrees(math.acos(min(1.0, float(w.uav_body.truth.rot[2, 2]))))
    assert not rights["tipped_over"] and level_deg < 3.0
    w, tips = _drop((0.0, 0.0, 0.3), tilt_deg=50.0)
    assert tips["tipped_over"]
    assert "tipped over" in not_landed_because({**tips, "on_ugv_deck": True, "footprint_on_deck": True})
    assert w.recorder.report()["uav"]["outcome"] == "unsafe"


def test_sliding_in_fast_on_its_feet_does_not_tip_a_wide_stance_but_a_tilted_one_does():
    """Friction at the feet (0.6 x 0.15 m of height) cannot lever the centre of mass over feet 0.14 m
    out: at 3 m/s level it slides to a stop, upright; pitched 20 deg into the ground as well, the
    leading feet dig in and it tips."""
    w, level = _drop((3.0, 0.0, 0.3))
    assert not level["tipped_over"] and 0.3 < w.uav_body.truth.pos_ned_m[0] - 10.0 < 1.2
    _, tilted = _drop((3.0, 0.0, 0.3), tilt_deg=-20.0)
    assert tilted["tipped_over"]


def test_at_low_thrust_the_mixer_has_little_torque_and_at_full_thrust_it_lowers_the_collective():
    """PX4's mixer without airmode: no motor under zero (roll and pitch scaled down), none over full
    (the collective lowered); yaw gets what is left."""
    thrust, (tx, ty, tz) = desaturate(0.12, (1.0, 0.0, 0.5))  # MPC_THR_MIN, a full roll asked
    assert thrust == 0.12 and tx == pytest.approx(0.24) and ty == 0.0 and tz == 0.0
    thrust, torque = desaturate(0.5, (0.3, -0.2, 0.1))  # hovering: all of it
    assert thrust == 0.5 and torque == (0.3, -0.2, 0.1)
    thrust, (tx, ty, tz) = desaturate(0.95, (0.4, 0.2, 0.0))
    assert thrust == pytest.approx(0.7) and (tx, ty) == (0.4, 0.2)
    assert desaturate(0.0, (0.5, 0.5, 0.5)) == (0.0, (0.0, 0.0, 0.0))
