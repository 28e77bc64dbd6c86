"""Camera vocabulary: the `Camera` protocol, its status and errors, and the base every source builds on.

Part of `drivers.camera` (which re-exports every name): see its docstring for the read contract.
"""
from __future__ import annotations

import enum
import logging
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np

from neo_flight.config import CameraConfig
from neo_flight.errors import CameraError
from neo_flight.geometry import camera_intrinsics
from neo_flight.types import CameraIntrinsics, Clock, Frame

__all__ = ["Camera", "CameraStatus", "CameraDisconnected", "EndOfStream", "CameraBase"]

log = logging.getLogger("drivers.camera")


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


def _default_intrinsics() -> CameraIntrinsics:
    return camera_intrinsics(CameraConfig())


class CameraBase:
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

