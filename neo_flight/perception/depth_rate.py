"""The depth network at its own rate: every frame, at most every `interval_s`, or in its own thread.

On a small CPU a depth network (PyDNet ~100 ms at 640x192 on 2 cores) is slower than the
detector, and the VIP's estimate must not wait for it. `DepthSchedule.get(frame)` returns the
depth map to use for this frame and the capture time of the frame it was computed on, so that
every estimate that uses it can carry its age (frame.t - map time):

- inline, `interval_s` = 0: the network runs on every frame (deterministic; lockstep runs);
- inline, `interval_s` > 0: it runs when the last map is at least that old, else the last map
  is reused (still deterministic for a given frame sequence);
- `threaded`: a daemon thread runs the network on the newest frame handed to it, as fast as it
  can; `get` hands the frame over and returns the newest finished map without waiting (None
  until the first one is done).
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Any

from neo_flight.errors import NeoFlightError
from neo_flight.types import DepthMap

__all__ = ["DepthSchedule"]

log = logging.getLogger(__name__)


class DepthSchedule:
    """When the depth network runs, and which map a frame gets (see module doc)."""

    def __init__(self, model: Any, interval_s: float = 0.0, threaded: bool = False) -> None:
        self.model, self.interval_s, self.threaded = model, float(interval_s), bool(threaded)
        self._map: DepthMap | None = None
        self._map_t: float | None = None
        self._lock = threading.Condition()
        self._pending: Any = None
        self._thread: threading.Thread | None = None
        self._closed = False
        #: Seconds the last inline run took (0 when the map was reused or made by the thread).
        self.last_run_s = 0.0
        self.runs = 0
        self.errors = 0

    def _due(self, t: float) -> bool:
        if self._map is None or self._map_t is None or self.interval_s <= 0:
            return True
        return t - self._map_t >= self.interval_s - 1e-9 or t < self._map_t

    def get(self, frame: Any) -> tuple[DepthMap | None, float | None]:
        """(map, capture time of its frame) for this frame; the network may run on it (inline)."""
        self.last_run_s = 0.0
        if self.threaded:
            return self._handover(frame)
        if self._due(frame.t):
            t0 = time.perf_counter()
            try:
                self._map, self._map_t = self.model.infer(frame), float(frame.t)
                self.runs += 1
            finally:
                self.last_run_s = time.perf_counter() - t0
        return self._map, self._map_t

    # ------------------------------------------------------------------ thread
    def _handover(self, frame: Any) -> tuple[DepthMap | None, float | None]:
        with self._lock:
            if self._closed:
                return self._map, self._map_t
            if self._map_t is None or self._due(frame.t):
                self._pending = frame
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="depth", daemon=True)
                self._thread.start()
            self._lock.notify()
            return self._map, self._map_t

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._lock.wait()
                if self._closed:
                    return
                frame, self._pending = self._pending, None
            try:
                dm = self.model.infer(frame)
            except (NeoFlightError, ValueError, RuntimeError) as exc:  # the thread outlives one bad frame
                self.errors += 1
                log.warning("depth network failed on frame %s: %s", getattr(frame, "index", "?"), exc)
                continue
            with self._lock:
                if self._map_t is None or frame.t >= self._map_t:
                    self._map, self._map_t = dm, float(frame.t)
                self.runs += 1

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
