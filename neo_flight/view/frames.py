"""The annotated camera picture the page shows, as JPEG: drawn in the server's thread, never the mission's.

`CameraView` is what a feed hands the server for one moment: the camera image (or None), the
flight-log-shaped record to draw on it, the cue on screen and a note (e.g. no saved frames).
`JpegCache` encodes each (moment, width, quality) once, however many browsers watch.
"""
from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Mapping

import cv2
import numpy as np

from neo_flight.video import annotate_frame

__all__ = ["CameraView", "JpegCache", "render_jpeg", "draw_fov_band", "NO_FRAMES_NOTE", "NO_IMAGE_NOTE"]

log = logging.getLogger(__name__)

NO_FRAMES_NOTE = "no saved frames: boxes drawn on a blank frame"
NO_IMAGE_NOTE = "no camera image: boxes drawn on a blank frame"
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class CameraView:
    """One moment of the camera panel. `key` identifies it (same key = same picture)."""

    key: Any
    image: np.ndarray | None
    size: tuple[int, int]  # (width, height) of the frame the boxes refer to
    record: Mapping[str, Any] = field(default_factory=dict)
    cue_text: str = ""
    note: str = ""
    #: FoV height band (lo, hi, h' now) in metres at the VIP's distance, when known.
    fov: tuple[float, float, float] | None = None


def draw_fov_band(img: np.ndarray, fov: tuple[float, float, float]) -> None:
    """A gauge at the left edge: the FoV height band [lo, hi] for h' (drone height minus VIP
    height) at the current VIP distance, and where h' is now (green inside, orange outside).

    The band is `neo_flight.geometry.offset_band`: the VIP's head in view and at least the upper
    `visible_fraction` of them above the bottom edge (DESIGN.md, Control).
    """
    lo, hi, h_now = fov
    h, w = img.shape[:2]
    top, bottom = int(0.3 * h), int(0.72 * h)
    x0, x1 = 12, 26
    span_lo, span_hi = min(lo, h_now, hi) - 0.3, max(lo, h_now, hi) + 0.3

    def row(v: float) -> int:
        return int(round(bottom - (v - span_lo) / max(span_hi - span_lo, 1e-6) * (bottom - top)))

    cv2.rectangle(img, (x0, top), (x1, bottom), (90, 90, 90), 1)
    if lo <= hi:
        cv2.rectangle(img, (x0 + 1, row(hi)), (x1 - 1, row(lo)), (60, 160, 60), -1)
    inside = lo <= h_now <= hi
    colour = (60, 220, 60) if inside else (0, 165, 255)
    y = row(h_now)
    cv2.line(img, (x0 - 6, y), (x1 + 6, y), colour, 2, cv2.LINE_AA)
    scale = max(0.35, 0.45 * h / 720)
    for text, org, col in (("FoV band", (x0 - 4, top - 8), (230, 230, 230)), (f"h' {h_now:+.1f} m", (x1 + 10, y + 4), colour)):
        (tw, th), _ = cv2.getTextSize(text, _FONT, scale, 1)
        cv2.rectangle(img, (org[0] - 2, org[1] - th - 3), (org[0] + tw + 2, org[1] + 4), (0, 0, 0), -1)
        cv2.putText(img, text, org, _FONT, scale, col, 1, cv2.LINE_AA)


def _blank(size: tuple[int, int], note: str) -> np.ndarray:
    w, h = max(16, int(size[0])), max(16, int(size[1]))
    img = np.full((h, w, 3), 48, dtype=np.uint8)
    scale = max(0.45, 0.7 * h / 720)
    (tw, _), _ = cv2.getTextSize(note, _FONT, scale, 1)
    cv2.putText(img, note, (max(4, (w - tw) // 2), h // 2), _FONT, scale, (170, 170, 170), 1, cv2.LINE_AA)
    return img


def render_jpeg(view: CameraView, width: int, quality: int) -> bytes:
    """The annotated picture of `view`, `width` px wide, as JPEG bytes."""
    image = view.image
    if image is None:
        image = _blank(view.size, view.note or NO_IMAGE_NOTE)
    if view.record:
        img = annotate_frame(image, view.record, cue_text=view.cue_text)
    else:
        img = np.array(image, dtype=np.uint8, copy=True)
    if view.fov is not None:
        draw_fov_band(img, view.fov)
    h, w = img.shape[:2]
    if width and width < w:
        img = cv2.resize(img, (int(width), max(1, int(round(h * width / w)))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


class JpegCache:
    """Encodes each (key, width, quality) once; keeps the last few."""

    def __init__(self, keep: int = 8) -> None:
        self.keep = int(keep)
        self._items: OrderedDict[tuple, bytes] = OrderedDict()
        self._lock = threading.Lock()
        self.encoded = 0

    def get(self, view: CameraView, width: int, quality: int) -> bytes:
        k = (view.key, int(width), int(quality))
        with self._lock:
            hit = self._items.get(k)
        if hit is not None:
            return hit
        data = render_jpeg(view, width, quality)
        with self._lock:
            self._items[k] = data
            self.encoded += 1
            while len(self._items) > self.keep:
                self._items.popitem(last=False)
        return data
