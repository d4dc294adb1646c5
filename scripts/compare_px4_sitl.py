"""The simulator against real PX4 on whole missions: each mission flown by `offboard-lander fly` on
PX4 SITL (SIH) and on `offboard-lander sim` (sim_autopilot/worlds/sih_quadx.yaml: SIH's airframe
and PX4 SITL's EKF), one after the other in real time.
Prints, per action, its duration on each and the difference, and how far apart the two flights
were (the RMS distance between the UAV's positions at the same time since the action began), and
where each ended.

    PX4_SITL=/path/to/px4-sitl .venv/bin/python scripts/compare_px4_sitl.py [--missions a.yaml,...]
        [--runs 3] [--only px4|sim] [--logs DIR] [--from-logs DIR] [--out compare.json]

PX4 SITL's EKF moves a flight by seconds from one run to the next, so each mission is flown
``--runs`` times on each side (the simulator with world seeds 1..N) and the medians are compared,
with each side's range beside them.

Default missions: missions/takeoff_land.yaml and scripts/compare_missions/*.yaml (15 m and a long
leg, a climbing leg and a hold, short slow hops, a Return).
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml
from bench_px4_external import start_px4

from offboard_lander.sim_process import SimProcess, free_udp_port
from sim_autopilot.world_file import load_world

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = [
    ROOT / "missions" / "takeoff_land.yaml",
    *sorted((ROOT / "scripts" / "compare_missions").glob("*.yaml")),
]
SIM_WORLD = ROOT / "sim_autopilot" / "worlds" / "sih_quadx.yaml"  # SIH airframe, PX4 SITL's EKF
FLY_TIMEOUT_S = 400.0


async def fly(mission: Path, connection: str, system_id: int, log: Path) -> tuple[int, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "offboard_lander", "fly", "--mission", str(mission), "--connection", connection,
        "--system-id", str(system_id), "--command-port", "0", "--normal-priority", "--log", str(log),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), FLY_TIMEOUT_S)
    except TimeoutError:
        proc.kill()
        out, _ = await proc.communicate()
    return proc.returncode, out.decode()


async def on_px4(script: str, mission: Path, log: Path) -> tuple[int, str]:
    px4 = await start_px4(script)
    try:
        return await fly(mission, px4["url"], int(px4["sysid"]), log)
    finally:
        stop = await asyncio.create_subprocess_exec(script, "stop", px4["pid"])
        await asyncio.wait_for(stop.wait(), 30)


async def on_sim(world: Path, mission: Path, log: Path) -> tuple[int, str]:
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim:
        # fly as on PX4 SITL, which px4-sitl hands over once ready for takeoff: after the
        # simulated PX4's preflight checks have passed (the world's ready_after_s from its boot)
        await asyncio.sleep(load_world(world).uav.ready_after_s + 0.5)
        result = await fly(mission, sim.uav_url, 1, log)
        await sim.stop()
    return result


def actions(log: Path) -> list[dict]:
    """The flight log cut into its actions: name, start and end time, the positions in between and
    the flight modes seen (the log names each tick's action, not its index: two actions of one name
    in a row are one)."""
    with log.open() as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] not in ("", "idle")]
    out: list[dict] = []
    for r in rows:
        t = float(r["t_s"])
        pos = (float(r["uav_n_m"]), float(r["uav_e_m"]), float(r["uav_d_m"]))
        if not out or out[-1]["name"] != r["phase"]:
            out.append({"name": r["phase"], "t0": t, "t1": t, "track": [], "modes": []})
        act = out[-1]
        act["t1"] = t
        act["track"].append((t - act["t0"], pos))
        mode = r.get("uav_mode", "")
        if mode and (not act["modes"] or act["modes"][-1] != mode):
            act["modes"].append(mode)
    return out


def apart_m(a: list, b: list) -> float:
    """RMS distance between two tracks at the same times since their start (the shorter's span)."""
    span = min(a[-1][0], b[-1][0])
    if span <= 0:
        return math.nan

    def at(track, t):
        i = next((k for k, (tk, _) in enumerate(track) if tk >= t), len(track) - 1)
        return track[i][1]

    times = [k * 0.5 for k in range(int(span / 0.5) + 1)]
    return math.sqrt(sum(math.dist(at(a, t), at(b, t)) ** 2 for t in times) / len(times))


def _spread(values: list[float]) -> str:
    if not values:
        return "-"
    med = statistics.median(values)
    return f"{med:.1f}" if len(values) == 1 else f"{med:.1f} ({min(values):.1f}-{max(values):.1f})"


def compare(
    name: str, px4_runs: list[list[dict]], sim_runs: list[list[dict]]
) -> tuple[list[str], list[dict]]:
    """Per action: the median duration on each side (and its range over the runs), the medians'
    difference, the median RMS distance between the k-th flights of the two, the modes seen."""
    lines = [
        f"\n{name} ({len(px4_runs)} PX4 SITL flights, {len(sim_runs)} simulator flights)",
        "| action | PX4 SITL [s] | sim [s] | sim vs PX4 | apart, RMS [m] | modes PX4 / sim |",
        "|---|---|---|---|---|---|",
    ]
    rows = []
    n_actions = max((len(r) for r in px4_runs + sim_runs), default=0)
    for i in range(n_actions):
        px4 = [r[i] for r in px4_runs if i < len(r)]
        sim = [r[i] for r in sim_runs if i < len(r)]
        d_px4 = [a["t1"] - a["t0"] for a in px4]
        d_sim = [a["t1"] - a["t0"] for a in sim]
        names = {a["name"] for a in px4 + sim}
        diff = math.nan
        if d_px4 and d_sim and statistics.median(d_px4) > 0:
            diff = 100 * (statistics.median(d_sim) - statistics.median(d_px4)) / statistics.median(d_px4)
        apart = [apart_m(a["track"], b["track"]) for a, b in zip(px4, sim, strict=False)]
        apart = [x for x in apart if math.isfinite(x)]
        modes = " / ".join(
            ">".join(statistics.mode(tuple(a["modes"]) for a in side)) if side else "-" for side in (px4, sim)
        )
        row = {
            "action": "/".join(sorted(names)), "px4_s": d_px4, "sim_s": d_sim, "sim_vs_px4_pct": diff,
            "apart_m": statistics.median(apart) if apart else math.nan, "modes": modes,
        }  # fmt: skip
        rows.append(row)
        lines.append(
            f"| {row['action']} | {_spread(d_px4)} | {_spread(d_sim)} | "
            f"{'-' if math.isnan(diff) else f'{diff:+.0f} %'} | {row['apart_m']:.2f} | {modes} |"
        )
    for who, runs in (("PX4 SITL", px4_runs), ("sim", sim_runs)):
        ends = [r[-1]["track"][-1][1] for r in runs if r]
        if ends:
            lines.append(f"{who} ended at " + ", ".join(f"({n:+.2f}, {e:+.2f}, {d:+.2f})" for n, e, d in ends)
                         + " m local NED")  # fmt: skip
    return lines, rows


def flown(folder: Path, stem: str, who: str) -> list[tuple[Path, int]]:
    """The flight logs of one mission on one side, in flight order."""
    logs = []
    for log in folder.glob(f"{stem}_{who}_*.csv"):
        k = log.stem.rsplit("_", 1)[1]
        if k.isdigit():
            logs.append((log, int(k)))
    return sorted(logs, key=lambda lk: lk[1])


def sim_world(seed: int) -> dict:
    return {**yaml.safe_load(SIM_WORLD.read_text()), "seed": seed}


def fly_all(args, missions: list[Path], folder: Path) -> None:
    """Every mission, ``args.runs`` times on each side asked for; the logs go to ``folder``."""
    world = folder / "sih_world.yaml"
    for mission in missions:
        for k in range(1, args.runs + 1):
            for who in ("px4", "sim"):
                if args.only not in (None, who):
                    continue
                if who == "px4":
                    run = on_px4(args.px4_sitl, mission, folder / f"{mission.stem}_px4_{k}.csv")
                else:
                    world.write_text(yaml.safe_dump(sim_world(k)))
                    run = on_sim(world, mission, folder / f"{mission.stem}_sim_{k}.csv")
                rc, out = asyncio.run(run)
                (folder / f"{mission.stem}_{who}_{k}.txt").write_text(out)
                outcome = next(
                    (ln for ln in reversed(out.splitlines()) if ln.startswith("mission ")), "no outcome"
                )
                print(f"{mission.stem} on {who}, flight {k}: exit {rc}, {outcome}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--missions", help="comma-separated mission files (default: see above)")
    ap.add_argument("--runs", type=int, default=3, help="flights of each mission on each side (default 3)")
    ap.add_argument("--only", choices=("px4", "sim"), help="fly on this side only")
    ap.add_argument("--logs", type=Path, help="keep every flight log (CSV) and output in this folder")
    ap.add_argument("--from-logs", type=Path, help="fly nothing: tabulate the logs in this folder")
    ap.add_argument("--out", type=Path, help="write the per-action figures as JSON")
    args = ap.parse_args()
    if args.runs < 1:
        sys.exit("error: --runs must be at least 1")
    missions = [Path(m) for m in args.missions.split(",")] if args.missions else MISSIONS
    for m in missions:
        if not m.is_file():
            sys.exit(f"error: {m}: no such mission file")
    if (
        args.from_logs is None
        and args.only != "sim"
        and (not args.px4_sitl or not Path(args.px4_sitl).is_file())
    ):
        sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.from_logs or args.logs or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        if args.from_logs is None:
            fly_all(args, missions, folder)
        lines = [f"commit {commit}, {platform.machine()}, {os.cpu_count()} cores, PX4 SITL (SIH) vs sim"]
        results = {}
        for mission in missions:
            runs, failed = {}, []
            for who in ("px4", "sim"):
                runs[who] = []
                for log, k in flown(folder, mission.stem, who):
                    out = log.with_suffix(".txt")
                    if out.is_file() and "mission completed" in out.read_text():
                        runs[who].append(actions(log))
                    else:  # an emergency ends a flight early: its actions would not line up
                        failed.append(f"{who} flight {k}")
            table, results[mission.stem] = compare(mission.stem, runs["px4"], runs["sim"])
            lines += table + ([f"left out, not completed: {', '.join(failed)}"] if failed else [])
    print("\n".join(lines))
    if args.out:
        clean = json.loads(json.dumps(results), parse_constant=lambda _: None)  # NaN: null
        args.out.write_text(json.dumps(clean, indent=1) + "\n")


if __name__ == "__main__":
    main()
