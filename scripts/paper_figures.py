"""The paper's Figures 4 and 5, reproduced from lockstep trials in one command.

    python scripts/paper_figures.py [--seed 101] [--out docs]

- Figure 4: the estimated UGV velocity over time for UGV speeds 0-1 m/s, both presets (the
  paper's least squares while holding still, and the default Kalman tracker while following),
  with the true speeds dashed. -> OUT/fig4_estimates.png
- Figure 5: the landing at 0.4 m/s, positions with the phases shaded, plus the estimate, the
  error and the commands (`offboard-lander plot` of the trial's flight log). -> OUT/fig5_landing.png
"""

from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from offboard_lander.flightlog import read_log
from offboard_lander.mission.schema import load_mission
from offboard_lander.plot import plot_flight
from offboard_lander.trial import run_trial
from sim_autopilot.world_file import parse_world

ROOT = Path(__file__).resolve().parents[1]
SPEEDS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def trial(speed: float, preset: str, seed: int, log: Path) -> Path:
    cv2.setNumThreads(1)
    world = parse_world(
        {
            "seed": seed,
            "ugv": {"motion": {"segments": [{"type": "constant", "speed_m_s": speed, "duration_s": 3600}]}},
        }
    )
    run_trial(world, load_mission(ROOT / "missions" / "land.yaml").with_preset(preset), log)
    return log


def figure4(logs: dict[tuple[str, float], Path], out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, preset in zip(axes, ("paper", "default"), strict=True):
        for k, v in enumerate(SPEEDS):
            cols = read_log(logs[preset, v])
            rows = [i for i, e in enumerate(cols["est_vn_m_s"]) if e and cols["phase"][i] != "search"]
            if not rows:
                continue
            t0 = float(cols["t_s"][rows[0]])
            t = [float(cols["t_s"][i]) - t0 for i in rows]
            colour = f"C{k}"
            ax.plot(t, [float(cols["est_vn_m_s"][i]) for i in rows], color=colour, label=f"{v:.1f} m/s")
            ax.axhline(v, color=colour, ls="--", lw=0.8)
            conv = next((float(cols["t_s"][i]) - t0 for i in rows if cols["est_converged"][i] == "1"), None)
            if conv is not None:
                ax.axvline(conv, color=colour, ls=":", lw=0.8)
        ax.set(
            title=f"{preset} preset",
            xlabel="time since the tag was first seen [s]",
            xlim=(0, 12),
            ylim=(-0.4, 1.4),
        )
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("estimated UGV velocity north [m/s]")
    axes[1].legend(title="UGV speed (dashed: true; dotted: converged)", fontsize=8)
    fig.suptitle("Figure 4: the UGV velocity estimate converging to the true one")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=101)
    p.add_argument("--out", type=Path, default=ROOT / "docs")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor() as pool:
        jobs = {
            (preset, v): pool.submit(trial, v, preset, args.seed, Path(tmp) / f"{preset}_{v}.csv")
            for preset in ("paper", "default")
            for v in SPEEDS
        }
        logs = {key: job.result() for key, job in jobs.items()}
        figure4(logs, args.out / "fig4_estimates.png")
        plot_flight(logs["default", 0.4], args.out / "fig5_landing.png")
    print(f"wrote {args.out / 'fig4_estimates.png'} and {args.out / 'fig5_landing.png'}")


if __name__ == "__main__":
    main()
