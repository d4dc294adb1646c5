"""Benchmark the camera and the vision pipeline, and measure detection against altitude.

    python scripts/bench_vision.py [--samples 100] [--plot docs/vision_accuracy.png]

1. render time per frame (the simulator's camera, lockstep);
2. detection time per frame, full-frame search against ROI tracking, over a descent;
3. detection rate and horizontal error against the height above the deck (random tilt up to 15 deg,
   yaw, UGV heading, landing-like relative motion, noise and blur), at 640x480 and 1280x720;
4. capture-to-observation latency through the real MJPEG stream (decode + detect + transform).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import platform
import statistics
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vision.calibration import pinhole
from offboard_lander.vision.detector import MarkerDetector, best_detection
from offboard_lander.vision.markers import MarkerTable
from offboard_lander.vision.mjpeg_source import decode_jpeg
from offboard_lander.vision.open_source import open_frame_source
from offboard_lander.vision.pipeline import VisionPipeline
from offboard_lander.vision.transform import CameraMount, PoseHistory, VehiclePose, observe
from sim_autopilot.camera.stream import encode_jpeg
from sim_autopilot.camera.views import pose_uav, random_view
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world

HEIGHTS_M = (0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 8.0, 10.0, 12.0)


def world(width: int = 640, height: int = 480, seed: int = 1) -> World:
    return World(
        parse_world(
            {
                "seed": seed,
                "uav": {"start": {"on_ugv": False}},
                "ugv": {"motion": None},
                "camera": {"width_px": width, "height_px": height},
            }
        )
    )


def stats_ms(values_s: list[float]) -> tuple[float, float]:
    v = sorted(x * 1000 for x in values_s)
    return statistics.median(v), v[int(0.95 * (len(v) - 1))]


def render_times(n: int = 200) -> list[tuple[float, float, float]]:
    w = world()
    out = []
    for h in (0.3, 1.0, 3.0, 7.0):
        pose_uav(w, 0.05, 0.05, h, 0.05, 0.02, 0.3, vel=(0.3, 0.2, 0.1))
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            w.camera.capture()
            times.append(time.perf_counter() - t0)
        out.append((h, *stats_ms(times)))
    return out


def descent_frames(n: int = 300) -> list[np.ndarray]:
    w = world()
    rng = np.random.default_rng(5)
    frames = []
    for k in range(n):
        h = 7.0 * (1 - k / n) + 0.3
        drift = 0.2 * math.sin(k / 20)
        pose_uav(w, drift, -drift / 2, h, rng.normal(0, 0.03), rng.normal(0, 0.03), 0.2, vel=(0.3, 0.1, 0.3))
        frames.append(w.camera.capture().image)
    return frames


def detect_times(frames: list[np.ndarray], roi: bool) -> tuple[list[float], MarkerDetector, list[int]]:
    """Each frame's detection time [s], the detector, and the pixels each detection searched."""
    det = MarkerDetector(MarkerTable(), pinhole(), roi_tracking=roi)
    times, searched = [], []
    for img in frames:
        t0 = time.perf_counter()
        det.detect(img)
        times.append(time.perf_counter() - t0)
        searched.append(det.searched_px)
    return times, det, searched


def cost_model(times_s: list[float], searched_px: list[int]) -> tuple[float, float, float]:
    """Detection time = fixed + per-megapixel x the megapixels searched (MarkerDetector.searched_px),
    fitted by least squares (the world file's lockstep.detect_fixed_s and detect_s_per_mpx); and the
    fit's median relative error."""
    t = np.array(times_s)
    a = np.column_stack([np.ones(len(t)), np.array(searched_px) / 1e6])
    (fixed, per_mpx), *_ = np.linalg.lstsq(a, t, rcond=None)
    return float(fixed), float(per_mpx), float(np.median(np.abs(a @ (fixed, per_mpx) - t) / t))


def accuracy(samples: int, width: int, height: int) -> list[dict]:
    w = world(width, height, seed=21)
    rng = np.random.default_rng(21)
    cal = pinhole(width, height)
    det = MarkerDetector(MarkerTable(), cal, roi_tracking=False)
    rows = []
    for h in HEIGHTS_M:
        hits, horiz, vert, ids = 0, [], [], set()
        for _ in range(samples):
            roll, pitch, yaw = random_view(w, rng, h)
            frame = w.camera.capture()
            best = best_detection(det.detect(frame.image))
            if best is None:
                continue
            hits += 1
            ids.add(best.marker_id)
            pose = VehiclePose(frame.capture_time_s, roll, pitch, yaw, tuple(frame.truth.uav_pos_ned_m))
            obs = observe(best, pose, CameraMount(), frame.capture_time_s)
            e = np.array(obs.rel_ned_m) - frame.truth.marker_rel_uav_ned_m
            horiz.append(math.hypot(e[0], e[1]))
            vert.append(abs(e[2]))
        rows.append(
            {
                "height_m": h,
                "rate": hits / samples,
                "median_cm": 100 * float(np.median(horiz)) if horiz else math.nan,
                "p95_cm": 100 * float(np.percentile(horiz, 95)) if horiz else math.nan,
                "vertical_median_cm": 100 * float(np.median(vert)) if vert else math.nan,
                "markers": "+".join(str(i) for i in sorted(ids)),
            }
        )
    return rows


