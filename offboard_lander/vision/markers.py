"""The markers the lander knows: ArUco dictionary, physical size per id, and which one nests in which."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2

from ..errors import VisionError


@dataclass(frozen=True)
class MarkerTable:
    """Default: the simulator's deck, DICT_4X4_50 id 16 (0.4 m) with id 3 (0.06 m) at its centre."""

    dictionary: str = "DICT_4X4_50"
    sizes_m: dict[int, float] = field(default_factory=lambda: {16: 0.4, 3: 0.06})
    nested_in: dict[int, int] = field(default_factory=lambda: {3: 16})  # small id -> the id it sits in

    def __post_init__(self) -> None:
        if not isinstance(getattr(cv2.aruco, self.dictionary, None), int):
            raise VisionError(f"unknown ArUco dictionary {self.dictionary!r} (for example DICT_4X4_50)")
        if not self.sizes_m or any(s <= 0 for s in self.sizes_m.values()):
            raise VisionError("marker sizes must be positive, in metres")
        for small, big in self.nested_in.items():
            if small not in self.sizes_m or big not in self.sizes_m:
                raise VisionError(f"nested markers {small} in {big}: both need a size")

    def aruco_dictionary(self):
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
