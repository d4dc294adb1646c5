"""The landing benchmark's rows: the paper's table and beyond it, in lockstep, judged by the ground truth.

Each trial flies missions/land.yaml (take off, go to (-10, 20) m, land on the UGV) against a world
that only differs by the row's UGV motion or wind, in the simulator's realistic world; a car's rows
fly missions/land_car.yaml. Every figure comes from the simulator's ground truth. "Landed" is
sim_autopilot/outcome.py's: on the deck with the UAV's footprint inside it, at most 0.5 m/s relative
to it, level, still there 2 s later; the touchdown error's statistics are over all trials (a trial
with no touchdown counts as infinite), the reasons for the failures beside them. One trial is one
pure function of (row, preset, seed): `offboard-lander bench` runs it on any engine.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter

import yaml

from sim_autopilot.world_file import WorldConfig, bundled_world, parse_world

from ..mission.schema import load_mission, shipped_mission
from ..preflight import recommended_land_detector_xy_m_s
from ..trial import run_trial
from .stats import finite_median

MISSION = shipped_mission("land")
CAR_MISSION = shipped_mission("land_car")
CAR_FILE = yaml.safe_load(bundled_world("car").read_text())
CAR_WORLD = {k: v for k, v in CAR_FILE.items() if k not in ("version", "seed")}  # the row gives the seed
SIH_WORLD = bundled_world("sih_quadx")
FAST = {"shape": {"max_speed_m_s": 3.5, "max_accel_m_s2": 1.5}}


def _land_detector_for(deck_m_s: float) -> dict:
    """PX4's land detector never fires on a deck faster than LNDMC_XY_VEL_MAX (1.5 m/s by default):
    the value `offboard-lander fly --set-params` sets for a deck this fast (offboard_lander/preflight.py)."""
    return {"params": {"LNDMC_XY_VEL_MAX": recommended_land_detector_xy_m_s(deck_m_s)}}


def _straight(speed: float, **ugv) -> dict:
    row = {
        "ugv": {"motion": {"segments": [{"type": "constant", "speed_m_s": speed, "duration_s": 3600}]}, **ugv}
    }
    return {**row, "uav": _land_detector_for(speed)} if speed >= 1.5 else row


def _car(speed: float, **segment) -> dict:
    """sim_autopilot/worlds/car.yaml (PX4 set as `fly --set-params` sets it for missions/land_car.yaml)
    with the car at ``speed``, straight or on the ``segment`` given."""
    segments = [{"type": "constant", "speed_m_s": speed, "duration_s": 3600, **segment}]
    return {
        **CAR_WORLD,
        "ugv": {**CAR_WORLD["ugv"], "motion": {**CAR_WORLD["ugv"]["motion"], "segments": segments}},
    }


# a car's rows fly missions/land_car.yaml (take off from the roof, chase it, land)
CAR_ROWS: dict[str, dict] = {
    "car: 5 m/s north": _car(5.0),
    "car: 10 m/s north": _car(10.0),
    "car: 5 m/s, 30 m radius turn": _car(5.0, type="turn", rate_deg_s=round(math.degrees(5.0 / 30.0), 2)),
}

ROWS: dict[str, dict] = {
    **{f"paper: {v:.1f} m/s north": _straight(v) for v in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)},
    "beyond: 2 m/s": _straight(2.0, **FAST),
    "beyond: 3 m/s": _straight(3.0, **FAST),
    "beyond: 1 m/s, 10 m radius turn": {
        "ugv": {
            "motion": {
                "segments": [{"type": "turn", "speed_m_s": 1.0, "rate_deg_s": 5.73, "duration_s": 3600}]
            }
        }
    },
    "beyond: accelerating 0 -> 1.5 m/s": {
        "uav": _land_detector_for(1.5),
        "ugv": {
            "shape": {"max_speed_m_s": 1.5},
            "motion": {
                "segments": [
                    {"type": "accelerate", "to_speed_m_s": 1.5, "accel_m_s2": 0.05},
                    {"type": "constant", "speed_m_s": 1.5, "duration_s": 3600},
                ]
            },
        },
    },
    "beyond: stop-and-go": {
        "ugv": {
            "motion": {
                "loop": True,
                "segments": [
                    {"type": "constant", "speed_m_s": 0.8, "duration_s": 8},
                    {"type": "stop", "duration_s": 4},
                ],
            }
        }
    },
    "beyond: gusty wind 5 m/s": {**_straight(0.4), "wind": {"mean_east_m_s": 5.0, "gust_sigma_m_s": 1.5}},
    # the UAV's EKF as PX4 SITL's (scripts/px4_ekf_error.py: its velocity off its truth by 0.15-0.34
    # m/s rms horizontally, 0.11-0.23 vertically, for 2.6-6.3 s at a time), not a real drone's
    "beyond: 0.4 m/s, PX4 SITL's EKF": {
        **_straight(0.4),
        "uav": {
            "estimator_error": {
                "vel_horizontal_sigma_m_s": 0.25,
                "vel_vertical_sigma_m_s": 0.15,
                "correlation_time_s": 4.0,
            }
        },
    },
    # PX4 SITL's vehicle: SIH's airframe (1 kg, strong linear drag) and EKF, as scripts/compare_px4_sitl.py
    # flies it (sim_autopilot/worlds/sih_quadx.yaml): the lockstep twin of scripts/bench_px4_external.py
    "beyond: 0.4 m/s, PX4 SITL's airframe and EKF": {
        **_straight(0.4),
        "uav": {
            "airframe": "sih-quadx",
            "estimator_error": yaml.safe_load(SIH_WORLD.read_text())["uav"]["estimator_error"],
        },
    },
    **CAR_ROWS,
}


def world_for(row: str, seed: int) -> WorldConfig:
    return parse_world({"seed": seed, **ROWS[row]})


def one_trial(row: str, preset: str, seed: int) -> dict:
    mission = load_mission(CAR_MISSION if row in CAR_ROWS else MISSION).with_preset(preset)
    try:
        report = run_trial(world_for(row, seed), mission)
    except Exception as err:  # a crash is a failed landing in the table, not a lost benchmark
        return {"row": row, "preset": preset, "seed": seed, "success": False, "error": f"crash: {err!r}",
                "not_landed_because": ["crashed"], "touchdown_error_m": math.nan,
                "speed_x": math.nan}  # fmt: skip
    est = [e for e in report["lander"]["timeline"] if e["phase"] == "follow"]
    extra = {"error": report["lander"]["error"], "speed_x": report["lockstep"]["speed_x"]}
    extra["converged_reason"] = est[0]["reason"] if est else None
    return {"row": row, "preset": preset, "seed": seed, **report["metrics"], **extra}


def _p95(values):
    v = sorted(x for x in values if x is not None and not math.isnan(x))
    return v[min(len(v) - 1, int(0.95 * (len(v) - 1) + 0.5))] if v else math.nan


def _all_errors(rs: list[dict]) -> list[float]:
    """Every trial's touchdown error, landed or not (no touchdown after the land command, or a
    crashed trial: inf)."""
    errors = [r.get("touchdown_error_m", math.nan) for r in rs]
    return [math.inf if e is None or math.isnan(e) else e for e in errors]


def _why(r: dict) -> str:
    """A failed trial's reason: "unsafe" if its run ended so (the truth's outcome), else its first."""
    return "unsafe" if r.get("outcome") == "unsafe" else (r.get("not_landed_because") or ["crashed"])[0]


def _failures(rs: list[dict]) -> str:
    """Why the trials that did not land did not, counted ("2 footprint over the deck's edge")."""
    why = Counter(_why(r) for r in rs if not r["success"])
    return ", ".join(f"{n} {reason}" for reason, n in why.most_common()) or "–"


def summarise(results: list[dict]) -> list[dict]:
    """A line per (row, preset), in the order of ROWS."""
    out = []
    for row in ROWS:
        for preset in dict.fromkeys(r["preset"] for r in results):
            rs = [r for r in results if r["row"] == row and r["preset"] == preset]
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            out.append({
                "row": row, "preset": preset, "trials": len(rs), "success": len(ok) / len(rs),
                "failures": _failures(rs),  # over all trials: a failure's error counts too
                "touchdown_median_m": statistics.median(_all_errors(rs)),
                "touchdown_p95_m": _p95(_all_errors(rs)),
                "land_to_touchdown_s": finite_median([r["land_to_touchdown_s"] for r in ok]),
                "estimate_s": finite_median([r.get("estimate_converge_s", math.nan) for r in rs]),
                "estimate_error_m_s": finite_median([r.get("estimate_error_m_s", math.nan) for r in rs]),
            })  # fmt: skip
    return out


def markdown(rows: list[dict]) -> str:
    lines = [
        "| row | preset | trials | landed on deck | not landed | touchdown error median / p95 [m] "
        "| land cmd -> touchdown [s] | estimate converged [s] | estimate error [m/s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['row']} | {r['preset']} | {r['trials']} | {100 * r['success']:.0f} % | {r['failures']} | "
            f"{r['touchdown_median_m']:.3f} / {r['touchdown_p95_m']:.3f} | {r['land_to_touchdown_s']:.1f} | "
            f"{r['estimate_s']:.2f} | {r['estimate_error_m_s']:.3f} |"
        )
    return "\n".join(lines)
