"""Replay recorded frames from a folder, and record frames into one.

A recording is a folder of images named ``<seq>_<capture time s>.png`` (``record_frames`` writes
them); images named otherwise are replayed in name order at ``fps``. Every ``open`` replays the
folder from its first image again.
"""

from __future__ import annotations

import asyncio
import re
from collections.abc import Iterable
from pathlib import Path

import cv2

from ..errors import FrameDecodeError, FrameSourceError
from .frames import Frame, FrameSource, TimeBase

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
NAME = re.compile(r"^(\d+)_(-?\d+(?:\.\d+)?)$")


class FolderReplaySource(FrameSource):
    def __init__(self, folder: Path, fps: float = 30.0):
        self.folder = Path(folder)
        self.name = str(folder)
        self.fps = fps
        self._files: list[Path] | None = None  # None: not open
        self._index = 0

    async def open(self) -> None:
        if self._files is not None:
            raise FrameSourceError(f"{self.folder}: already open (close it first)")
        if not self.folder.is_dir():
            raise FrameSourceError(f"{self.folder}: not a folder")
        files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FrameSourceError(f"{self.folder}: no images to replay")
        self._files, self._index = files, 0

    async def read(self, timeout_s: float = 1.0) -> Frame:
        if self._files is None:
            raise FrameSourceError(f"{self.folder}: not open (open it before reading)")
        if self._index >= len(self._files):
            raise FrameSourceError(f"{self.folder}: the recording ended after {len(self._files)} frames")
        path = self._files[self._index]
        self._index += 1
        image = await asyncio.to_thread(cv2.imread, str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise FrameDecodeError(f"{path}: not a decodable image")
        m = NAME.match(path.stem)
        if m:
            return Frame(int(m.group(1)), float(m.group(2)), image, TimeBase.VEHICLE)
        return Frame(self._index, (self._index - 1) / self.fps, image, TimeBase.VEHICLE)

    async def close(self) -> None:
        self._files = None


def record_frames(frames: Iterable[Frame], folder: Path) -> int:
    """Write frames as a replayable recording; returns how many were written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = 0
    for f in frames:
        cv2.imwrite(str(folder / f"{f.seq:06d}_{f.capture_time_s:.6f}.png"), f.image)
        n += 1
    return n
