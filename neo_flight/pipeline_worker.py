"""The perception worker thread: `submit(frame)` + `latest()` run `process` off the control loop.

The newest pending frame wins; a replaced frame is counted in `dropped_frames`. Mixed into
`neo_flight.pipeline.Perception` (which provides `process` and the depth schedule's `close`).
"""
from __future__ import annotations

import logging
import threading
from typing import Any

from neo_flight.errors import InvalidInputError
from neo_flight.types import Frame, SceneEstimate

__all__ = ["PerceptionWorker"]

log = logging.getLogger("neo_flight.pipeline")


class PerceptionWorker:
    """Worker-thread half of `Perception` (see module doc)."""

    def _init_worker(self) -> None:
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._pending: Frame | None = None
        self._latest: SceneEstimate | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self.dropped_frames = 0
        self.worker_errors = 0

    def process(self, frame: Frame) -> SceneEstimate:  # pragma: no cover - provided by Perception
        raise NotImplementedError

    # ------------------------------------------------------------------ worker
    def submit(self, frame: Frame) -> None:
        """Queue a frame for the worker; a frame still waiting is replaced and counted as dropped."""
        with self._cond:
            if self._closed:
                raise InvalidInputError("Perception is closed: create a new one")
            if self._pending is not None:
                self.dropped_frames += 1
            self._pending = frame
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="perception", daemon=True)
                self._thread.start()
            self._cond.notify()

    def latest(self) -> SceneEstimate | None:
        """The newest finished estimate (never older than one returned before), or None."""
        with self._lock:
            return self._latest

    def _work(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                frame, self._pending = self._pending, None
            try:
                scene = self.process(frame)
            except Exception:  # the worker must outlive one bad frame
                self.worker_errors += 1
                log.exception("perception worker failed on frame %s", getattr(frame, "index", "?"))
                continue
            with self._lock:
                old = self._latest
                if old is None or (scene.t, scene.frame_index) >= (old.t, old.frame_index):
                    self._latest = scene

    def close(self) -> None:
        """Stop the worker and the depth thread, if any (idempotent)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        schedule = getattr(self, "depth_schedule", None)
        if schedule is not None:
            schedule.close()

    def __enter__(self) -> "Any":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
