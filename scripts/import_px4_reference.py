"""Copy the columns the simulator's calibration tests need, from both recorded runs in
../shared/reference/px4-sih into tests/data/px4_sih (so the repository carries its own reference data).

    python scripts/import_px4_reference.py [SOURCE_DIR]
"""

import csv
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "reference" / "px4-sih"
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
    for run, src, dst in (("run 1", SOURCE, DEST), ("run 2", SOURCE / "run2", DEST / "run2")):
        dst.mkdir(parents=True, exist_ok=True)
        for name in TRACES:
            copy(src / f"{name}.csv", dst / f"{name}.csv", MAIN_COLS)
            copy(src / f"{name}_attitude100hz.csv", dst / f"{name}_attitude.csv", ATT_COLS)
        print(f"{run}: copied {len(TRACES)} traces from {src} to {dst}")


if __name__ == "__main__":
    main()
