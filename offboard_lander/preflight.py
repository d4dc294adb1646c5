"""Preflight: the PX4 parameters that decide how an offboard landing on a moving vehicle goes, and
what will go wrong with the values a vehicle has. Pure: values in, findings out.

Where each parameter acts, in PX4-Autopilot:
- COM_OF_LOSS_T, COM_OBL_RC_ACT, NAV_DLL_ACT, NAV_RCL_ACT, COM_RCL_EXCEPT, COM_RC_IN_MODE,
  COM_LOW_BAT_ACT: src/modules/commander/failsafe/failsafe.cpp (checkStateAndMode,
  checkModeFallback, fromBatteryWarningActParam);
- MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_DN: src/modules/mc_pos_control/MulticopterPositionControl.cpp
  (velocity setpoints are clamped to them, offboard ones too);
- LNDMC_XY_VEL_MAX, LNDMC_Z_VEL_MAX: src/modules/land_detector/MulticopterLandDetector.cpp
  (_get_ground_contact_state: no ground contact while the estimate moves faster, nor, under
  velocity control, unless told to descend at least 1.1 x LNDMC_Z_VEL_MAX);
- COM_DISARM_LAND: src/modules/commander/Commander.cpp (auto-disarm after a landing).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from .landing.core import TOUCHDOWN_CORRECTION_MAX_M_S
from .mission.schema import Mission

# (name, PX4's type: True for INT32); read before arming
PARAMS: tuple[tuple[str, bool], ...] = (
    ("COM_OF_LOSS_T", False),
    ("COM_OBL_RC_ACT", True),
    ("COM_RC_IN_MODE", True),
    ("COM_RCL_EXCEPT", True),
    ("NAV_RCL_ACT", True),
    ("NAV_DLL_ACT", True),
    ("MPC_XY_VEL_MAX", False),
    ("MPC_Z_VEL_MAX_DN", False),
    ("MPC_LAND_SPEED", False),
    ("LNDMC_XY_VEL_MAX", False),
    ("LNDMC_Z_VEL_MAX", False),
    ("COM_DISARM_LAND", False),
    ("COM_LOW_BAT_ACT", True),
)
INTEGER = {name for name, integer in PARAMS if integer}

OBL_ACTIONS = {
    0: "Position mode",
    1: "Altitude mode",
    2: "Stabilized",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}
LINK_ACTIONS = {0: "no action", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate", 6: "Disarm"}
RCL_EXCEPT_OFFBOARD = 4  # COM_RCL_EXCEPT bit: no RC-loss failsafe in Offboard
LANDING_BLOCKERS = ("LNDMC_XY_VEL_MAX", "MPC_XY_VEL_MAX")  # unread, a landing on the deck does not arm
MOVING_DECK_BLOCKERS = ("COM_OBL_RC_ACT", "COM_OF_LOSS_T")  # ... nor one on a deck that moves
SAFE_OBL_ACTIONS = (3, 5)  # Return climbs first, Hold stops: neither comes down onto a moving deck
DECK_SPEED_MARGIN_M_S = 0.3  # the land detector's limit this far above the deck's speed, at least
LAND_DETECT_HEADROOM_M_S = 1.0  # ... and the recommendation this far above it


@dataclass(frozen=True, slots=True)
class Needs:
    """What the mission will ask of PX4."""

    max_xy_speed_m_s: float  # the fastest horizontal velocity setpoint it may send
    max_descent_m_s: float
    deck_speed_m_s: float | None  # the fastest the deck moves under a landing; None: no landing on it
    touchdown_m_s: float = 0.0  # the landing's descent setpoint while it presses on the deck (DONE)
    setpoint_loss_s: float = 1.0  # the landing's descent is safe if PX4 flies on its last setpoint this long
    offboard: bool = True  # it flies in OFFBOARD (goto, velocity, land_on_ugv)

    @classmethod
    def of(cls, m: Mission) -> Needs:
        p = m.landing.params()
        actions = m.uav.actions
        gotos = [a.speed_m_s for a in actions if a.action == "goto"]
        lands = any(a.action == "land_on_ugv" for a in actions)
        drives = [a.speed_m_s for a in m.ugv.actions]
        deck = max([m.ugv.max_speed_m_s, *drives]) if lands else None
        # the landing's horizontal setpoint: the search's, the PID's (norm-clamped) or the deck's with
        # the touchdown's correction, plus the EKF velocity bias it corrects (landing/core.py)
        correction = max(TOUCHDOWN_CORRECTION_MAX_M_S, p.blind_velocity_mismatch_m_s)  # TOUCHDOWN's, DONE's
        landing_xy = max(p.search_speed_m_s, p.max_horizontal_speed_m_s, (deck or 0.0) + correction)
        xy = max([landing_xy + p.velocity_bias_max_m_s, *gotos]) if lands else max(gotos, default=0.0)
        descent = max(p.descent_speed_m_s, p.final_descent_speed_m_s, p.touchdown_speed_m_s) if lands else 0.0
        offboard = any(a.action in ("goto", "velocity", "land_on_ugv") for a in actions)
        return cls(xy, descent, deck, p.press_speed_m_s if lands else 0.0, p.setpoint_loss_s, offboard)

    def beyond(self, checked: Needs) -> list[str]:
        """What this mission asks of PX4 that a preflight for ``checked`` did not check (empty: all)."""
        out = []
        deck, was = self.deck_speed_m_s, checked.deck_speed_m_s
        if deck is not None and (was is None or deck > was):
            out.append(f"a deck at {deck:g} m/s (checked: {'none' if was is None else f'{was:g}'})")
        for what, new, old in (("horizontal speed", self.max_xy_speed_m_s, checked.max_xy_speed_m_s),
                               ("descent", self.max_descent_m_s, checked.max_descent_m_s)):  # fmt: skip
            if new > old:
                out.append(f"a {what} of {new:g} m/s (checked: {old:g})")
        if self.touchdown_m_s and self.touchdown_m_s < checked.touchdown_m_s:
            press, was_press = self.touchdown_m_s, checked.touchdown_m_s
            out.append(f"a touchdown press of {press:g} m/s (checked: {was_press:g})")
        if self.deck_speed_m_s is not None and self.setpoint_loss_s < checked.setpoint_loss_s:
            out.append(f"setpoint_loss_s {self.setpoint_loss_s:g} s (checked: {checked.setpoint_loss_s:g})")
        if self.offboard and not checked.offboard:
            out.append("offboard flight (checked: none)")
        return out


@dataclass(frozen=True, slots=True)
class Finding:
    name: str
    value: float | None  # None: the vehicle does not have it
    says: str  # what it means for this mission
    recommended: float | None = None  # what `fly --set-params` sets
    blocking: bool = False  # the mission cannot end well with it: `fly` does not arm


def _ceil_half(x: float) -> float:
    return math.ceil(x * 2.0) / 2.0


def recommended_land_detector_xy_m_s(deck_m_s: float) -> float:
    """LNDMC_XY_VEL_MAX for a deck at up to ``deck_m_s``: clear of it and of the estimate's noise."""
    return _ceil_half(deck_m_s + LAND_DETECT_HEADROOM_M_S)


