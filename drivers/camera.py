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

import enum
import logging
import math
import os
import threading
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import cv2
import numpy as np

from neo_flight.config import CameraConfig
from neo_flight.errors import CameraError
from neo_flight.geometry import camera_intrinsics
from neo_flight.types import CameraIntrinsics, Clock, Frame, MonotonicClock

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
]

log = logging.getLogger(__name__)

#: Image files an `ImageFolderCamera` reads.
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm")
#: The Tello's video port (SDK 2.0).
TELLO_VIDEO_PORT = 11111


class CameraStatus(enum.Enum):
    """Where a camera stands; `read` reports the same through its return value and exceptions."""

    CONNECTING = "connecting"  # live source not producing frames yet (FFmpeg probing, Tello before streamon)
    STREAMING = "streaming"  # the last read gave a frame
    STALE = "stale"  # the last read found no new frame within its timeout
    END_OF_STREAM = "end_of_stream"  # a file or folder has no more frames
    DISCONNECTED = "disconnected"  # a live source stopped and was not (or could not be) reopened
    CLOSED = "closed"


class EndOfStream(CameraError):
    """A file or folder source has no more frames (not an error of the source: the recording ended)."""


class CameraDisconnected(CameraError):
    """A live source stopped delivering frames and could not be reopened."""


@runtime_checkable
class Camera(Protocol):
    """A source of frames."""

    @property
    def intrinsics(self) -> CameraIntrinsics: ...

    @property
    def status(self) -> CameraStatus: ...

    def read(self, timeout: float = 1.0) -> Frame | None: ...

    def close(self) -> None: ...

    def __enter__(self) -> "Camera": ...

    def __exit__(self, *exc: object) -> None: ...


def tello_stream_url(port: int = TELLO_VIDEO_PORT, bind_host: str = "0.0.0.0") -> str:
    """The FFmpeg URL for the Tello's raw H.264 over UDP (large FIFO, overruns survived)."""
    return f"udp://{bind_host}:{int(port)}?overrun_nonfatal=1&fifo_size=5000000"


def _default_intrinsics() -> CameraIntrinsics:
    return camera_intrinsics(CameraConfig())


class _CameraBase:
    """Shared bookkeeping: status, intrinsics scaled to the frames' size, monotonic t and index."""

    def __init__(self, intrinsics: CameraIntrinsics | None, name: str) -> None:
        self._intrinsics = intrinsics if intrinsics is not None else _default_intrinsics()
        self._name = name
        self._status = CameraStatus.CONNECTING
        self._index = -1
        self._last_t = -math.inf
        self._closed = False
        self._t0: float | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def status(self) -> CameraStatus:
        return self._status

    @property
    def name(self) -> str:
        return self._name

    def _make_frame(self, image: np.ndarray, t: float, meta: dict[str, Any] | None = None) -> Frame:
        # Timestamps are forced strictly increasing: a file with repeated or missing PTS, or a clock
        # read twice in the same tick, must never give the filter a zero or negative dt.
        if not t > self._last_t:
            t = math.nextafter(self._last_t, math.inf) if math.isfinite(self._last_t) else 0.0
        self._last_t = t
        self._index += 1
        h, w = image.shape[:2]
        intr = self._intrinsics
        if (intr.width, intr.height) != (w, h):
            intr = intr.scaled_to(w, h)
        self._status = CameraStatus.STREAMING
        return Frame(image=image, t=t, index=self._index, intrinsics=intr, meta=meta or {})

    def _paced(self, media_t: float, clock: Clock | None, timeout: float) -> float:
        """With a clock: wait until media time `media_t` is due on it and return that due time on the clock
        (so frames and the mission share one time base); without one: `media_t` as it is."""
        if clock is None:
            return media_t
        now = clock.now()
        if self._t0 is None:
            self._t0 = now - media_t
        due = self._t0 + media_t
        # A frame not due within the caller's timeout is delivered late rather than lost.
        clock.sleep(min(due - now, timeout))
        return due

    def _check_open(self) -> None:
        if self._closed:
            raise CameraError(f"camera {self._name} is closed; open a new one to read again")

    def close(self) -> None:
        self._closed = True
        self._status = CameraStatus.CLOSED

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._name!r}, status={self._status.value})"


class VideoFileCamera(_CameraBase):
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


class ImageFolderCamera(_CameraBase):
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


