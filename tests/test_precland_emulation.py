"""The simulator's PX4 precision landing and landing-target estimator, against PX4's own rules
(src/modules/navigator/precland.cpp, src/modules/landing_target_estimator/, mavlink_receiver.cpp)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sim_helpers import airborne, run_until, texts, world
from test_mavlink_endpoint import cmd, decode, endpoint, send

from sim_autopilot.landing_target_estimator import IrlockReport, LandingTargetEstimator
from sim_autopilot.mavlink import px4_modes
from sim_autopilot.modes import CommandResult, FlightMode, LandedState
from sim_autopilot.params import Params
from sim_autopilot.precland import PrecisionLand, PrecState, TargetPose


def _states(pl: PrecisionLand) -> list[PrecState]:
    return [s for _, s in pl.transitions]


class Hover:
    """A vehicle that goes where precland's setpoint says at once (the state machine alone)."""

    def __init__(self, pl: PrecisionLand, pos=(0.0, 0.0, -6.0)):
        self.pl, self.pos, self.t = pl, list(pos), 0.0
        pl.activate(0.0, self.pos, (0.0, 0.0, 0.0))

    def run(self, seconds: float, target=None, follow: bool = True, landed: bool = False) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t += 0.01
            if target is not None:
                self.pl.target(TargetPose(self.t, target))
            sp = self.pl.step(self.t, self.pos, (0.0, 0.0, 0.0), landed)
            if follow:
                self.pos[:2] = list(sp.ne_m)
                if not sp.land:
                    self.pos[2] = sp.down_m


def test_a_seen_target_is_approached_at_height_then_descended_onto_after_2_s_within_the_box():
    pl = PrecisionLand(Params())
    v = Hover(pl)
    v.run(1.0, target=(1.5, -0.5, 0.0))
    assert pl.state is PrecState.HORIZONTAL_APPROACH and not pl.sp.land
    assert pl.sp.down_m == pytest.approx(-6.0)  # the height it entered with
    v.run(6.0, target=(1.5, -0.5, 0.0))
    assert pl.state is PrecState.DESCEND_ABOVE_TARGET and pl.sp.land
    assert pl.sp.ne_m == pytest.approx((1.5, -0.5))
    v.run(0.2, target=(1.5, -0.5, 0.0), landed=True)
    assert _states(pl) == ["start", "horizontal_approach", "descend_above_target", "done"]


def test_the_approach_setpoint_is_slew_limited_to_cruise_speed():
    p = Params()
    pl = PrecisionLand(p)
    v = Hover(pl)
    prev, fastest = (0.0, 0.0), 0.0
    for _ in range(40):
        v.run(0.05, target=(30.0, 0.0, 0.0))
        fastest = max(fastest, math.dist(pl.sp.ne_m, prev) / 0.05)
        prev = pl.sp.ne_m
    assert 0.5 * p["MPC_XY_CRUISE"] < fastest <= p["MPC_XY_CRUISE"] + 1e-6


def test_a_target_never_in_the_box_is_never_descended_onto():
    """PX4 descends only within PLD_HACC_RAD on each axis: a vehicle 0.3 m behind stays up."""
    pl = PrecisionLand(Params())
    v = Hover(pl)
    for _ in range(300):  # the target moves on, 0.3 m ahead of wherever the vehicle got to
        v.run(0.05, target=(v.pos[0] + 0.3, v.pos[1], 0.0))
    assert v.pos[0] > 5.0  # it followed ...
    assert PrecState.DESCEND_ABOVE_TARGET not in _states(pl)  # ... and never descended
    v.run(3.0, target=(v.pos[0] + 0.1, v.pos[1], 0.0))  # within the box: it does
    assert pl.state is PrecState.DESCEND_ABOVE_TARGET


def test_no_target_searches_at_pld_srch_alt_then_falls_back_to_a_plain_land():
    p = Params()
    pl = PrecisionLand(p)
    v = Hover(pl)
    v.run(2.5)
    assert pl.state is PrecState.SEARCH and pl.sp.down_m == -p["PLD_SRCH_ALT"]
    v.run(p["PLD_SRCH_TOUT"] + 0.5)
    assert pl.state is PrecState.FALLBACK and pl.sp.land


def test_a_target_lost_over_it_restarts_then_after_pld_max_srch_falls_back():
    p = Params()
    pl = PrecisionLand(p)
    v = Hover(pl)
    for _ in range(int(p["PLD_MAX_SRCH"])):
        v.run(3.0, target=(0.1, 0.1, 0.0))  # approached, descending
        v.run(p["PLD_BTOUT"] + 0.5, follow=False)  # then lost over it: START again
        assert pl.state is PrecState.START
    assert _states(pl).count(PrecState.START) == 1 + p["PLD_MAX_SRCH"]  # the first, and the re-entries
    v.run(3.0, target=(0.1, 0.1, 0.0))
    v.run(p["PLD_BTOUT"] + 0.5, follow=False)  # one loss too many
    assert pl.state is PrecState.FALLBACK and pl.sp.land


