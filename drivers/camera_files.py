"""File sources: a video file and a folder of images, every frame in order with its media time."""
from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Sequence

import cv2

from neo_flight.errors import CameraError
from neo_flight.types import CameraIntrinsics, Clock, Frame, MonotonicClock

from drivers.camera_base import CameraBase, CameraStatus, EndOfStream

__all__ = ["VideoFileCamera", "ImageFolderCamera", "IMAGE_EXTENSIONS"]

log = logging.getLogger("drivers.camera")

#: Image files an `ImageFolderCamera` reads.
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm")



class VideoFileCamera(CameraBase):
    """Every frame of a video file in order; `Frame.t` is the file's media time in seconds.

    With `realtime=True` a read waits until the frame's media time has come on `clock`
    (replaying at recorded speed) and `Frame.t` is that moment on `clock`, the time base the mission
    predicts its track on; by default frames come as fast as they are read.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        intrinsics: CameraIntrinsics | None = None,
        realtime: bool = False,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(intrinsics, str(path))
        p = Path(path)
        if not p.is_file():
            raise CameraError(f"video file {p} does not exist; check camera.source")
        self._cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"OpenCV cannot open video file {p}: is it a video its FFmpeg decodes?")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if math.isfinite(fps) and fps > 0 else 30.0
        self._realtime = realtime
        self._clock = clock or MonotonicClock()
        self._status = CameraStatus.STREAMING

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The next frame; raises `EndOfStream` after the last one."""
        self._check_open()
        if self._status is CameraStatus.END_OF_STREAM:
            raise EndOfStream(f"video file {self._name} ended after {self._index + 1} frames")
        ok, image = self._cap.read()
        if not ok or image is None:
            self._status = CameraStatus.END_OF_STREAM
            raise EndOfStream(f"video file {self._name} ended after {self._index + 1} frames")
        pos_ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
        # OpenCV reports the position after the read on some builds: fall back to index / fps
        # when the media time is absent or not advancing.
        t = pos_ms / 1000.0 if math.isfinite(pos_ms) and pos_ms >= 0 else (self._index + 1) / self.fps
        t = self._paced(t, self._clock if self._realtime else None, timeout)
        return self._make_frame(image, t, {"source": self._name})

    def close(self) -> None:
        if not self._closed:
            self._cap.release()
        super().close()


def _read_timestamps(path: Path, names: Sequence[str]) -> list[float]:
    """Timestamps for a folder: one number per line (sorted order) or `name number` pairs."""
    rows: list[list[str]] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        rows.append(line.replace(",", " ").split())
    if not rows:
        raise CameraError(f"timestamp file {path} is empty")
    try:
        if all(len(r) == 1 for r in rows):
            times = [float(r[0]) for r in rows]
        else:
            by_name = {Path(r[0]).name: float(r[1]) for r in rows if len(r) >= 2}
            missing = [n for n in names if n not in by_name]
            if missing:
                raise CameraError(
                    f"timestamp file {path} has no time for {len(missing)} image(s), e.g. {missing[0]}"
                )
            times = [by_name[n] for n in names]
    except ValueError as exc:
        raise CameraError(f"timestamp file {path} has a value that is not a number: {exc}") from exc
    if len(times) < len(names):
        raise CameraError(f"timestamp file {path} has {len(times)} times for {len(names)} images")
    times = times[: len(names)]
    if any(not math.isfinite(t) for t in times) or any(b <= a for a, b in zip(times, times[1:])):
        raise CameraError(f"timestamp file {path} must hold finite, strictly increasing times")
    return times


class ImageFolderCamera(CameraBase):
    """The images of a folder in name order; times from a timestamp file or from `fps`.

    With a `clock`, images come at their times on that clock (as `VideoFileCamera(realtime=True)`).
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        *,
        fps: float = 30.0,
        timestamps: str | os.PathLike[str] | None = None,
        intrinsics: CameraIntrinsics | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(intrinsics, str(folder))
        d = Path(folder)
        if not d.is_dir():
            raise CameraError(f"image folder {d} does not exist")
        self._files = sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file())
        if not self._files:
            raise CameraError(f"image folder {d} holds no images ({', '.join(IMAGE_EXTENSIONS)})")
        if timestamps is None:
            for candidate in ("timestamps.txt", "times.txt"):
                if (d / candidate).is_file():
                    timestamps = d / candidate
                    break
        if timestamps is not None:
            self._times = _read_timestamps(Path(timestamps), [p.name for p in self._files])
        else:
            if not (math.isfinite(fps) and fps > 0):
                raise CameraError(f"image folder fps must be positive, got {fps}")
            self._times = [i / fps for i in range(len(self._files))]
        self._next = 0
        self._clock = clock
        #: Files that could not be decoded and were skipped.
        self.skipped = 0
        self._status = CameraStatus.STREAMING

    def __len__(self) -> int:
        return len(self._files)

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The next image; unreadable files are skipped (counted in `skipped`); `EndOfStream` at the end."""
        self._check_open()
        while self._next < len(self._files):
            i = self._next
            self._next += 1
            image = cv2.imread(str(self._files[i]), cv2.IMREAD_COLOR)
            if image is None:
                self.skipped += 1
                log.warning("image %s cannot be decoded: skipped", self._files[i])
                continue
            t = self._paced(self._times[i], self._clock, timeout)
            return self._make_frame(image, t, {"source": str(self._files[i])})
        self._status = CameraStatus.END_OF_STREAM
        raise EndOfStream(f"image folder {self._name} ended after {len(self._files)} images")

