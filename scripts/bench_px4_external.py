"""Real PX4 lands on the simulated pad: `missions/land.yaml` flown by PX4 SITL (SIH) in external-UAV
mode, several runs per pad speed, one after the other (real time). Prints what it measured: landed
on the pad, the distance to the marker's centre at the first touchdown (PX4's ground truth), the
relative speed, and the time from the land command to that touchdown.

    PX4_SITL=/path/to/px4-sitl .venv/bin/python scripts/bench_px4_external.py --speeds 0,0.4,1.0 --runs 3

``px4-sitl`` is the script that starts one PX4 SITL and prints its pid and URL (`px4-sitl start
[--instance N]`, `px4-sitl stop PID`); give it with --px4-sitl or the PX4_SITL variable.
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

from offboard_lander.sim_process import SimProcess, free_udp_port, start_px4_sitl, watch_fly

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT / "sim_autopilot" / "worlds" / "px4_sitl.yaml"
MISSION = ROOT / "missions" / "land.yaml"


async def start_px4(script: str) -> dict:
    # from instance 2: PX4's system id (instance + 1) is not the UGV's 2
    rc, out, err = await start_px4_sitl(script, range(2, 31))
    if rc != 0:
        sys.exit(f"px4-sitl start failed: {err[-500:]}")
    return dict(part.split("=", 1) for part in out.strip().splitlines()[-1].split())


PAD_MAX_SPEED_M_S = 1.0  # the world's UGV (the Husky's) drives no faster: a faster pad is told so
FAST_PAD = {"max_speed_m_s": 3.5, "max_accel_m_s2": 1.5}  # as the landing benchmark's fast rows


def pad_world(seed: int, segment: dict) -> dict:
    """sim_autopilot/worlds/px4_sitl.yaml with the pad driving ``segment`` (world file's motion)."""
    data = yaml.safe_load(WORLD.read_text())
    data["seed"] = seed
    data["ugv"]["motion"]["segments"] = [{"duration_s": 3600, **segment}]
    if segment.get("speed_m_s", 0.0) > PAD_MAX_SPEED_M_S:
        data["ugv"]["shape"] = {**data["ugv"]["shape"], **FAST_PAD}
    return data


async def start_estimator(px4: dict) -> None:
    """PX4's landing_target_estimator, which SIH's airframe does not start (PX4's module client
    beside the running px4 binary)."""
    exe = Path(os.readlink(f"/proc/{px4['pid']}/exe"))
    client = exe.with_name("px4-landing_target_estimator")
    proc = await asyncio.create_subprocess_exec(
        str(client), "--instance", px4["instance"], "start", cwd=px4["workdir"],
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), 30)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        sys.exit("landing_target_estimator start: no answer from PX4's module client in 30 s")
    if proc.returncode != 0:
        sys.exit(f"landing_target_estimator start failed: {out.decode(errors='replace')[-300:]}")


async def one_run(
    script: str,
    speed_m_s: float,
    seed: int,
    folder: Path,
    logs: Path | None,
    mission: Path,
    world_data: dict | None = None,
    estimator: bool = False,
    name: str = "",
) -> dict:
    """One flight of ``mission`` by a fresh PX4 SITL over the pad (``world_data``, else the pad
    straight at ``speed_m_s``); ``estimator``: PX4's landing_target_estimator started first."""
    data = world_data or pad_world(seed, {"type": "constant", "speed_m_s": speed_m_s})
    name = name or f"{speed_m_s}_{seed}"
    world = folder / f"pad_{name}.yaml"
    world.write_text(yaml.safe_dump(data))
    px4 = await start_px4(script)
    try:
        if estimator:
            await start_estimator(px4)
        gcs = 18570 + int(px4["instance"])
        extra = ["--external-uav", f"udpout:127.0.0.1:{gcs}", "--external-uav-sysid", px4["sysid"]]
        async with SimProcess(free_udp_port(), free_udp_port(), world=world, extra=extra) as sim:
            sim_t0 = time.monotonic()  # the simulator's clock starts as it says it is ready
            fly = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "offboard_lander", "fly", "--mission", str(mission),
                "--connection", px4["url"], "--system-id", px4["sysid"], "--ugv", sim.ugv_url,
                "--camera", sim.camera_url, "--deck-height", "0", "--command-port", "0", "--normal-priority",
                "--set-params",
                *(["--log", str(logs / f"fly_{name}.csv")] if logs else []),
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
            )  # fmt: skip
            lines, land_at, ended = await watch_fly(fly, 300.0, "uav: land_on_ugv")
            rc = fly.returncode if ended else None
            await asyncio.sleep(1.0)
            await sim.stop()
        report = sim.report
    finally:
        stop = await asyncio.create_subprocess_exec(script, "stop", px4["pid"])
        await asyncio.wait_for(stop.wait(), 30)
    touchdowns = report["uav"]["touchdowns"] if report else []
    first = touchdowns[0] if touchdowns else None
    outcome = next((ln.strip() for ln in reversed(lines) if ln.startswith("mission ")), "no outcome")
    row = {"speed_m_s": speed_m_s, "seed": seed, "rc": rc, "outcome": outcome, "touchdown": first}
    if logs:
        (logs / f"fly_{name}.txt").write_text("".join(lines))
    if first is not None and land_at is not None:  # the simulator's clock runs in real time
        row["land_to_touchdown_s"] = round(first["time_s"] - (land_at - sim_t0), 1)
    return row