class StreamCamera(_CameraBase):
    """A live source (device index, or RTSP / UDP / HTTP URL through OpenCV's FFmpeg backend).

    A reader thread opens the source (retrying while `reconnect`), decodes continuously and keeps only
    the newest frame. `Frame.t` is `clock.now()` when the frame was decoded.
    """

    def __init__(
        self,
        source: int | str,
        *,
        intrinsics: CameraIntrinsics | None = None,
        clock: Clock | None = None,
        open_timeout: float = 10.0,
        read_timeout: float = 5.0,
        reconnect: bool = False,
        reconnect_delay: float = 0.5,
        capture_factory: Callable[[int | str], Any] | None = None,
    ) -> None:
        super().__init__(intrinsics, str(source))
        self._source = source
        self._clock = clock or MonotonicClock()
        self._open_timeout = float(open_timeout)
        self._read_timeout = float(read_timeout)
        self._reconnect = bool(reconnect)
        self._reconnect_delay = float(reconnect_delay)
        self._factory = capture_factory or self._open_capture
        self._cond = threading.Condition()
        self._latest: tuple[np.ndarray, float] | None = None
        self._latest_seq = 0
        self._taken_seq = 0
        self._stop = threading.Event()
        self._ended = False
        self._end_reason = ""
        self.dropped = 0
        self.decoded = 0
        self.reopens = 0
        self._thread = threading.Thread(target=self._run, name=f"camera-{source}", daemon=True)
        self._thread.start()

    def _open_capture(self, source: int | str) -> Any:
        params = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(self._open_timeout * 1000),
            cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self._read_timeout * 1000),
        ]
        # Device indices go to the platform backend (V4L2); URLs and paths to FFmpeg.
        api = cv2.CAP_ANY if isinstance(source, int) else cv2.CAP_FFMPEG
        return cv2.VideoCapture(source, api, params)

    def _run(self) -> None:
        while not self._stop.is_set():
            cap = self._factory(self._source)
            if cap is None or not cap.isOpened():
                if cap is not None:
                    cap.release()
                if not self._finish_or_retry(f"cannot open {self._name}"):
                    return
                continue
            log.info("camera %s opened", self._name)
            while not self._stop.is_set():
                ok, image = cap.read()
                if not ok or image is None:
                    break
                t = self._clock.now()
                with self._cond:
                    if self._latest_seq > self._taken_seq:
                        self.dropped += 1  # overwritten before anyone read it: by design
                    self._latest = (image, t)
                    self._latest_seq += 1
                    self.decoded += 1
                    self._cond.notify_all()
            cap.release()
            if self._stop.is_set():
                return
            if not self._finish_or_retry(f"{self._name} stopped delivering frames"):
                return

    def _finish_or_retry(self, reason: str) -> bool:
        """True to try opening again; False (after marking the end) to stop the reader."""
        if self._reconnect and not self._stop.is_set():
            self.reopens += 1
            log.warning("camera: %s; reopening in %.1f s", reason, self._reconnect_delay)
            self._stop.wait(self._reconnect_delay)
            return not self._stop.is_set()
        with self._cond:
            self._ended = True
            self._end_reason = reason
            self._cond.notify_all()
        return False

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The newest frame not yet returned, waiting up to `timeout` s; None when stale."""
        self._check_open()
        with self._cond:
            got = self._cond.wait_for(
                lambda: self._latest_seq > self._taken_seq or self._ended or self._closed,
                timeout=max(0.0, float(timeout)),
            )
            if self._closed:
                raise CameraError(f"camera {self._name} was closed while reading")
            if self._latest_seq > self._taken_seq and self._latest is not None:
                image, t = self._latest
                self._taken_seq = self._latest_seq
                return self._make_frame(image, t, {"source": self._name})
            if self._ended:
                self._status = CameraStatus.DISCONNECTED
                raise CameraDisconnected(
                    f"camera {self._name}: {self._end_reason}; check the cable / network and the source URL"
                )
            if not got or self._latest_seq == self._taken_seq:
                self._status = CameraStatus.STALE if self.decoded else CameraStatus.CONNECTING
            return None

    def close(self) -> None:
        if self._closed:
            return
        self._stop.set()
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        # The FFmpeg read can block for up to read_timeout; do not hang the caller longer than that.
        self._thread.join(timeout=self._read_timeout + self._open_timeout + 1.0)
        self._status = CameraStatus.CLOSED


class TelloCamera(StreamCamera):
    """The Tello's raw H.264 stream on UDP 11111 (send `streamon` on the link first).

    Decode errors are expected until the first keyframe; the stream is reopened when it stalls,
    because a Tello restarts it on every `streamon`.
    """

    def __init__(
        self,
        port: int = TELLO_VIDEO_PORT,
        bind_host: str = "0.0.0.0",
        *,
        intrinsics: CameraIntrinsics | None = None,
        clock: Clock | None = None,
        open_timeout: float = 10.0,
        read_timeout: float = 3.0,
        reconnect: bool = True,
    ) -> None:
        super().__init__(
            tello_stream_url(port, bind_host),
            intrinsics=intrinsics,
            clock=clock,
            open_timeout=open_timeout,
            read_timeout=read_timeout,
            reconnect=reconnect,
        )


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
