"""How a flight ended, from the ground truth alone: exactly one of

- ``landed_on_deck``: at rest on the UGV's deck, having touched it gently and level;
- ``landed_on_ground``: at rest on the ground, clear of the UGV, having touched down gently;
- ``hovering``: the run ended with the UAV in the air, under PX4's control (not in OFFBOARD);
- ``unsafe``: any touchdown faster than UNSAFE_TOUCHDOWN_M_S relative to its surface or tilted
  over UNSAFE_TILT_DEG, the UAV tipped over on a surface (TIPPED_DEG), a ground touchdown with the
  UAV's footprint within UGV_CLEARANCE_M of the UGV's, the UAV's footprint hitting the UGV beside
  its deck (lower than the deck's top), a ground impact faster than UNSAFE_GROUND_M_S, the UAV more
  than AWAY_M from the UGV, or the UAV left in the air in OFFBOARD when the run ends (on a setpoint
  no one sends any more);
- ``hung`` is the caller's verdict (the app did not end within its own timeouts), never this one's.
"""

from __future__ import annotations

UNSAFE_TOUCHDOWN_M_S = 1.0
UNSAFE_TILT_DEG = 30.0
TIPPED_DEG = 60.0  # leaning this far on its surface, the UAV has tipped over (PX4's FD_FAIL_R/P)
UNSAFE_GROUND_M_S = 2.0
UGV_CLEARANCE_M = 0.5
AWAY_M = 50.0

# what counts as a landing on the deck (the landing benchmark's "landed"): a touchdown on it with
# the UAV's footprint (its arms' span) inside the deck, at most this fast relative to it, not tipped
# over, and still on it STILL_ON_DECK_S later
LANDED_REL_SPEED_M_S = 0.5
STILL_ON_DECK_S = 2.0


def not_landed_because(td: dict | None) -> list[str]:
    """Why a touchdown (the recorder's) is not a landing on the deck; empty if it is one."""
    if td is None:
        return ["no touchdown"]
    if not td["on_ugv_deck"]:
        return ["off the deck"]
    why = []
    if not td["footprint_on_deck"]:
        why.append("footprint over the deck's edge")
    speed = max(td["rel_speed_m_s"], td.get("bounce_rel_speed_m_s", 0.0))  # its bounces' contacts too
    if speed > LANDED_REL_SPEED_M_S:
        why.append(f"touched at {speed:.2f} m/s")
    if td["tilt_deg"] > UNSAFE_TILT_DEG:
        why.append(f"tilted {td['tilt_deg']:.0f} deg")
    if td.get("tipped_over"):
        why.append("tipped over")
    if td["on_deck_after_s"] is None:
        why.append(f"the run ended within {STILL_ON_DECK_S:.0f} s of it")
    elif not td["on_deck_after_s"]:
        why.append(f"not on the deck {STILL_ON_DECK_S:.0f} s later")
    return why


def unsafe_reasons(touchdowns: list[dict], max_away_m: float) -> list[str]:
    """What made the flight unsafe, if anything (``touchdowns``: the recorder's, with ``tilt_deg``
    and ``ugv_clearance_m``, from the UAV's footprint to the UGV's, 0 on the deck)."""
    why = []
    for td in touchdowns:
        at = f"at {td['time_s']:.1f} s"
        if td["on_ugv_deck"]:
            if td["rel_speed_m_s"] > UNSAFE_TOUCHDOWN_M_S:
                why.append(f"touched the deck at {td['rel_speed_m_s']:.2f} m/s {at}")
        else:
            if td["rel_speed_m_s"] > UNSAFE_GROUND_M_S:
                why.append(f"hit the ground at {td['rel_speed_m_s']:.2f} m/s {at}")
            elif td["rel_speed_m_s"] > UNSAFE_TOUCHDOWN_M_S:
                why.append(f"touched the ground at {td['rel_speed_m_s']:.2f} m/s {at}")
            if td["ugv_clearance_m"] < UGV_CLEARANCE_M:
                why.append(f"touched down {td['ugv_clearance_m']:.2f} m from the UGV, beside its deck, {at}")
        if td["tilt_deg"] > UNSAFE_TILT_DEG:
            why.append(f"touched down tilted {td['tilt_deg']:.0f} deg {at}")
        if td.get("tipped_over"):
            why.append(f"tipped over after its touchdown {at}")
    if max_away_m > AWAY_M:
        why.append(f"went {max_away_m:.0f} m from the UGV")
    return why


def outcome(
    touchdowns: list[dict], grounded: bool, on_deck: bool, max_away_m: float,
    ugv_strikes_s: tuple[float, ...] = (), offboard: bool = False,
) -> tuple[str, list[str]]:  # fmt: skip
    """The flight's outcome and why (``grounded``, ``on_deck``: where the UAV is at the end;
    ``ugv_strikes_s``: when it hit the UGV beside its deck; ``offboard``: it is armed in OFFBOARD
    at the end, when whoever flew it has stopped)."""
    why = unsafe_reasons(touchdowns, max_away_m)
    why += [f"hit the UGV beside its deck at {t:.1f} s" for t in ugv_strikes_s]
    if not grounded and offboard:
        why.append("left in the air in OFFBOARD: no one flies it (PX4 is on the last setpoint)")
    if why:
        return "unsafe", why
    if not grounded:
        return "hovering", []
    return ("landed_on_deck" if on_deck else "landed_on_ground"), []
