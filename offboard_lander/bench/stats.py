"""The statistics the benchmark's tables quote, over the trials that have the figure."""

from __future__ import annotations

import math
import statistics


def finite_median(values) -> float:
    """The median of ``values`` without None and NaN (a trial with no such figure); NaN if none."""
    v = [x for x in values if x is not None and not math.isnan(x)]
    return statistics.median(v) if v else math.nan
