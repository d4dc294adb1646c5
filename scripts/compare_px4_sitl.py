"""The simulator against real PX4 on whole missions: each mission flown by `offboard-lander fly` on
PX4 SITL (SIH) and on `offboard-lander sim` (airframe sih-quadx), one after the other in real time.
Prints, per action, its duration on each and the difference, and how far apart the two flights
were (the RMS distance between the UAV's positions at the same time since the action began), and
where each ended.

    PX4_SITL=/path/to/px4-sitl .venv/bin/python scripts/compare_px4_sitl.py [--missions a.yaml,...]
        [--logs DIR] [--out compare.json]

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
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml
from bench_px4_external import start_px4

from offboard_lander.sim_process import SimProcess, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = [
    ROOT / "missions" / "takeoff_land.yaml",
    *sorted((ROOT / "scripts" / "compare_missions").glob("*.yaml")),
]
SIM_WORLD = {  # PX4's SIH airframe, off the UGV, the UGV parked out of the way
    "version": 1,
    "uav": {"airframe": "sih-quadx", "start": {"on_ugv": False}},
    "ugv": {"motion": None, "start": {"north_m": -40.0, "east_m": -40.0}},
}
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
        result = await fly(mission, sim.uav_url, 1, log)
        await sim.stop()
    return result


def actions(log: Path) -> list[dict]:
    """The flight log cut into its actions: name, start and end time, and the positions in between
    (the log names each tick's action, not its index: two actions of one name in a row are one)."""
    with log.open() as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] not in ("", "idle")]
    out: list[dict] = []
    for r in rows:
        t = float(r["t_s"])
        pos = (float(r["uav_n_m"]), float(r["uav_e_m"]), float(r["uav_d_m"]))
        if not out or out[-1]["name"] != r["phase"]:
            out.append({"name": r["phase"], "t0": t, "t1": t, "track": []})
        out[-1]["t1"] = t
        out[-1]["track"].append((t - out[-1]["t0"], pos))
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


def compare(name: str, px4: list[dict], sim: list[dict]) -> list[str]:
    lines = [
        f"\n{name}",
        "| action | PX4 SITL [s] | sim [s] | sim vs PX4 | apart, RMS [m] |",
        "|---|---|---|---|---|",
    ]
    for a, b in zip(px4, sim, strict=False):
        d_px4, d_sim = a["t1"] - a["t0"], b["t1"] - b["t0"]
        diff = f"{100 * (d_sim - d_px4) / d_px4:+.0f} %" if d_px4 > 0 else "-"
        same = a["name"] if a["name"] == b["name"] else f"{a['name']} / {b['name']}"
        lines.append(
            f"| {same} | {d_px4:.1f} | {d_sim:.1f} | {diff} | {apart_m(a['track'], b['track']):.2f} |"
        )
    if len(px4) != len(sim):
        lines.append(f"(PX4 flew {len(px4)} actions, the simulator {len(sim)})")
    for who, acts in (("PX4 SITL", px4), ("sim", sim)):
        if acts:
            n, e, d = acts[-1]["track"][-1][1]
            lines.append(f"{who} ended at ({n:+.2f}, {e:+.2f}, {d:+.2f}) m local NED")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--missions", help="comma-separated mission files (default: see above)")
    ap.add_argument("--logs", type=Path, help="keep every flight log (CSV) and output in this folder")
    ap.add_argument("--out", type=Path, help="write the per-action figures as JSON")
    args = ap.parse_args()
    if not args.px4_sitl or not Path(args.px4_sitl).is_file():
        sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
    missions = [Path(m) for m in args.missions.split(",")] if args.missions else MISSIONS
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    lines, results = (
        [f"commit {commit}, {platform.machine()}, {os.cpu_count()} cores, PX4 SITL (SIH) vs sim"],
        {},
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.logs or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        world = Path(tmp) / "sih.yaml"
        world.write_text(yaml.safe_dump(SIM_WORLD))
        for mission in missions:
            name = mission.stem
            runs = {}
            for who, run in (("px4", lambda log: on_px4(args.px4_sitl, mission, log)),  # noqa: B023
                             ("sim", lambda log: on_sim(world, mission, log))):  # noqa: B023  # fmt: skip
                log = folder / f"{name}_{who}.csv"
                rc, out = asyncio.run(run(log))
                (folder / f"{name}_{who}.txt").write_text(out)
                outcome = next(
                    (ln for ln in reversed(out.splitlines()) if ln.startswith("mission ")), "no outcome"
                )
                print(f"{name} on {who}: exit {rc}, {outcome}", flush=True)
                runs[who] = actions(log) if log.is_file() else []
            lines += compare(name, runs["px4"], runs["sim"])
            results[name] = {
                w: [{k: a[k] for k in ("name", "t0", "t1")} for a in acts] for w, acts in runs.items()
            }
    print("\n".join(lines))
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
