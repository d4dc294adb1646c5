"""Lockstep against real time: the same landings, the same worlds and seeds, flown both ways.

    python scripts/compare_lockstep_realtime.py [--seeds 10] [--speeds 0,0.4,1.0] [--out cmp.json]

Each trial flies missions/land.yaml (take off, go to (-10, 20) m, land on the UGV) in the realistic
world with the UGV driving north at the row's speed. Lockstep: offboard_lander.trial in this process
(virtual time, the world's lockstep costs spent on it). Real time: `offboard-lander sim` in its own
process and `offboard-lander fly` against it over MAVLink (MAVSDK, the MJPEG camera stream, the
simulator's calibration file), the simulator kept running 3 s after `fly` ends, as lockstep's world
runs on after its app. Both are judged on the simulator's ground truth alone, by one rule
(sim_autopilot/outcome.py: footprint on the deck, <= 0.5 m/s, level, still there 2 s later, and the
app ended well). Real-time trials run one after another (about a minute each); lockstep's first.
Prints, per row and way: landed, touchdown error median and p95 over all trials, relative speed.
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
import time
from pathlib import Path

import yaml

from offboard_lander.errors import LanderError
from offboard_lander.mission.schema import Mission, load_mission
from offboard_lander.preflight import PARAMS, Needs, assess, settable
from offboard_lander.sim_process import SimProcess, free_udp_port, watch_fly
from offboard_lander.trial import APP_GONE_S, EMERGENCY_MAX_S, run_trial
from sim_autopilot.outcome import not_landed_because
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "land.yaml"
FLY_TIMEOUT_S = 300.0


def world_data(speed_m_s: float, seed: int) -> dict:
    drive = {"type": "constant", "speed_m_s": speed_m_s, "duration_s": 3600}
    return {"seed": seed, "ugv": {"motion": {"segments": [drive]}}}


def fly_set_params(data: dict, mission: Mission) -> dict[str, float]:
    """What `fly --set-params` sets on this world's simulated PX4 for the mission (its preflight)."""
    params = World(parse_world(data)).uav.params
    values = {name: params[name] if name in params else None for name, _ in PARAMS}  # noqa: SIM401
    return settable(assess(values, Needs.of(mission)))


def judged(touchdowns: list[dict], land_command_s: float | None, app_ok: bool) -> dict:
    """trial_metrics' rule, from the truth: the first touchdown after the land command."""
    first = next(
        (td for td in touchdowns if land_command_s is not None and td["time_s"] >= land_command_s), None
    )
    why = not_landed_because(first) + ([] if app_ok else ["the lander failed"])
    return {
        "success": not why,
        "not_landed_because": why,
        "touchdown_error_m": first["marker_distance_m"] if first else math.inf,
        "rel_speed_m_s": first["rel_speed_m_s"] if first else math.nan,
    }


def lockstep_trial(speed_m_s: float, seed: int, mission: Mission) -> dict:
    data = world_data(speed_m_s, seed)
    data["uav"] = {"params": fly_set_params(data, mission)}  # the PX4 that `fly --set-params` flies
    report = run_trial(parse_world(data), mission)
    lander = report["lander"]
    return judged(report["uav"]["touchdowns"], lander.get("land_command_s"), lander["error"] is None)


async def realtime_trial(speed_m_s: float, seed: int, mission: Mission, folder: Path) -> dict:
    world = folder / f"world_{speed_m_s}_{seed}.yaml"
    world.write_text(yaml.safe_dump(world_data(speed_m_s, seed)))
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim:
        mission_data = yaml.safe_load(MISSION.read_text())
        mission_data["uav"]["camera"]["calibration"] = str(sim.calibration_path)  # as a user calibrates
        flown = folder / "land.yaml"
        flown.write_text(yaml.safe_dump(mission_data))
        fly = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "offboard_lander", "fly", "--mission", str(flown),
            "--connection", sim.uav_url, "--ugv", sim.ugv_url, "--camera", sim.camera_url,
            "--command-port", "0", "--set-params",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
        )  # fmt: skip
        # lockstep's bound, and a minute to connect and check the parameters
        bound_s = mission.timeouts_s + EMERGENCY_MAX_S + 60.0
        lines, land_at, _ = await watch_fly(fly, bound_s, "uav: land_on_ugv")
        await asyncio.sleep(APP_GONE_S)  # the world runs on after the app, as in lockstep
        await sim.stop()
    report = sim.report or {}
    t0 = report.get("realtime", {}).get("t0_monotonic_s")
    land_s = land_at - t0 if land_at is not None and t0 is not None else None  # on the world's clock
    row = judged(report.get("uav", {}).get("touchdowns", []), land_s, fly.returncode == 0)
    if report.get("realtime", {}).get("overruns"):
        row["simulator_overruns"] = report["realtime"]["overruns"]  # it fell behind real time
    if fly.returncode != 0:
        row["fly_tail"] = [ln.strip() for ln in lines[-3:]]
    return row


