"""This project's landing against PX4's own precision landing, on the same pads, seeds and PX4.

Both strategies fly the same mission (take off from the pad to 7 m, then land_on_ugv: the same GPS
approach, camera and detector); ``offboard`` lands with this project's velocity setpoints,
``px4_precland`` hands the descent to PX4's AUTO.PRECLAND once the tag is acquired and feeds it every
sighting as LANDING_TARGET (``local_ned``; ``px4_precland angular``: the angular form, through PX4's
landing_target_estimator, started for it). Scenarios: a ground-level pad (external-UAV mode's)
at 0, 0.4, 1.0 and 2.0 m/s straight, and at 1 m/s on a 10 m radius turn.

    # real PX4 SITL (SIH) in external-UAV mode, real time, two flights at a time
    PX4_SITL=/path/to/px4-sitl python scripts/compare_px4_precland.py --engine px4 --seeds 5
    # the simulator's PX4 emulation (sim_autopilot/precland.py, landing_target_estimator.py), lockstep
    python scripts/compare_px4_precland.py --engine lockstep --seeds 20

Prints per row: on the pad (the simulator's ground truth: the first touchdown inside the pad, and
the mission completed; external-UAV mode's pad cannot carry the UAV on, so nothing later counts),
the touchdown's distance to the marker's centre (median and max over those), the time from the
land command to the touchdown (median), and the runs not on the pad, with why. Lockstep's rows
also keep the landing benchmark's stricter "landed" (offboard_lander/bench/landing_rows.py: gently,
still on the deck 2 s on).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_px4_external import one_run, pad_world

from offboard_lander.mission.schema import parse_mission
from offboard_lander.preflight import recommended_land_detector_xy_m_s
from offboard_lander.trial import run_trial
from sim_autopilot.world_file import parse_world

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "land.yaml"
SIH_WORLD = ROOT / "sim_autopilot" / "worlds" / "sih_quadx.yaml"
SCENARIOS: dict[str, dict] = {
    "pad 0 m/s": {"type": "constant", "speed_m_s": 0.0},
    "pad 0.4 m/s": {"type": "constant", "speed_m_s": 0.4},
    "pad 1.0 m/s": {"type": "constant", "speed_m_s": 1.0},
    "pad 2.0 m/s": {"type": "constant", "speed_m_s": 2.0},
    "pad 1 m/s on a 10 m radius turn": {
        "type": "turn",
        "speed_m_s": 1.0,
        "rate_deg_s": round(math.degrees(0.1), 2),
    },
}
STRATEGIES: dict[str, dict] = {
    "offboard": {},
    "px4_precland": {"strategy": "px4_precland", "target_form": "local_ned"},
    "px4_precland angular": {"strategy": "px4_precland", "target_form": "angular"},
}
LAND_DETECTOR_LIMIT_M_S = 1.5  # PX4's LNDMC_XY_VEL_MAX: faster decks need it raised (--set-params)


def mission_data(strategy: str, speed_m_s: float) -> dict:
    """missions/land.yaml without its goto (the approach starts over the pad), on a pad at ground
    level, the preflight told the pad's speed."""
    data = yaml.safe_load(MISSION.read_text())
    data["uav"]["actions"] = [a for a in data["uav"]["actions"] if a["action"] != "goto"]
    data["ugv"]["deck_height_m"] = 0.0
    data["ugv"]["max_speed_m_s"] = max(speed_m_s, 1.0)
    data["landing"] = {**data["landing"], **STRATEGIES[strategy]}
    return data


def lockstep_world(scenario: str, seed: int) -> dict:
    """The pad of external-UAV mode, the UAV PX4 SITL's SIH reproduced (its airframe and EKF error),
    PX4's land detector set as `fly --set-params` sets it for the pad's speed."""
    segment = SCENARIOS[scenario]
    data = pad_world(seed, segment)
    uav = {k: v for k, v in yaml.safe_load(SIH_WORLD.read_text())["uav"].items() if k != "start"}
    if segment["speed_m_s"] >= LAND_DETECTOR_LIMIT_M_S:
        uav["params"] = {"LNDMC_XY_VEL_MAX": recommended_land_detector_xy_m_s(segment["speed_m_s"])}
    return {**data, "uav": uav}


def lockstep_trial(job: tuple[str, str, int]) -> dict:
    scenario, strategy, seed = job
    mission = parse_mission(mission_data(strategy, SCENARIOS[scenario]["speed_m_s"]))
    report = run_trial(parse_world(lockstep_world(scenario, seed)), mission)
    m, lander = report["metrics"], report["lander"]
    td = next((t for t in report["uav"]["touchdowns"]), None)
    on = bool(td and td["on_ugv_deck"]) and lander["error"] is None  # as PX4 SITL's rows judge it
    return {
        "scenario": scenario, "strategy": strategy, "seed": seed, "engine": "lockstep",
        "on_pad": on, "landed": bool(m["success"]), "error_m": m["touchdown_error_m"],
        "land_to_touchdown_s": m["land_to_touchdown_s"], "outcome": m["outcome"],
        "why": "; ".join(m["not_landed_because"]) or None, "lander_error": report["lander"]["error"],
        "touchdown": td,
    }  # fmt: skip