def _lte_run(lte, seconds, t0, target_rel_ne, dist_m=5.0, every_s=0.05, pos=(0.0, 0.0, -5.0)):
    out, t = [], t0
    while t < t0 + seconds - 1e-9:
        t += 0.01
        if round(t / every_s, 6).is_integer():
            # level, yaw 0: sensor x is body right (east), sensor y body aft (south)
            lte.report(IrlockReport(t, target_rel_ne[1] / dist_m, -target_rel_ne[0] / dist_m))
        pose = lte.step(t, np.eye(3), np.array(pos), np.zeros(3), dist_m)
        if pose is not None:
            out.append(pose)
    return out, t


def test_the_estimator_publishes_the_targets_absolute_position_from_its_angles():
    lte = LandingTargetEstimator(Params())
    poses, _ = _lte_run(lte, 2.0, 0.0, (1.2, -0.8))
    assert poses, "nothing published"
    assert poses[-1].pos_ned_m == pytest.approx((1.2, -0.8, 0.0), abs=1e-3)


def test_the_estimator_needs_a_distance_sensor_and_refuses_outliers():
    lte = LandingTargetEstimator(Params())
    for i in range(100):
        t = 0.02 * (i + 1)
        lte.report(IrlockReport(t, 0.1, 0.1))
        assert lte.step(t, np.eye(3), np.zeros(3), np.zeros(3), None) is None  # no range: nothing
    poses, t = _lte_run(lte, 2.0, 2.0, (0.5, 0.5))
    assert poses
    before = [f.x.copy() for f in lte._filters]
    lte.report(IrlockReport(t + 0.02, 5.0, 5.0))  # 25 m off at 5 m: chi-square far beyond 3.84
    assert lte.step(t + 0.02, np.eye(3), np.zeros(3), np.zeros(3), 5.0) is None
    assert lte._filters is not None  # refused, not a new start
    for f, was in zip(lte._filters, before, strict=True):
        assert abs(f.x[0] - was[0]) < 0.01  # the outlier moved neither axis (the prediction only)


def test_precland_over_mavlink_modes_reports_and_landing_target_forms():
    w = airborne(world(), 6.0)
    w, ep = endpoint(w)
    out = send(ep, w, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 9))
    assert out[0].result == CommandResult.ACCEPTED and w.uav.mode is FlightMode.PRECLAND
    assert px4_modes.custom_mode(FlightMode.PRECLAND) == 0x09040000  # PX4's AUTO / PRECLAND
    assert px4_modes.base_mode(FlightMode.PRECLAND, armed=True) == 157
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    here = w.uav.est.pos_ned_m
    other = gcs.landing_target_encode(0, 0, mavlink.MAV_FRAME_BODY_FRD, 0, 0, 0, 0, 0, 1, 2, 3,
                                      [1, 0, 0, 0], 3, 1)  # fmt: skip
    texts(w)
    assert decode(ep.receive(other.pack(gcs), w.time_s, 0.0)) == []
    assert any("coordinate frame 12 unsupported" in t for t in texts(w))  # refused, said
    target = (float(here[0]) + 0.1, float(here[1]) - 0.1, 0.0)

    def feed() -> bool:
        msg = gcs.landing_target_encode(0, 16, mavlink.MAV_FRAME_LOCAL_NED, 0, 0, 0, 0, 0, *target,
                                        [1, 0, 0, 0], 3, 1)  # fmt: skip
        ep.receive(msg.pack(gcs), w.time_s, 0.0)
        return w.uav.landed_state is LandedState.LANDING

    run_until(w, feed, 10.0, "descending onto the target")
    run_until(w, lambda: (feed(), not w.uav.armed)[1], 60.0, "landed on the target, disarmed")
    assert math.dist(w.uav_body.truth.pos_ned_m[:2], target[:2]) < 0.3  # (no estimator error here)
    assert w.uav.precland.state is PrecState.DONE


def test_px4s_nav_precland_command_enters_the_mode_too():
    w = airborne(world(), 5.0)
    w, ep = endpoint(w)
    [ack] = send(ep, w, cmd(23))  # PX4's VEHICLE_CMD_NAV_PRECLAND (MAVLink's number 23)
    assert ack.result == CommandResult.ACCEPTED and w.uav.nav_mode is FlightMode.PRECLAND
    assert w.uav.precland.state is PrecState.START