def agreement(rows: list[dict]) -> tuple[float, float]:
    """The landed share (%) and the touchdown error's median over all trials (m)."""
    return 100 * sum(r["success"] for r in rows) / len(rows), statistics.median(
        r["touchdown_error_m"] for r in rows
    )


def summary(rows: list[dict]) -> str:
    if not rows:
        return "| - | - | - | - |"
    errs = sorted(r["touchdown_error_m"] for r in rows)
    p95 = errs[min(len(errs) - 1, math.ceil(0.95 * len(errs)) - 1)]
    speeds = [r["rel_speed_m_s"] for r in rows if math.isfinite(r["rel_speed_m_s"])]
    landed = sum(r["success"] for r in rows)
    rel = f"{statistics.median(speeds):.2f}" if speeds else "nan"
    share = f"{landed}/{len(rows)} ({100 * landed / len(rows):.0f} %)"
    return f"| {share} | {statistics.median(errs):.3f} | {p95:.3f} | {rel} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--speeds", default="0,0.4,1.0")
    ap.add_argument("--out", type=Path, help="write every trial as JSON")
    args = ap.parse_args()
    if args.seeds < 1:
        sys.exit("error: --seeds must be at least 1")
    try:
        speeds = [float(s) for s in args.speeds.split(",")]
    except ValueError:
        sys.exit(f"error: --speeds {args.speeds!r}: give speeds in m/s separated by commas")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True, cwd=ROOT).stdout.strip() or "?"
    cpu = platform.processor() or platform.machine()
    print(f"commit {commit}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}")
    mission = load_mission(MISSION)
    results: dict[str, dict[str, list[dict]]] = {"lockstep": {}, "real time": {}}
    t0 = time.perf_counter()
    for speed in speeds:
        results["lockstep"][str(speed)] = [lockstep_trial(speed, s, mission) | {"seed": s} for s in seeds]
    lockstep_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="cmp-") as tmp:
        for speed in speeds:
            rows = results["real time"].setdefault(str(speed), [])
            for s in seeds:
                try:
                    row = asyncio.run(realtime_trial(speed, s, mission, Path(tmp)))
                except (OSError, LanderError) as err:  # the simulator did not start, or died
                    row = {"success": False, "not_landed_because": [f"not flown: {err}"],
                           "touchdown_error_m": math.inf, "rel_speed_m_s": math.nan}  # fmt: skip
                rows.append(row | {"seed": s})
                print(f"real time {speed} m/s seed {s}: {rows[-1]}", file=sys.stderr, flush=True)
    realtime_s = time.perf_counter() - t0 - lockstep_s
    n = len(speeds) * len(seeds)
    print(f"{n} trials each way: lockstep {lockstep_s:.0f} s, real time {realtime_s:.0f} s\n")
    print("| UGV speed [m/s] | way | landed | error median [m] | p95 [m] | rel. speed median [m/s] |")
    print("|---|---|---|---|---|---|")
    apart = []
    for speed in speeds:
        ways = [results[way][str(speed)] for way in results]
        for way, rows in zip(results, ways, strict=True):
            print(f"| {speed:.1f} | {way} {summary(rows)}")
        (rate_a, med_a), (rate_b, med_b) = (agreement(rows) for rows in ways)
        if abs(rate_a - rate_b) > 5.0 or not abs(med_a - med_b) <= 0.01:
            rates, medians = f"{rate_a:.0f} % vs {rate_b:.0f} %", f"{med_a:.3f} vs {med_b:.3f} m"
            apart.append(f"{speed:g} m/s: landed {rates}, medians {medians}")
    print("\nagree within 5 points and 1 cm on every row" if not apart else "\napart: " + "; ".join(apart))
    if args.out:
        args.out.write_text(json.dumps(results, indent=1, default=str) + "\n")
    sys.exit(1 if apart else 0)


if __name__ == "__main__":
    main()
