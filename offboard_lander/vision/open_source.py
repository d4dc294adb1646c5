"""Choose the frame source for a camera specification (URL, folder, device, file, pipeline)."""

from __future__ import annotations

from pathlib import Path

from ..errors import FrameSourceError
from .capture_source import CaptureSource
from .frames import FrameSource
from .mjpeg_source import MjpegHttpSource
from .replay_source import FolderReplaySource


def open_frame_source(spec: str, latency_s: float = 0.0, fps: float = 30.0) -> FrameSource:
    """A source for ``spec``:

    - ``http(s)://...``: an MJPEG stream (the simulator's, or any IP camera's multipart stream);
    - a folder: replay of recorded frames (``record_frames`` writes them);
    - anything else ``cv2.VideoCapture`` opens: a device index (``0``), ``/dev/video0``, a video
      file, ``rtsp://``/``udp://`` URLs, or a GStreamer pipeline (containing ``!``).
    """
    spec = spec.strip()
    if not spec:
        raise FrameSourceError("empty camera specification")
    if spec.startswith(("http://", "https://")):
        return MjpegHttpSource(spec, latency_s=latency_s)
    path = Path(spec)
    if path.is_dir():
        return FolderReplaySource(path, fps=fps)
    target: str | int = int(spec) if spec.isdigit() else spec
    if isinstance(target, str) and "://" not in target and "!" not in target and not path.exists():
        raise FrameSourceError(f"camera {spec!r}: no such file, folder or device")
    return CaptureSource(target, latency_s=latency_s)
