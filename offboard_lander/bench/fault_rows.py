"""The fault matrix's rows: every fault type x UGV speed x seed, in lockstep, judged by the ground truth.

Each trial flies missions/land.yaml (in the preset asked) onto a UGV driving north at the row's
speed, with one fault whose parameters are drawn per seed from the ranges in FAULTS (the same
seeds give the same faults). Prints, per row, the outcome counts (sim_autopilot/outcome.py), the
touchdown error on the deck and the time lost against the same seeds without a fault; the
goals: no `unsafe` and no `hung` anywhere, and at least 90 % on the deck for the faults that clear
within 2 s.
"""

from __future__ import annotations

import math
import statistics
import zlib
from collections import Counter

import numpy as np

from sim_autopilot.outcome import unsafe_reasons
from sim_autopilot.world_file import parse_world

from ..mission.schema import load_mission, shipped_mission
from ..trial import run_trial
from .stats import finite_median

MISSION = shipped_mission("land")
HOLD = {"COM_OBL_RC_ACT": 5}
ROW_PARAMS = {"link_loss_both_hold": HOLD, "link_loss_both_low_hold": HOLD}  # PX4 parameters a row sets
# rows flown with PX4's defaults that fly's preflight refuses to arm with over a moving deck (COM_OBL_RC_ACT
# 0: offboard_lander/preflight.py): measured to show why, outside the goals where the deck moves
REFUSED_BY_PREFLIGHT = {"link_loss_both"}
FALSE_MARKER_AT_S = 15.0  # the UGV's way from its start by the landing's search (it starts 3 s after liftoff)
OUTCOMES = ("landed_on_deck", "landed_on_ground", "hovering", "unsafe", "hung")


def _direction(rng: np.random.Generator, magnitude: float) -> tuple[float, float]:
    a = rng.uniform(0, 2 * math.pi)
    return round(magnitude * math.cos(a), 3), round(magnitude * math.sin(a), 3)


def _below(rng, low: float, high: float) -> dict:
    return {"below_height_m": round(float(rng.uniform(low, high)), 2)}


def _u(rng, low: float, high: float) -> float:
    return round(float(rng.uniform(low, high)), 2)


def _camera(kind: str):
    def draw(rng) -> dict:
        return {"type": kind, "when": _below(rng, 1, 4), "duration_s": _u(rng, 0.3, 2)}

    return draw


def _occlusion(rng) -> dict:
    return {"type": "occlusion", "when": _below(rng, 0.5, 3), "duration_s": _u(rng, 0.3, 1.5),
            "fraction": _u(rng, 0.2, 1.0)}  # fmt: skip