async def stream_latency(n: int = 150) -> tuple[float, float, float, float]:
    """(median, p95) of capture -> frame received, and of capture -> observation ready, in ms."""
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        poses = PoseHistory()
        pipeline = VisionPipeline(MarkerDetector(MarkerTable(), pinhole()), CameraMount(), poses)
        received, observed = [], []
        async with open_frame_source(sim.camera_url) as source:
            for _ in range(n):
                frame = await source.read(2.0)
                t_rx = time.monotonic()
                # the UAV rests on the deck (the default world): its pose is known at every instant
                poses.add(VehiclePose(frame.capture_time_s, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0)))
                result = await pipeline.process(frame)
                t_obs = time.monotonic()
                if frame.captured_monotonic_s is not None and result.observation is not None:
                    received.append(t_rx - frame.captured_monotonic_s)
                    observed.append(t_obs - frame.captured_monotonic_s)
        pipeline.close()
    return (*stats_ms(received), *stats_ms(observed))


def plot(rows_vga: list[dict], rows_hd: list[dict], out: Path) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for rows, label, style in ((rows_vga, "640x480", "o-"), (rows_hd, "1280x720", "s--")):
        hs = [r["height_m"] for r in rows]
        a.plot(hs, [100 * r["rate"] for r in rows], style, label=label)
        b.plot(hs, [r["median_cm"] for r in rows], style, label=f"{label} median")
        b.plot(hs, [r["p95_cm"] for r in rows], style, alpha=0.4, label=f"{label} p95")
    a.axhline(95, color="grey", lw=0.8, ls=":")
    a.set(xlabel="height above the deck [m]", ylabel="frames with a detection [%]", ylim=(0, 105))
    a.set_title("detection rate (0.4 m tag, 0.06 m nested)")
    b.set(xlabel="height above the deck [m]", ylabel="horizontal error [cm]", yscale="log")
    b.set_title("tag position error in NED (vs simulator truth)")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=100)
    p.add_argument(
        "--plot", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "vision_accuracy.png"
    )
    args = p.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}\n")

    print("| render, 640x480 | median [ms] | p95 [ms] |\n|---|---|---|")
    for h, med, p95 in render_times():
        print(f"| {h:.1f} m above the deck | {med:.3f} | {p95:.3f} |")

    jpegs = [encode_jpeg(f, 85) for f in descent_frames()]  # as the stream sends them
    t0 = time.perf_counter()
    frames = [decode_jpeg(j) for j in jpegs]  # as the lander decodes them
    decode_ms = 1000 * (time.perf_counter() - t0) / len(frames)
    full, _, full_px = detect_times(frames, roi=False)
    roi, det, roi_px = detect_times(frames, roi=True)
    fm, fp = stats_ms(full)
    rm, rp = stats_ms(roi)
    cols = "median [ms] | p95 [ms] | total [ms]"
    print(f"\n| detection over a 7 m -> 0.3 m descent ({len(frames)} frames) | {cols} |")
    print("|---|---|---|---|")
    print(f"| full-frame search | {fm:.2f} | {fp:.2f} | {1000 * sum(full):.0f} |")
    print(f"| ROI tracking | {rm:.2f} | {rp:.2f} | {1000 * sum(roi):.0f} |")
    hits, fulls, same = det.stats["roi_hit"], det.stats["full_frame"], det.stats["roi_same_size"]
    print(
        f"speed-up (median): {fm / rm:.1f}x, (total) {sum(full) / sum(roi):.1f}x; ROI hits {hits} "
        f"({same} by the same-size search), full-frame searches {fulls}"
    )
    fixed, per_mpx, rel = cost_model(full + roi, full_px + roi_px)
    print(
        f"lockstep's costs: JPEG decode {decode_ms:.2f} ms a frame (lockstep.decode_s); detection "
        f"{1000 * fixed:.2f} ms + {1000 * per_mpx:.1f} ms per megapixel searched, a pixel once per "
        f"threshold window (both runs fitted, median error {100 * rel:.0f} %; lockstep.detect_fixed_s, "
        "detect_s_per_mpx)"
    )

    vga = accuracy(args.samples, 640, 480)
    hd = accuracy(args.samples, 1280, 720)
    for name, rows in (("640x480", vga), ("1280x720", hd)):
        cols = "detected | horizontal error median [cm] | p95 [cm] | vertical median [cm] | marker"
        print(f"\n| {name}: height [m] | {cols} |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            cells = [f"{r['height_m']:.1f}", f"{100 * r['rate']:.0f} %", f"{r['median_cm']:.2f}"]
            cells += [f"{r['p95_cm']:.2f}", f"{r['vertical_median_cm']:.1f}", r["markers"]]
            print("| " + " | ".join(cells) + " |")
    plot(vga, hd, args.plot)
    print(f"\nplot: {args.plot}")

    rx_med, rx_p95, obs_med, obs_p95 = asyncio.run(stream_latency())
    print("\n| through the MJPEG stream (30 ms configured camera latency) | median [ms] | p95 [ms] |")
    print("|---|---|---|")
    print(f"| capture -> frame decoded by the lander | {rx_med:.1f} | {rx_p95:.1f} |")
    print(f"| capture -> tag position in NED | {obs_med:.1f} | {obs_p95:.1f} |")


if __name__ == "__main__":
    main()
