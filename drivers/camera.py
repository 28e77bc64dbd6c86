"""Camera drivers: video file, device index / URL (OpenCV FFmpeg), image folder, Tello H.264 stream.

Every camera gives `Frame`s with strictly increasing timestamps and indices through
`read(timeout)`. The three ways a read can fail are reported distinctly:

- stale: no new frame within `timeout` -> `read` returns None and `status` is STALE;
- end of file (file and folder sources) -> `EndOfStream`;
- disconnect (a live source that stopped and, if asked to, could not be reopened) -> `CameraDisconnected`.

Live sources run a reader thread that keeps only the newest frame, so a slow consumer never sees
old video; the number of frames it overwrote is `dropped`. File sources hand out every frame in order
(replay and evaluation want them all) with the file's own media time as `Frame.t`.
"""
from __future__ import annotations

import logging
from pathlib import Path

from drivers.camera_base import Camera, CameraBase, CameraDisconnected, CameraStatus, EndOfStream
from drivers.camera_files import IMAGE_EXTENSIONS, ImageFolderCamera, VideoFileCamera
from drivers.camera_stream import TELLO_VIDEO_PORT, StreamCamera, TelloCamera, tello_stream_url
from neo_flight.config import CameraConfig
from neo_flight.errors import CameraError
from neo_flight.geometry import camera_intrinsics
from neo_flight.types import Clock

__all__ = [
    "Camera",
    "CameraStatus",
    "CameraDisconnected",
    "EndOfStream",
    "VideoFileCamera",
    "StreamCamera",
    "ImageFolderCamera",
    "TelloCamera",
    "open_camera",
    "tello_stream_url",
    "IMAGE_EXTENSIONS",
    "TELLO_VIDEO_PORT",
    "CameraBase",
]

log = logging.getLogger(__name__)


def open_camera(config: CameraConfig | None = None, *, clock: Clock | None = None) -> Camera:
    """The camera `config.source` names: "tello", a device index, a URL, an image folder or a video file."""
    config = config or CameraConfig()
    intr = camera_intrinsics(config)
    src = str(config.source).strip()
    if src.lower() == "tello":
        return TelloCamera(intrinsics=intr, clock=clock)
    if src.lower().startswith("tello:"):
        return TelloCamera(int(src.split(":", 1)[1]), intrinsics=intr, clock=clock)
    if src.isdigit():
        return StreamCamera(int(src), intrinsics=intr, clock=clock)
    if "://" in src:
        return StreamCamera(src, intrinsics=intr, clock=clock, reconnect=False)
    path = Path(src).expanduser()
    # With a clock (a flight), recorded footage plays at its recorded speed on the mission's clock, so frame
    # times and command times share one time base; without one (perceive, eval) as fast as it decodes.
    if path.is_dir():
        return ImageFolderCamera(path, fps=config.fps, intrinsics=intr, clock=clock)
    if path.is_file():
        return VideoFileCamera(path, intrinsics=intr, realtime=clock is not None, clock=clock)
    raise CameraError(
        f"camera.source {src!r} is neither 'tello', a device index, a URL, an image folder nor a video file"
    )