def _false_marker(rng) -> dict:
    n, e = _direction(rng, rng.uniform(4.5, 10.0))  # from where the UGV is as the landing goes on
    return {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": n, "east_m": e}


def _jump(rng) -> dict:  # half in the search (its tag not yet seen), half in the descent
    n, e = _direction(rng, rng.uniform(1.0, 5.0))
    searching = bool(rng.integers(2))
    when = {"after_liftoff_s": _u(rng, 12, 18)} if searching else _below(rng, 2, 6)
    return {"type": "gps_jump", "target": "ugv", "when": when, "north_m": n, "east_m": e,
            "duration_s": _u(rng, 2, 10)}  # fmt: skip


def _reset(rng) -> dict:
    n, e = _direction(rng, rng.uniform(0.2, 1.0))
    return {"type": "ekf_reset", "target": "uav", "when": _below(rng, 1, 5), "north_m": n, "east_m": e}


def _link(rng) -> dict:
    return {"type": "link_loss", "target": "uav", "when": _below(rng, 1, 4), "duration_s": _u(rng, 0.3, 1.5)}


def _link_ugv(rng) -> dict:  # the UGV's reports stop: the landing goes on by vision, or ends safe
    return {"type": "link_loss", "target": "ugv", "when": _below(rng, 1, 4), "duration_s": _u(rng, 0.3, 3)}


def _link_both(rng) -> dict:
    return {"type": "link_loss", "target": "uav", "when": _below(rng, 1, 4), "duration_s": _u(rng, 1.2, 3),
            "both_ways": True}  # fmt: skip


def _link_both_low(rng) -> dict:  # in the last half metre: the touchdown's press included
    return {"type": "link_loss", "target": "uav", "when": _below(rng, 0.05, 0.5),
            "duration_s": _u(rng, 1.2, 3), "both_ways": True}  # fmt: skip


def _packets(rng) -> dict:
    target = str(rng.choice(["uav", "ugv"]))
    return {"type": "packet_loss", "target": target, "when": {"after_liftoff_s": 2.0}, "duration_s": 120.0,
            "fraction": round(float(rng.uniform(0.05, 0.3)), 3)}  # fmt: skip


def _brake(rng) -> dict:
    return {"type": "ugv_brake", "when": _below(rng, 0.5, 3), "decel_m_s2": _u(rng, 0.5, 2.5)}


def _turn(rng) -> dict:
    rate = _u(rng, 5, 20) * float(rng.choice([-1, 1]))
    return {"type": "ugv_turn", "when": _below(rng, 0.5, 3), "rate_deg_s": rate, "duration_s": _u(rng, 1, 5)}


def _gust(rng) -> dict:
    n, e = _direction(rng, rng.uniform(1.0, 4.0))
    return {"type": "gust", "when": _below(rng, 0.5, 3), "north_m_s": n, "east_m_s": e,
            "duration_s": _u(rng, 0.5, 2)}  # fmt: skip


def _battery(rng) -> dict:
    return {"type": "battery_critical", "when": _below(rng, 1, 4)}


def _takeover(rng) -> dict:
    return {
        "type": "pilot_takeover",
        "when": _below(rng, 1, 4),
        "mode": str(rng.choice(["AUTO.LOITER", "AUTO.LAND"])),
    }


# fault type -> (its parameters drawn from a seed's generator, whether it clears within 2 s: the
# issue's goal of 90 % on the deck holds for those)
FAULTS = {
    "camera_freeze": (_camera("camera_freeze"), True),
    "camera_black": (_camera("camera_black"), True),
    "camera_drop": (_camera("camera_drop"), True),
    "occlusion": (_occlusion, True),
    "false_marker": (_false_marker, True),  # the tag's id on the ground, all flight
    "gps_jump": (_jump, True),
    "ekf_reset": (_reset, True),
    "link_loss": (_link, False),
    "link_loss_ugv": (_link_ugv, False),
    "link_loss_both": (_link_both, False),  # PX4's offboard-loss failsafe: COM_OBL_RC_ACT 0, its default
    "link_loss_both_hold": (_link_both, False),  # ... 5 (Hold), as the preflight recommends
    "link_loss_both_low_hold": (_link_both_low, False),  # ... lost in the last half metre
    "packet_loss": (_packets, True),  # up to 30 % of the packets, all the landing long
    "ugv_brake": (_brake, True),
    "ugv_turn": (_turn, False),
    "gust": (_gust, True),
    "battery_critical": (_battery, False),  # PX4's failsafe (Hold, then Return) wins: the app ends
    "pilot_takeover": (_takeover, False),  # PX4's mode wins: the app ends its control
}


def fault_for(kind: str, seed: int) -> dict | None:
    if kind == "none":
        return None
    key = kind.removesuffix("_hold")  # a row that only sets PX4 parameters draws as its kind
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])  # a kind's draws: its own
    return FAULTS[kind][0](rng)


def one_trial(kind: str, speed: float, seed: int, preset: str = "default") -> dict:
    fault = fault_for(kind, seed)
    if kind == "false_marker":  # drawn about the UGV as the landing goes on, not about its start
        fault = {**fault, "north_m": round(fault["north_m"] + speed * FALSE_MARKER_AT_S, 3)}
    motion = {"segments": [{"type": "constant", "speed_m_s": speed, "duration_s": 3600}]}
    uav = {"params": ROW_PARAMS.get(kind, {})}
    world = parse_world(
        {"seed": seed, "uav": uav, "ugv": {"motion": motion}, "faults": [fault] if fault else []}
    )
    row = {"fault": kind, "speed_m_s": speed, "seed": seed, "preset": preset, "params": fault}
    try:
        report = run_trial(world, load_mission(MISSION).with_preset(preset))
    except Exception as err:  # a crash is its own outcome in the table, not a lost matrix
        return {**row, "outcome": "crash", "why": [repr(err)], "error_m": math.nan, "land_s": math.nan}
    m = report["metrics"]
    return {
        **row,
        "outcome": report["uav"]["outcome"],
        "unsafe_while_app_flew": _unsafe_while_app_flew(report),
        "why": report["uav"]["unsafe_because"],
        "fired_s": _fired_s(report["faults"][0]) if fault else None,
        "error_m": m["touchdown_error_m"] if m["success"] else math.nan,
        "land_s": m["land_to_touchdown_s"] if m["success"] else math.nan,
        "lander_error": report["lander"]["error"],
    }


def _unsafe_while_app_flew(report: dict) -> bool:
    """Whether anything unsafe happened before the app ended (``lander.ended_s``): informative only
    (the goals count every unsafe trial: what PX4 does after, the app set up). A hung run, a UAV
    left in OFFBOARD and a distance not timed count as the app's."""
    uav, lander = report["uav"], report["lander"]
    ended_s = lander.get("ended_s", math.inf)
    if lander.get("hung") or any(w.startswith("left in the air in OFFBOARD") for w in uav["unsafe_because"]):
        return True
    contacts = [t for t in (*uav["touchdowns"], *uav["bounce_contacts"]) if t["time_s"] <= ended_s]
    far_m = uav["max_distance_from_ugv_m"]
    return bool(unsafe_reasons(contacts, far_m) or [t for t in uav["ugv_strikes_s"] if t <= ended_s])


