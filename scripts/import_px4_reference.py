"""Copy the columns the simulator's calibration tests need from two recorded PX4 SITL (SIH) runs of
the step-response traces into tests/data/px4_sih, the reference data the repository carries.

    python scripts/import_px4_reference.py SOURCE_DIR

SOURCE_DIR holds run 1's traces (NAME.csv with the velocity, setpoint and truth columns, and
NAME_attitude100hz.csv) and run 2's in SOURCE_DIR/run2.
"""

import csv
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEST = ROOT / "tests" / "data" / "px4_sih"
TRACES = ["vel_step_north_1", "vel_step_north_2", "vel_step_north_3", "vel_step_east_1", "vel_step_down_1",
          "vel_step_up_1", "vel_step_north_15_overlimit", "vel_sine"]  # fmt: skip
MAIN_COLS = ["t_s", "vn", "ve", "vd", "sp_vn", "sp_ve", "sp_vd", "true_vn", "true_ve", "true_vd"]
ATT_COLS = ["t_s", "roll", "pitch"]


def copy(src: Path, dst: Path, cols: list[str]) -> None:
    with src.open() as f_in, dst.open("w", newline="") as f_out:
        reader = csv.DictReader(f_in)
        writer = csv.writer(f_out)
        writer.writerow(cols)
        for row in reader:
            writer.writerow([row[c] for c in cols])


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    source = Path(sys.argv[1])
    for run, src, dst in (("run 1", source, DEST), ("run 2", source / "run2", DEST / "run2")):
        dst.mkdir(parents=True, exist_ok=True)
        for name in TRACES:
            copy(src / f"{name}.csv", dst / f"{name}.csv", MAIN_COLS)
            copy(src / f"{name}_attitude100hz.csv", dst / f"{name}_attitude.csv", ATT_COLS)
        print(f"{run}: copied {len(TRACES)} traces from {src} to {dst}")


if __name__ == "__main__":
    main()
