"""What counts as landed on the deck (sim_autopilot/outcome.py's not_landed_because, from the truth
recorder's touchdowns): the footprint inside the deck, at most 0.5 m/s, level, still there 2 s on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard_lander.bench import landing_rows
from sim_autopilot.multicopter import Contact
from sim_autopilot.outcome import not_landed_because
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world

GOOD = {
    "on_ugv_deck": True, "footprint_on_deck": True, "rel_speed_m_s": 0.3, "tilt_deg": 2.0,
    "on_deck_after_s": True,
}  # fmt: skip


def test_a_gentle_level_touchdown_inside_the_deck_that_stays_is_a_landing():
    assert not_landed_because(GOOD) == []


def test_each_criterion_alone_makes_it_no_landing():
    cases = {
        "on_ugv_deck": (False, "off the deck"),
        "footprint_on_deck": (False, "footprint over the deck's edge"),
        "rel_speed_m_s": (0.6, "touched at 0.60 m/s"),
        "tilt_deg": (35.0, "tilted 35 deg"),
        "on_deck_after_s": (False, "not on the deck 2 s later"),
    }
    for field, (value, reason) in cases.items():
        assert not_landed_because({**GOOD, field: value}) == [reason], field
    assert not_landed_because({**GOOD, "on_deck_after_s": None}) == ["the run ended within 2 s of it"]
    assert not_landed_because({**GOOD, "bounce_rel_speed_m_s": 0.7}) == ["touched at 0.70 m/s"]
    assert not_landed_because(None) == ["no touchdown"]


def _resting_world() -> World:
    """The UAV at rest on the standing UGV's deck (the world's start), disarmed."""
    w = World(parse_world({"ugv": {"motion": None}}))
    w.run_for(0.1)
    return w


def _touch(w: World, right_m: float, yaw_deg: float = 0.0) -> dict:
    """A touchdown recorded with the UAV ``right_m`` right of the deck's centre, its nose ``yaw_deg``."""
    tr = w.uav_body.truth
    b = w.ugv_body
    tr.pos_ned_m[:2] = b.deck_point_ned(0.0, right_m)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    tr.rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    w.recorder.touchdown(w.time_s, Contact(tr.surface, (0.0, 0.0, 0.2), 1.0))
    return w.recorder.touchdowns[-1]


def test_the_footprint_is_the_x500s_motors_inside_the_decks_rectangle():
    """The Husky's deck is 0.67 m wide, the x500's motors 0.174 m from its centre along each axis: its
    centre may be 0.16 m off the deck's centre line, nose ahead, and 0.09 m turned 45 degrees."""
    w = _resting_world()
    assert w.uav_body.truth.surface.name == "ugv_deck"
    assert _touch(w, 0.15).footprint_on_deck
    assert not _touch(w, 0.17).footprint_on_deck  # the centre still over the deck, a motor beyond it
    assert _touch(w, 0.08, yaw_deg=45.0).footprint_on_deck
    assert not _touch(w, 0.11, yaw_deg=45.0).footprint_on_deck


def test_still_on_the_deck_2_s_later_is_seen_at_2_s_not_before():
    w = _resting_world()
    td = w.recorder.touchdowns
    w.recorder.touchdown(w.time_s, Contact(w.uav_body.truth.surface, (0.0, 0.0, 0.2), 1.0))
    w.run_for(1.9)
    assert td[-1].on_deck_after_s is None
    w.run_for(0.2)
    assert td[-1].on_deck_after_s is True
    w.recorder.touchdown(w.time_s, Contact(w.uav_body.truth.surface, (0.0, 0.0, 0.2), 1.0))
    tr = w.uav_body.truth
    w.run_for(1.0)
    tr.grounded, tr.pos_ned_m[2] = False, tr.pos_ned_m[2] - 1.0  # gone from the deck within the 2 s
    w.recorder.sample(w.time_s + 1.05)
    assert td[-1].on_deck_after_s is False


def test_a_hop_off_the_deck_and_back_within_the_2_s_is_not_still_on_it():
    """Lifted off for longer than a bounce (0.5 s) and down again before the check: not a landing
    that stayed, though the UAV is on the deck at 2 s."""
    w = _resting_world()
    rec = w.recorder
    rec.touchdown(w.time_s, Contact(w.uav_body.truth.surface, (0.0, 0.0, 0.2), 1.0))
    first = rec.touchdowns[-1]
    w.run_for(0.6)
    rec.liftoff(w.time_s)
    w.run_for(0.8)
    rec.touchdown(w.time_s, Contact(w.uav_body.truth.surface, (0.0, 0.0, 0.2), 1.0))
    assert rec.touchdowns[-1] is not first  # a new touchdown, not a bounce
    w.run_for(0.7)
    assert first.on_deck_after_s is False


def test_the_benchmarks_error_is_over_all_trials_with_the_failures_beside_it():
    """A row of 20: 17 landed 0.01-0.03 m off, one off the deck 0.6 m away, one that never touched
    down, one crashed: the median is the 20's, the p95 infinite, each failure counted by its reason."""
    bench = landing_rows
    row = next(iter(bench.ROWS))
    landed = [
        {"row": row, "preset": "default", "success": True, "not_landed_because": [], "touchdown_error_m": e,
         "land_to_touchdown_s": 14.0}
        for e in np.linspace(0.01, 0.03, 17)
    ]  # fmt: skip
    off = {"row": row, "preset": "default", "success": False, "not_landed_because": ["off the deck"],
           "touchdown_error_m": 0.6, "land_to_touchdown_s": 15.0}  # fmt: skip
    never = {**off, "not_landed_because": ["no touchdown"], "touchdown_error_m": math.nan}
    crashed = {"row": row, "preset": "default", "success": False, "not_landed_because": ["crashed"],
               "touchdown_error_m": math.nan}  # fmt: skip
    (summary,) = bench.summarise([*landed, off, never, crashed])
    assert summary["success"] == 17 / 20
    assert summary["touchdown_median_m"] == pytest.approx(
        np.median([*np.linspace(0.01, 0.03, 17), 0.6, 9, 9])
    )
    assert math.isinf(summary["touchdown_p95_m"])
    assert summary["failures"] == "1 off the deck, 1 no touchdown, 1 crashed"
    assert summary["land_to_touchdown_s"] == 14.0  # the landed trials' own
