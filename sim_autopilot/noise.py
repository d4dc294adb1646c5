"""Standard normal draws for the per-tick noise processes, taken from the generator in batches.

One numpy call per tick costs more than the arithmetic it feeds; a batch of rows is the same stream
as one draw per tick (numpy's Generator fills arrays in order), so the seeded results do not change.
"""

from __future__ import annotations

import numpy as np

BATCH_ROWS = 256


class Normals:
    def __init__(self, rng: np.random.Generator, width: int):
        self._rng = rng
        self._width = width
        self._rows: list[list[float]] = []

    def next(self) -> list[float]:
        """The next ``width`` standard normal draws."""
        if not self._rows:
            self._rows = self._rng.normal(0.0, 1.0, (BATCH_ROWS, self._width)).tolist()[::-1]
        return self._rows.pop()
