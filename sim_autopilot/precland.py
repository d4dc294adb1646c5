"""PX4's precision landing (AUTO.PRECLAND), the navigator's state machine, ported.

From src/modules/navigator/precland.cpp (PX4-Autopilot main of 2025-02; unchanged since 2024-10).
Entered as a mode (the commander's AUTO_PRECLAND) it is always "required": the navigator sets that
mode every cycle (src/modules/navigator/navigator_main.cpp). It runs at the navigator's 20 Hz on
the latest ``landing_target_pose`` (its absolute position, local NED, and its stamp) and writes one
position setpoint: POSITION (fly there and hold the height) or LAND (PX4's land descent over that
point, the target's horizontal position followed raw). No target velocity is used anywhere.

- START: a target update goes to HORIZONTAL_APPROACH; else hover at the start point and, 2 s after
  reaching it (NAV_ACC_RAD), SEARCH (or FALLBACK if PLD_SRCH_TOUT is 0).
- HORIZONTAL_APPROACH: at the height it entered with, fly to the target through ``_slewrate``
  (MPC_XY_CRUISE, MPC_ACC_HOR, and a speed that can stop on the target); once a target update finds
  the vehicle within PLD_HACC_RAD on each axis, and again 2 s later, DESCEND_ABOVE_TARGET. Near the
  target with the target lost (older than PLD_BTOUT), hold and START again.
- DESCEND_ABOVE_TARGET: LAND over the target. Lost: FINAL_APPROACH below PLD_FAPPR_ALT over it,
  else hold and START again.
- FINAL_APPROACH: the last LAND setpoint goes on.
- SEARCH: climb to PLD_SRCH_ALT above the EKF origin; a target seen stops the climb (at most 1 m
  higher), 1 s later HORIZONTAL_APPROACH; none within PLD_SRCH_TOUT: FALLBACK.
- FALLBACK: PX4's plain land where it is. START is entered at most PLD_MAX_SRCH times after the
  first, then FALLBACK.
- DONE: landed (the land detector); the commander disarms after COM_DISARM_LAND.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

from .params import Params

log = logging.getLogger(__name__)

NAV_PERIOD_S = 0.05  # the navigator's cycle (orb_set_interval on the local position: 50 ms)
POINT_REACHED_WAIT_S = 2.0  # in START before SEARCH, in HORIZONTAL_APPROACH before the descent
SEARCH_ACQUIRED_WAIT_S = 1.0
SEARCH_STOP_CLIMB_M = 1.0
FINAL_APPROACH_FRESH_S = 0.5


class PrecState(enum.StrEnum):
    START = "start"
    HORIZONTAL_APPROACH = "horizontal_approach"
    DESCEND_ABOVE_TARGET = "descend_above_target"
    FINAL_APPROACH = "final_approach"
    SEARCH = "search"
    FALLBACK = "fallback"
    DONE = "done"


@dataclass(frozen=True, slots=True)
class TargetPose:
    """``landing_target_pose`` as precland reads it: the target's absolute position (local NED, m)
    and its stamp (PX4's clock, s)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PrecSetpoint:
    """The navigator's current position setpoint: ``land`` (PX4's land descent over ne_m) or a
    position at ``ne_m`` and ``down_m`` (local NED, m)."""

    land: bool
    ne_m: tuple[float, float]
    down_m: float


class PrecisionLand:
    def __init__(self, params: Params):
        self.params = params
        self.state = PrecState.START
        self.sp = PrecSetpoint(False, (0.0, 0.0), 0.0)
        self.transitions: list[tuple[float, PrecState]] = []
        self._tp: TargetPose | None = None
        self._tp_updated = False
        self._tp_valid = False
        self._pos = (0.0, 0.0, 0.0)
        self._vel = (0.0, 0.0, 0.0)
        self._t = 0.0
        self._next_cycle_s = 0.0
        self._search_cnt = 0
        self._state_start_s = 0.0
        self._point_reached_s: float | None = None
        self._target_acquired_s: float | None = None
        self._approach_down_m = 0.0
        self._last_slew_s: float | None = None
        self._sp_pev = (0.0, 0.0)
        self._sp_pev_prev = (0.0, 0.0)

    # -- the navigator's calls --------------------------------------------------------------------
    def activate(self, t_s: float, pos_ned_m, vel_ned_m_s) -> None:
        """on_activation: the setpoint where the vehicle is (the commander's mode change resets the
        triplet), START."""
        self._t, self._pos, self._vel = t_s, tuple(pos_ned_m), tuple(vel_ned_m_s)
        self._search_cnt = 0
        self._last_slew_s = None
        self._next_cycle_s = t_s + NAV_PERIOD_S  # the first cycle only activates (navigator_mode.cpp)
        self.sp = PrecSetpoint(False, (self._pos[0], self._pos[1]), self._pos[2])
        self.transitions = []
        self._switch_to_start()

    def target(self, pose: TargetPose) -> None:
        """A landing_target_pose was published (from MAVLink's LOCAL_NED form or the estimator)."""
        self._tp, self._tp_updated = pose, True

    def step(self, t_s: float, pos_ned_m, vel_ned_m_s, landed: bool) -> PrecSetpoint:
        """At the control rate; the state machine runs at the navigator's 20 Hz (on_active)."""
        if t_s + 1e-9 < self._next_cycle_s:
            return self.sp
        self._next_cycle_s = t_s + NAV_PERIOD_S
        self._t, self._pos, self._vel = t_s, tuple(pos_ned_m), tuple(vel_ned_m_s)
        p = self.params
        if self._tp_updated:
            self._tp_valid = True
        if self._tp is not None and t_s - self._tp.t_s > p["PLD_BTOUT"]:
            self._tp_valid = False
        if landed:
            self._go(PrecState.DONE)
        run = {
            PrecState.START: self._run_start,
            PrecState.HORIZONTAL_APPROACH: self._run_horizontal_approach,
            PrecState.DESCEND_ABOVE_TARGET: self._run_descend_above_target,
            PrecState.SEARCH: self._run_search,
        }.get(self.state)
        if run is not None:
            run()
        self._tp_updated = False  # uORB's update(): a new message since the last cycle's read
        return self.sp

    # -- conditions (check_state_conditions) ------------------------------------------------------
    def _in_box(self) -> bool:
        hacc = self.params["PLD_HACC_RAD"]
        tp = self._tp
        return tp is not None and (
            abs(tp.pos_ned_m[0] - self._pos[0]) < hacc and abs(tp.pos_ned_m[1] - self._pos[1]) < hacc
        )

    def _final_approach_ok(self) -> bool:
        tp = self._tp
        height_m = tp.pos_ned_m[2] - self._pos[2] if tp is not None else math.inf  # above the target
        return self._tp_valid and height_m < self.params["PLD_FAPPR_ALT"]

    def _ok(self, state: PrecState) -> bool:
        tp = self._tp
        if state is PrecState.START:
            return self._search_cnt <= self.params["PLD_MAX_SRCH"]
        if state is PrecState.HORIZONTAL_APPROACH:
            if self.state is PrecState.HORIZONTAL_APPROACH:
                return self._tp_valid if self._in_box() else True  # far: on to the last known target
            return self._tp_updated and self._tp_valid
        if state is PrecState.DESCEND_ABOVE_TARGET:
            if self.state is PrecState.DESCEND_ABOVE_TARGET:
                if self._final_approach_ok():
                    return tp is not None and self._t - tp.t_s < FINAL_APPROACH_FRESH_S
                return self._tp_valid
            return self._tp_updated and self._in_box()
        if state is PrecState.FINAL_APPROACH:
            return self._final_approach_ok()
        return True  # SEARCH, FALLBACK

    # -- transitions (switch_to_state_*) -----------------------------------------------------------
    def _go(self, state: PrecState) -> None:
        if state is not self.state or not self.transitions:
            self.transitions.append((self._t, state))
            log.debug("precland %.2f s: %s", self._t, state)
        self.state = state
        self._state_start_s = self._t

    def _here(self, land: bool = False) -> PrecSetpoint:
        return PrecSetpoint(land, (self._pos[0], self._pos[1]), self._pos[2])

    def _switch_to_start(self) -> bool:
        if not self._ok(PrecState.START):
            return False
        self.sp = PrecSetpoint(False, self.sp.ne_m, self.sp.down_m)
        self._search_cnt += 1
        self._point_reached_s = None
        self._go(PrecState.START)
        return True

    def _switch(self, state: PrecState) -> bool:
        """switch_to_state_*: only if the state's guard holds."""
        if not self._ok(state):
            return False
        self._go(state)
        return True

    def _switch_to_horizontal_approach(self) -> bool:
        if not self._switch(PrecState.HORIZONTAL_APPROACH):
            return False
        self._approach_down_m = self._pos[2]  # the height it approaches at
        self._point_reached_s = None
        return True

    def _switch_to_search(self) -> None:
        self.sp = PrecSetpoint(False, self.sp.ne_m, -self.params["PLD_SRCH_ALT"])  # above the EKF origin
        self._target_acquired_s = None
        self._go(PrecState.SEARCH)

    def _switch_to_fallback(self) -> None:
        self.sp = self._here(land=True)
        self._go(PrecState.FALLBACK)

    def _start_again_or_fall_back(self) -> None:
        self.sp = self._here()
        if not self._switch_to_start():
            self._switch_to_fallback()

    # -- the states (run_state_*) ------------------------------------------------------------------
    def _run_start(self) -> None:
        if self._switch_to_horizontal_approach():
            return
        dist_m = math.hypot(self.sp.ne_m[0] - self._pos[0], self.sp.ne_m[1] - self._pos[1])
        if dist_m < self.params["NAV_ACC_RAD"]:
            if self._point_reached_s is None:
                self._point_reached_s = self._t
            if self.params["PLD_SRCH_TOUT"] <= 0:
                self._switch_to_fallback()
            elif self._t - self._point_reached_s > POINT_REACHED_WAIT_S:
                self._switch_to_search()

    def _run_horizontal_approach(self) -> None:
        if not self._ok(PrecState.HORIZONTAL_APPROACH):
            self._start_again_or_fall_back()
            return
        if self._ok(PrecState.DESCEND_ABOVE_TARGET):
            if self._point_reached_s is None:
                self._point_reached_s = self._t
            waited = self._t - self._point_reached_s > POINT_REACHED_WAIT_S
            if waited and self._switch(PrecState.DESCEND_ABOVE_TARGET):
                return
        tp = self._tp
        assert tp is not None  # the approach is entered on a target only
        ne = self._slewrate(tp.pos_ned_m[0], tp.pos_ned_m[1])
        self.sp = PrecSetpoint(False, ne, self._approach_down_m)

    def _run_descend_above_target(self) -> None:
        if not self._ok(PrecState.DESCEND_ABOVE_TARGET):
            if not self._switch(PrecState.FINAL_APPROACH):
                self._start_again_or_fall_back()
            return
        tp = self._tp
        assert tp is not None
        self.sp = PrecSetpoint(True, (tp.pos_ned_m[0], tp.pos_ned_m[1]), self.sp.down_m)

    def _run_search(self) -> None:
        if self._tp_updated and self._tp_valid and self._target_acquired_s is None:
            self._target_acquired_s = self._t  # stop the climb
            down_m = max(self._pos[2] - SEARCH_STOP_CLIMB_M, self.sp.down_m)
            self.sp = PrecSetpoint(False, self.sp.ne_m, down_m)
        acquired = self._target_acquired_s
        waited = acquired is not None and self._t - acquired > SEARCH_ACQUIRED_WAIT_S
        if waited and self._switch_to_horizontal_approach():
            return
        if self._t - self._state_start_s > self.params["PLD_SRCH_TOUT"]:
            self._switch_to_fallback()

    def _slewrate(self, x: float, y: float) -> tuple[float, float]:
        """The approach setpoint's speed and acceleration limited (PrecLand::slewrate)."""
        p = self.params
        cruise, acc = p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"]
        if self._last_slew_s is not None and self._t - self._last_slew_s < 1e-6:
            return x, y
        if self._last_slew_s is None:  # the first time since the activation: dt about 50 ms
            dt = NAV_PERIOD_S
            self._sp_pev = self.sp.ne_m
            self._sp_pev_prev = (self._sp_pev[0] - self._vel[0] * dt, self._sp_pev[1] - self._vel[1] * dt)
        else:
            dt = self._t - self._last_slew_s
        self._last_slew_s = self._t
        pev, prev = self._sp_pev, self._sp_pev_prev
        cur = (x, y)
        v = ((cur[0] - pev[0]) / dt, (cur[1] - pev[1]) / dt)
        if math.hypot(*v) > cruise:
            k = cruise / math.hypot(*v)
            cur = (pev[0] + v[0] * k * dt, pev[1] + v[1] * k * dt)
        a = ((cur[0] - 2 * pev[0] + prev[0]) / dt**2, (cur[1] - 2 * pev[1] + prev[1]) / dt**2)
        if math.hypot(*a) > acc:
            k = acc / math.hypot(*a)
            cur = (2 * pev[0] - prev[0] + a[0] * k * dt**2, 2 * pev[1] - prev[1] + a[1] * k * dt**2)
        max_spd = math.sqrt(acc * math.hypot(pev[0] - x, pev[1] - y))
        v = ((cur[0] - pev[0]) / dt, (cur[1] - pev[1]) / dt)
        if math.hypot(*v) > max_spd:
            k = max_spd / math.hypot(*v)
            cur = (pev[0] + v[0] * k * dt, pev[1] + v[1] * k * dt)
        self._sp_pev_prev, self._sp_pev = pev, cur
        return cur
