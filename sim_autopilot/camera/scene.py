"""What the downward camera sees, prepared once: the UGV's deck with its markers, and the ground.

The deck texture is drawn at DECK_PX_PER_M with a mipmap pyramid, so a marker seen from 10 m is
rendered from a texture of about its on-screen size (no aliasing) and one seen from 0.15 m from
the full-resolution level. The deck's texture axes: columns to the UGV's right, rows to its back
(the image's "up" is the UGV's forward).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import SimError
from ..world_file import MarkerSpec, UgvShapeSpec

DECK_PX_PER_M = 2000.0
DECK_GREY = 70
GROUND_PX_PER_M = 60.0
GROUND_SIZE_PX = 1024  # periodic, so a small tile does (about 17 m at 60 px/m)


def aruco_dictionary(name: str):
    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int):
        raise SimError(f"unknown ArUco dictionary {name!r} (for example DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(code)


def _marker_cells(dictionary) -> int:
    return dictionary.markerSize + 2  # data bits plus the black border


@dataclass(frozen=True)
class DeckTexture:
    levels: tuple[np.ndarray, ...]  # level k is 2^-k of DECK_PX_PER_M
    length_m: float
    width_m: float

    def level_for(self, px_per_m_on_screen: float) -> tuple[np.ndarray, float]:
        """The coarsest level still finer than the screen; returns (image, its px per m)."""
        k = 0
        while k + 1 < len(self.levels) and DECK_PX_PER_M / 2 ** (k + 1) >= 1.5 * px_per_m_on_screen:
            k += 1
        return self.levels[k], DECK_PX_PER_M / 2**k


def make_deck(shape: UgvShapeSpec, marker: MarkerSpec) -> DeckTexture:
    """The top plate: grey, a white square (marker + border), the marker, and the nested marker."""
    return _plate(shape.length_m, shape.width_m, marker, DECK_GREY)


def make_pad(marker: MarkerSpec) -> DeckTexture:
    """A marker lying on the ground: the white square (marker + border) alone."""
    side_m = marker.size_m + 2 * marker.border_m
    return _plate(side_m, side_m, marker, 255)


def _plate(length_m: float, width_m: float, marker: MarkerSpec, grey: int) -> DeckTexture:
    ppm = DECK_PX_PER_M
    h, w = round(length_m * ppm), round(width_m * ppm)
    img = np.full((h, w), grey, np.uint8)
    d = aruco_dictionary(marker.dictionary)
    cy = h / 2 - marker.offset_forward_m * ppm
    cx = w / 2 + marker.offset_right_m * ppm

    def paste(patch: np.ndarray, centre_x: float, centre_y: float) -> None:
        s = patch.shape[0]
        y0, x0 = round(centre_y - s / 2), round(centre_x - s / 2)
        img[y0 : y0 + s, x0 : x0 + s] = patch

    outer = round((marker.size_m + 2 * marker.border_m) * ppm)
    paste(np.full((outer, outer), 255, np.uint8), cx, cy)
    size = round(marker.size_m * ppm)
    big = cv2.aruco.generateImageMarker(d, marker.id, size)
    if marker.nested is not None:
        cells = _marker_cells(d)
        centre = big[
            size // 2 - size // cells : size // 2 + size // cells,
            size // 2 - size // cells : size // 2 + size // cells,
        ]
        if centre.min() < 255:
            raise SimError(
                f"marker {marker.id} has no white centre for a nested marker; "
                "use one that does (16 or 45 in DICT_4X4_50)"
            )
        small = round(marker.nested.size_m * ppm)
        inner = cv2.aruco.generateImageMarker(d, marker.nested.id, small)
        big[
            size // 2 - small // 2 : size // 2 - small // 2 + small,
            size // 2 - small // 2 : size // 2 - small // 2 + small,
        ] = inner
    paste(big, cx, cy)
    levels = [img]
    while min(levels[-1].shape) > 16:
        levels.append(cv2.pyrDown(levels[-1]))
    return DeckTexture(tuple(levels), length_m, width_m)


def make_ground(rng: np.random.Generator) -> np.ndarray:
    """One period of a grass-and-gravel-like texture: filtered in the frequency domain, so it tiles
    with no seam."""
    n = GROUND_SIZE_PX
    white = rng.standard_normal((n, n), dtype=np.float32)
    spectrum = cv2.multiply(cv2.dft(white, flags=cv2.DFT_COMPLEX_OUTPUT), _ground_filter(n))
    tex = cv2.idft(spectrum, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
    mean, std = (float(v[0, 0]) for v in cv2.meanStdDev(tex))
    grey = cv2.convertScaleAbs(tex, alpha=32 / std, beta=128 - 32 * mean / std)  # 128 + 32 z, rounded
    return cv2.max(cv2.min(grey, 220), 30)


@functools.cache
def _ground_filter(n: int) -> np.ndarray:
    """Soft blobs plus some fine grain (the shape of the ground's spatial spectrum), (n, n, 2):
    the same gain on the real and the imaginary part."""
    f = np.fft.fftfreq(n)
    radius = np.hypot(f[:, None], f[None, :])
    gain = np.exp(-((radius / 0.02) ** 2)) + 0.15 * (radius < 0.25)
    return np.repeat(gain.astype(np.float32)[:, :, None], 2, axis=2)