def assess(values: Mapping[str, float | None], needs: Needs) -> list[Finding]:
    """One finding per parameter that will hurt this mission (none: nothing to say)."""
    out: list[Finding] = []
    v = dict(values)
    needed = LANDING_BLOCKERS if needs.deck_speed_m_s is not None else ()
    needed += MOVING_DECK_BLOCKERS if needs.deck_speed_m_s else ()
    for name, _ in PARAMS:
        if v.get(name) is None:
            why = "no answer for it (another autopilot, or another PX4 version)"
            if name in needed:
                out.append(
                    Finding(name, None, f"{why}: a landing on the deck cannot be checked", blocking=True)
                )
            else:
                out.append(Finding(name, None, f"{why}: not checked"))
    out += _offboard_loss(v, needs) + _links(v) + _battery(v) + _speeds(v, needs) + _land_detector(v, needs)
    disarm = v.get("COM_DISARM_LAND")
    if disarm is not None and disarm <= 0:
        out.append(
            Finding(
                "COM_DISARM_LAND",
                disarm,
                "PX4 never disarms after landing: the propellers keep "
                "turning on the moving deck until someone disarms",
                2.0,
            )
        )
    return out


def _offboard_loss(v: dict, needs: Needs) -> list[Finding]:
    """COM_OF_LOSS_T, and COM_OBL_RC_ACT: what PX4 does when the app's setpoints stop. Over a deck
    that moves, any fallback that descends where it is or stops the motors blocks: a link lost both
    ways with the default (Position: a descent, with no RC) put 3 of 20 lockstep landings at 1 m/s
    onto the deck's edge at over 1 m/s (offboard_lander/bench/fault_rows.py, row link_loss_both)."""
    out = []
    moving_deck = bool(needs.deck_speed_m_s)
    loss_t = v.get("COM_OF_LOSS_T")
    limit = needs.setpoint_loss_s if needs.deck_speed_m_s is not None else 1.0
    if loss_t is not None and loss_t > limit:
        out.append(
            Finding(
                "COM_OF_LOSS_T",
                loss_t,
                f"if the app dies, PX4 flies its last setpoint for {loss_t:g} s before its failsafe: low "
                f"over a moving deck, long enough to hit it (the landing's descent is safe for {limit:g} s)",
                limit,
                blocking=moving_deck,
            )
        )
    act = v.get("COM_OBL_RC_ACT")
    if act is None:
        return out
    what = OBL_ACTIONS.get(int(act), f"value {int(act)}")
    deck = " (the landing's deck moves: it would come down on or beside it)" if moving_deck else ""
    if int(act) in SAFE_OBL_ACTIONS:
        return out
    blocks = moving_deck
    if int(act) in (0, 1, 2):
        says = (f"on an offboard loss PX4 falls back to {what}: with no RC, PX4 main of 2025-02 then "
                f"descends where it is, onto whatever is under it{deck} (newer PX4 flies NAV_RCL_ACT "
                "instead)")  # fmt: skip
    elif int(act) == 4:
        says = f"on an offboard loss PX4 lands where it is, onto whatever is under it{deck}"
    elif int(act) in (6, 7):  # over any ground: the motors stop
        says = f"on an offboard loss PX4 flies {what}: the motors stop and it falls{deck}"
        blocks = needs.offboard
    else:
        says = f"on an offboard loss PX4 flies {what}, which this app does not know{deck}"
    out.append(Finding("COM_OBL_RC_ACT", act, says, 5, blocking=blocks))
    return out


