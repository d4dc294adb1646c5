"""Draw the simulator's responses over real PX4 SITL's (both recorded runs): docs/px4_reference.png.

python scripts/plot_px4_reference.py [-o docs/px4_reference.png]
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim_autopilot.reference_replay import load_reference, replay

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "px4_sih"
PANELS = [
    ("vel_step_north_1", 0, 1.0, "north velocity step, 1 m/s"),
    ("vel_step_north_3", 0, 1.0, "north velocity step, 3 m/s"),
    ("vel_step_up_1", 2, -1.0, "up velocity step, 1 m/s"),
    ("vel_sine", 0, 1.0, "north velocity sine, 1 m/s at 0.25 Hz"),
]


def tilt_deg(trace) -> np.ndarray:
    return np.degrees(np.arccos(np.cos(trace.roll) * np.cos(trace.pitch)))


def main(out: Path) -> None:
    fig, axes = plt.subplots(2, len(PANELS), figsize=(16, 6.5), sharex="col")
    for col, (name, axis, sign, title) in enumerate(PANELS):
        run1, run2 = load_reference(DATA, name), load_reference(DATA / "run2", name)
        sim = replay(run1)
        ax = axes[0, col]
        ax.plot(run1.t_s, sign * run1.cmd[:, axis], "k--", lw=1, label="setpoint")
        ax.plot(run1.t_s, sign * run1.vel[:, axis], color="tab:blue", lw=1.2, label="PX4 SITL run 1 (EKF)")
        ax.plot(run2.t_s, sign * run2.vel[:, axis], color="tab:cyan", lw=1.0, label="PX4 SITL run 2 (EKF)")
        ax.plot(sim.t_s, sign * sim.vel[:, axis], color="tab:red", lw=1.5, label="simulator")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("velocity [m/s]" if col == 0 else "")
        ax.grid(alpha=0.3)
        ax2 = axes[1, col]
        ax2.plot(run1.att_t_s, tilt_deg(run1), color="tab:blue", lw=1.0)
        ax2.plot(run2.att_t_s, tilt_deg(run2), color="tab:cyan", lw=0.8)
        ax2.plot(sim.att_t_s, tilt_deg(sim), color="tab:red", lw=1.2)
        ax2.set_xlabel("time from the step [s]")
        ax2.set_ylabel("tilt [deg]" if col == 0 else "")
        ax2.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle("sim_autopilot (sih-quadx) against real PX4 SITL (SIH), flying the same offboard setpoints")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--out", type=Path, default=ROOT / "docs" / "px4_reference.png")
    main(p.parse_args().out)
