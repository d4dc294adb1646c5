"""Print the simulator's step and sine responses beside real PX4 SITL (SIH), as a markdown table.

    python scripts/compare_px4_reference.py [DATA_DIR]

Both columns come from the same metric code (sim_autopilot.step_metrics): the reference from
its recorded LOCAL_POSITION_NED / ATTITUDE, the simulator from a lockstep replay of the very
setpoints the reference flight sent.
"""

import sys
import time
from pathlib import Path

from sim_autopilot.reference_replay import compare_all

DATA = (
    Path(sys.argv[1])
    if len(sys.argv) > 1
    else Path(__file__).resolve().parents[1] / "tests" / "data" / "px4_sih"
)


def main() -> None:
    t0 = time.perf_counter()
    rows = compare_all(DATA)
    print("| trace | metric | PX4 run 1 | PX4 run 2 | simulator | vs mean of runs |")
    print("|---|---|---|---|---|---|")
    for c in rows:
        cells = (
            c.trace,
            c.metric,
            f"{c.run1:.3f}",
            f"{c.run2:.3f}",
            f"{c.sim:.3f}",
            f"{100 * c.relative_error:+.0f} %",
        )
        print("| " + " | ".join(cells) + " |")
    print(
        f"\n(replayed {len({c.trace for c in rows})} traces in lockstep in {time.perf_counter() - t0:.1f} s)"
    )


if __name__ == "__main__":
    main()