def _battery(v: dict) -> list[Finding]:
    act = v.get("COM_LOW_BAT_ACT")
    if act is None or int(act) != 2:
        return []
    return [
        Finding(
            "COM_LOW_BAT_ACT",
            act,
            "at a critical battery PX4 holds where it is for COM_FAIL_ACT_T, then lands there: over a "
            "moving deck, onto whatever is under it by then",
            3,
        )
    ]


def _links(v: dict) -> list[Finding]:
    out = []
    mode = v.get("COM_RC_IN_MODE")
    if mode is not None and int(mode) == 4:
        out.append(
            Finding(
                "COM_RC_IN_MODE",
                mode,
                "stick input is disabled: a pilot cannot take over with "
                "sticks, only by a mode change from a ground station",
            )
        )
    rcl, rcl_except = v.get("NAV_RCL_ACT"), v.get("COM_RCL_EXCEPT")
    if (
        rcl is not None
        and rcl_except is not None
        and int(rcl) != 0
        and not int(rcl_except) & RCL_EXCEPT_OFFBOARD
    ):
        out.append(
            Finding(
                "COM_RCL_EXCEPT",
                rcl_except,
                "an RC link that drops during the landing makes PX4 fly "
                f"{LINK_ACTIONS.get(int(rcl), int(rcl))} (NAV_RCL_ACT) and the app stop (bit 2, 4, would "
                "keep it landing instead); flying with no RC since arming, this does not apply",
            )
        )
    dll = v.get("NAV_DLL_ACT")
    if dll is not None and int(dll) != 0:
        out.append(
            Finding(
                "NAV_DLL_ACT",
                dll,
                "if every ground-station link (the app's counts) goes silent, PX4 "
                f"flies {LINK_ACTIONS.get(int(dll), int(dll))}, after the offboard-loss failsafe",
            )
        )
    return out