def table(rows: list[dict]) -> str:
    out = [
        "| pad speed [m/s] | runs | completed | on the pad | error median / max [m] "
        "| ahead / right of it median [m] | rel. speed median [m/s] | land cmd -> touchdown median [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for speed in sorted({r["speed_m_s"] for r in rows}):
        rs = [r for r in rows if r["speed_m_s"] == speed]
        tds = [r["touchdown"] for r in rs if r["touchdown"]]
        on = [t for t in tds if t["on_ugv_deck"]]
        errs = [t["marker_distance_m"] for t in on]
        err = f"{statistics.median(errs):.3f} / {max(errs):.3f}" if errs else "nan"
        rel = f"{statistics.median(t['rel_speed_m_s'] for t in on):.2f}" if on else "nan"
        fwd, right = (
            (statistics.median(t["marker_offset_fwd_right_m"][i] for t in on) for i in (0, 1))
            if on
            else (math.nan,) * 2
        )
        times = [r["land_to_touchdown_s"] for r in rs if "land_to_touchdown_s" in r]
        t = f"{statistics.median(times):.1f}" if times else "nan"
        done = sum(r["rc"] == 0 for r in rs)
        out.append(
            f"| {speed:.1f} | {len(rs)} | {done} | {len(on)} | {err} "
            f"| {fwd:+.3f} / {right:+.3f} | {rel} | {t} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--speeds", default="0,0.4,1.0")
    ap.add_argument("--runs", type=int, default=3, help="per speed (world seeds 1..N)")
    ap.add_argument("--out", type=Path, help="write every run as JSON")
    ap.add_argument(
        "--overrides",
        type=json.loads,
        default={},
        help="landing overrides, e.g. '{\"descent_cone_per_m\": 0}'",
    )
    ap.add_argument("--logs", type=Path, help="write each run's flight log (CSV) and output in this folder")
    args = ap.parse_args()
    if not args.px4_sitl or not Path(args.px4_sitl).is_file():
        sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
    speeds = [float(s) for s in args.speeds.split(",")]
    if args.logs:
        args.logs.mkdir(parents=True, exist_ok=True)
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True, cwd=ROOT)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        mission = Path(tmp) / "land.yaml"
        data = yaml.safe_load(MISSION.read_text())
        data["landing"]["overrides"] = {**(data["landing"].get("overrides") or {}), **args.overrides}
        mission.write_text(yaml.safe_dump(data))
        for speed in speeds:
            for seed in range(1, args.runs + 1):
                row = asyncio.run(one_run(args.px4_sitl, speed, seed, Path(tmp), args.logs, mission))
                td = row["touchdown"] or {}
                off, on = td.get("marker_distance_m"), td.get("on_ugv_deck")
                fr = td.get("marker_offset_fwd_right_m")
                print(
                    f"{speed:.1f} m/s seed {seed}: {row['outcome']}; touchdown {off} m off "
                    f"(ahead, right: {fr}), on pad {on}"
                )
                rows.append(row)
    print(
        f"\ncommit {commit.stdout.strip()}, {platform.machine()}, {os.cpu_count()} cores, PX4 SITL (SIH)"
        + (f", landing overrides {args.overrides}" if args.overrides else "")
    )
    print(table(rows))
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
