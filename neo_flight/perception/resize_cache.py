"""One resize per frame and size, shared by the detector, the vest detector and the depth network.

The detector's letterbox and the vest detector both shrink a 1280x720 frame to 640x360 (a
640-input YOLOv8 and the vest's default `max_width_px`). Inside `frame_scope()` (the pipeline
opens one per frame) the first caller's result is reused by the others; outside a scope, or on
another thread, every call resizes afresh, so an image buffer that is later redrawn in place
can never be served stale.
"""
from __future__ import annotations

import contextlib
import threading
from typing import Iterator

import cv2
import numpy as np

__all__ = ["frame_scope", "shared_resize"]

_local = threading.local()


@contextlib.contextmanager
def frame_scope() -> Iterator[None]:
    """Resizes of one frame inside this block are shared (this thread only)."""
    prev = getattr(_local, "entries", None)
    _local.entries = []
    try:
        yield
    finally:
        _local.entries = prev


def shared_resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """cv2.resize(image, size, INTER_LINEAR), reused within a `frame_scope` for the same image and size."""
    entries = getattr(_local, "entries", None)
    if entries is not None:
        for src, sz, out in entries:
            if src is image and sz == size:
                return out
    out = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    if entries is not None:
        entries.append((image, size, out))
    return out