async def px4_trial(
    script: str, scenario: str, strategy: str, seed: int, folder: Path, logs: Path | None
) -> dict:
    segment = SCENARIOS[scenario]
    mission = folder / f"{strategy.replace(' ', '_')}_{seed}_{abs(hash(scenario))}.yaml"
    mission.write_text(yaml.safe_dump(mission_data(strategy, segment["speed_m_s"])))
    angular = STRATEGIES[strategy].get("target_form") == "angular"
    name = f"{scenario}_{strategy}_{seed}".replace(" ", "_").replace("/", "").replace(",", "")
    row = await one_run(
        script, segment["speed_m_s"], seed, folder, logs, mission,
        world_data=pad_world(seed, segment), estimator=angular, name=name,
    )  # fmt: skip
    td = row["touchdown"]
    on = bool(td and td["on_ugv_deck"]) and row["rc"] == 0
    why = None if on else row["outcome"] if row["rc"] != 0 else "off the pad" if td else "no touchdown"
    return {
        "scenario": scenario, "strategy": strategy, "seed": seed, "engine": "px4",
        "on_pad": on, "error_m": td["marker_distance_m"] if td else math.nan,
        "land_to_touchdown_s": row.get("land_to_touchdown_s", math.nan), "outcome": row["outcome"],
        "why": why,
        "lander_error": None if row["rc"] == 0 else row["outcome"], "touchdown": td,
    }  # fmt: skip


async def px4_campaign(
    script: str, jobs: list[tuple[str, str, int]], parallel: int, logs: Path | None
) -> list:
    gate = asyncio.Semaphore(parallel)
    with tempfile.TemporaryDirectory() as tmp:

        async def one(job):
            async with gate:
                row = await px4_trial(script, *job, Path(tmp), logs)
                print(_line(row), flush=True)
                return row

        return list(await asyncio.gather(*(one(j) for j in jobs)))


def _line(r: dict) -> str:
    return (
        f"{r['engine']} {r['scenario']} {r['strategy']} seed {r['seed']}: "
        f"{'on the pad' if r['on_pad'] else 'NOT on the pad'}, {r['error_m']:.3f} m, "
        f"{r['land_to_touchdown_s']:.1f} s" + (f" ({r['why']})" if r["why"] else "")
    )


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    for scenario in SCENARIOS:
        for strategy in STRATEGIES:
            rs = [r for r in rows if r["scenario"] == scenario and r["strategy"] == strategy]
            if not rs:
                continue
            on = [r for r in rs if r["on_pad"]]
            errs = [r["error_m"] for r in on]
            times = [r["land_to_touchdown_s"] for r in on if not math.isnan(r["land_to_touchdown_s"])]
            fails = [f"{r['seed']}: {r['why']}" for r in rs if not r["on_pad"]]
            out.append({
                "scenario": scenario, "strategy": strategy, "runs": len(rs), "on_pad": len(on),
                "error_median_m": statistics.median(errs) if errs else math.nan,
                "error_max_m": max(errs) if errs else math.nan,
                "time_median_s": statistics.median(times) if times else math.nan,
                "failures": fails,
            })  # fmt: skip
    return out


def markdown(summary: list[dict]) -> str:
    lines = [
        "| scenario | strategy | on the pad | error median / max [m] | land cmd -> touchdown median [s] "
        "| not on the pad (seed: why) |",
        "|---|---|---|---|---|---|",
    ]
    for s in summary:
        fails = "; ".join(s["failures"]) or "-"
        lines.append(
            f"| {s['scenario']} | {s['strategy']} | {s['on_pad']}/{s['runs']} "
            f"| {s['error_median_m']:.3f} / {s['error_max_m']:.3f} | {s['time_median_s']:.1f} | {fails} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine", choices=["px4", "lockstep"], default="lockstep")
    ap.add_argument(
        "--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script (--engine px4)"
    )
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument(
        "--scenarios", default=",".join(SCENARIOS), help="comma-separated, of: " + ", ".join(SCENARIOS)
    )
    ap.add_argument("--strategies", default="offboard,px4_precland", help="of: " + ", ".join(STRATEGIES))
    ap.add_argument("--parallel", type=int, default=2, help="flights (PX4) or trials (lockstep) at a time")
    ap.add_argument("--logs", type=Path, help="--engine px4: each flight's log and output in this folder")
    ap.add_argument("--out", type=Path, help="every run as JSON")
    args = ap.parse_args()
    scenarios = [s.strip() for s in args.scenarios.split(",")]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        sys.exit(f"error: unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    strategies = [s.strip() for s in args.strategies.split(",")]
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        sys.exit(f"error: unknown strategy {unknown[0]!r}; known: {', '.join(STRATEGIES)}")
    jobs = [(sc, st, seed) for sc in scenarios for seed in range(1, args.seeds + 1) for st in strategies]
    if args.engine == "px4":
        if not args.px4_sitl or not Path(args.px4_sitl).is_file():
            sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
        if args.logs:
            args.logs.mkdir(parents=True, exist_ok=True)
        rows = asyncio.run(px4_campaign(args.px4_sitl, jobs, args.parallel, args.logs))
    else:
        with ProcessPoolExecutor(args.parallel) as pool:
            rows = []
            for row in pool.map(lockstep_trial, jobs):
                print(_line(row), flush=True)
                rows.append(row)
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    engine = "PX4 SITL (SIH), external-UAV mode" if args.engine == "px4" else "lockstep, PX4 emulated"
    print(
        f"\n{engine}; commit {commit}, {platform.machine()}, {os.cpu_count()} cores, {args.seeds} seeds a row"
    )
    summary = summarise(rows)
    print(markdown(summary))
    if args.out:
        meta = {"engine": args.engine, "commit": commit, "seeds": args.seeds, "cores": os.cpu_count()}
        args.out.write_text(
            json.dumps({**meta, "summary": summary, "runs": rows}, indent=1, default=str) + "\n"
        )


if __name__ == "__main__":
    main()