def _fired_s(fault: dict) -> float | None:
    """When the fault fired; a false marker (there all flight) when the camera first had it in view."""
    return fault["first_in_view_s"] if fault["type"] == "false_marker" else fault["fired_s"]


def summarise(results: list[dict]) -> list[dict]:
    baseline = {
        (r["speed_m_s"], r["seed"]): r["land_s"]
        for r in results
        if r["fault"] == "none" and not math.isnan(r["land_s"])
    }
    out = []
    for kind in ["none", *FAULTS]:
        for speed in sorted({r["speed_m_s"] for r in results}):
            rs = [r for r in results if r["fault"] == kind and r["speed_m_s"] == speed]
            if not rs:
                continue
            counts = Counter(r["outcome"] for r in rs)
            lost = [r["land_s"] - baseline[(speed, r["seed"])] for r in rs if (speed, r["seed"]) in baseline]
            errors = [r["error_m"] for r in rs if not math.isnan(r["error_m"])]
            out.append({
                "fault": kind, "speed_m_s": speed, "trials": len(rs),
                **{o: counts.get(o, 0) for o in OUTCOMES},
                "crash": counts.get("crash", 0), "fired": sum(r.get("fired_s") is not None for r in rs),
                "unsafe_after_app": sum(r["outcome"] == "unsafe" and not r.get("unsafe_while_app_flew", True)
                                        for r in rs),
                "error_median_m": finite_median(errors), "error_max_m": max(errors, default=math.nan),
                "time_lost_s": finite_median(lost),
                "clears_in_2_s": FAULTS[kind][1] if kind in FAULTS else True,
            })  # fmt: skip
    return out


def _error(r: dict) -> str:
    if math.isnan(r["error_median_m"]):
        return "–"  # nothing landed on the deck
    return f"{r['error_median_m']:.3f} / {r['error_max_m']:.3f}"


def markdown(rows: list[dict]) -> str:
    lines = [
        "| fault | UGV [m/s] | trials | fired | on deck | on ground | hovering | unsafe | hung "
        "| error median / max [m] | time lost [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['fault']} | {r['speed_m_s']:.1f} | {r['trials']} | {r['fired']} | {r['landed_on_deck']} | "
            f"{r['landed_on_ground']} | {r['hovering']} | {_unsafe(r['unsafe'], r['unsafe_after_app'])} | "
            f"{r['hung'] + r['crash']} | "
            f"{_error(r)} | {'–' if math.isnan(r['time_lost_s']) else format(r['time_lost_s'], '+.1f')} |"
        )
    return "\n".join(lines)


def _unsafe(unsafe: int, after_app: int) -> str:
    return f"{unsafe} ({after_app} after the app)" if after_app else str(unsafe)


def markdown_by_fault(rows: list[dict]) -> str:
    """The README's table: a row per fault, its UGV speeds together."""
    lines = [
        "| fault | trials | on deck | on ground | hovering | unsafe | hung | error median / max [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind in dict.fromkeys(r["fault"] for r in rows):
        rs = [r for r in rows if r["fault"] == kind]
        n = {k: sum(r[k] for r in rs) for k in ("trials", *OUTCOMES, "crash", "unsafe_after_app")}
        medians = [r["error_median_m"] for r in rs if not math.isnan(r["error_median_m"])]
        maxima = [r["error_max_m"] for r in rs if not math.isnan(r["error_max_m"])]
        error = f"{statistics.median(medians):.3f} / {max(maxima):.3f}" if medians else "–"
        lines.append(
            f"| {kind} | {n['trials']} | {n['landed_on_deck']} | {n['landed_on_ground']} | {n['hovering']} | "
            f"{_unsafe(n['unsafe'], n['unsafe_after_app'])} | {n['hung'] + n['crash']} | {error} |"
        )
    return "\n".join(lines)


def goals_met(rows: list[dict]) -> list[str]:
    """What misses the goals (none: all met); an unsafe trial in a configuration fly refuses to arm
    with is left out (a hung or crashed one is not)."""
    missed = []
    for r in rows:
        name = f"{r['fault']} at {r['speed_m_s']:.1f} m/s"
        refused = r["fault"] in REFUSED_BY_PREFLIGHT and r["speed_m_s"] > 0
        unsafe = 0 if refused else r["unsafe"]
        if unsafe or r["hung"] or r["crash"]:
            missed.append(f"{name}: {unsafe} unsafe, {r['hung']} hung, {r['crash']} crashed")
        if r["clears_in_2_s"] and r["landed_on_deck"] < 0.9 * r["trials"]:
            missed.append(f"{name}: {r['landed_on_deck']} of {r['trials']} on the deck (goal 90 %)")
    return missed
