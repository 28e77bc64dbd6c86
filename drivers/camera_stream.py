"""Live sources: a device index or URL (OpenCV FFmpeg) read by a thread keeping the newest frame, and the
Tello's H.264 stream."""
from __future__ import annotations

import logging
import threading
from typing import Any, Callable

import cv2
import numpy as np

from neo_flight.errors import CameraError
from neo_flight.types import CameraIntrinsics, Clock, Frame, MonotonicClock

from drivers.camera_base import CameraBase, CameraDisconnected, CameraStatus

__all__ = ["StreamCamera", "TelloCamera", "tello_stream_url", "TELLO_VIDEO_PORT"]

log = logging.getLogger("drivers.camera")

#: The Tello's video port (SDK 2.0).
TELLO_VIDEO_PORT = 11111


def tello_stream_url(port: int = TELLO_VIDEO_PORT, bind_host: str = "0.0.0.0") -> str:
    """The FFmpeg URL for the Tello's raw H.264 over UDP (large FIFO, overruns survived)."""
    return f"udp://{bind_host}:{int(port)}?overrun_nonfatal=1&fifo_size=5000000"



class StreamCamera(CameraBase):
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