def _speeds(v: dict, needs: Needs) -> list[Finding]:
    out = []
    xy = v.get("MPC_XY_VEL_MAX")
    if xy is not None and xy < needs.max_xy_speed_m_s:
        deck = needs.deck_speed_m_s
        cannot_catch = deck is not None and xy < deck + DECK_SPEED_MARGIN_M_S
        out.append(
            Finding(
                "MPC_XY_VEL_MAX",
                xy,
                f"PX4 caps horizontal setpoints at {xy:g} m/s; the mission asks up "
                f"to {needs.max_xy_speed_m_s:.1f} m/s"
                + (f": it cannot catch a deck at {deck:g} m/s" if cannot_catch else ""),
                _ceil_half(needs.max_xy_speed_m_s),
                cannot_catch,
            )
        )
    dn = v.get("MPC_Z_VEL_MAX_DN")
    if dn is not None and dn < needs.max_descent_m_s:
        out.append(
            Finding(
                "MPC_Z_VEL_MAX_DN",
                dn,
                f"PX4 caps the descent at {dn:g} m/s; the landing descends at up "
                f"to {needs.max_descent_m_s:g} m/s: slower than planned",
                needs.max_descent_m_s,
            )
        )
    return out


def _land_detector(v: dict, needs: Needs) -> list[Finding]:
    deck = needs.deck_speed_m_s
    if deck is None:
        return []
    out = []
    xy = v.get("LNDMC_XY_VEL_MAX")
    if xy is not None and xy < deck + LAND_DETECT_HEADROOM_M_S:
        blocks = xy < deck + DECK_SPEED_MARGIN_M_S
        says = (
            f"PX4's land detector never fires while its estimate moves faster than {xy:g} m/s: on a "
            f"deck at up to {deck:g} m/s it would "
            + (
                "never say landed (the landing would wait on it, then force the disarm)"
                if blocks
                else "miss the landing whenever its estimate is off"
            )
        )
        out.append(Finding("LNDMC_XY_VEL_MAX", xy, says, recommended_land_detector_xy_m_s(deck), blocks))
    z, land = v.get("LNDMC_Z_VEL_MAX"), v.get("MPC_LAND_SPEED")
    slowest = min((x for x in (land, needs.touchdown_m_s) if x), default=0.0)
    if z is not None and 0 < slowest < 1.1 * z:
        out.append(
            Finding(
                "LNDMC_Z_VEL_MAX",
                z,
                f"PX4 counts ground contact only while told to descend at 1.1 x {z:g} m/s or more; the "
                f"landing presses at {needs.touchdown_m_s:g} and AUTO.LAND descends at MPC_LAND_SPEED "
                f"{land:g}: PX4 may never detect the landing",
                math.floor(slowest / 1.2 * 100) / 100,  # PX4's own limit (MulticopterLandDetector)
            )
        )
    return out


def blocking(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.blocking]


def settable(findings: list[Finding]) -> dict[str, float]:
    """What `--set-params` writes: every finding's recommendation."""
    return {f.name: f.recommended for f in findings if f.recommended is not None and f.value is not None}


def describe(f: Finding) -> str:
    value = "absent" if f.value is None else f"{int(f.value)}" if f.name in INTEGER else f"{f.value:g}"
    fix = f" (recommended: {f.recommended:g})" if f.recommended is not None else ""
    return f"{'BLOCKS ' if f.blocking else ''}{f.name} = {value}: {f.says}{fix}"
