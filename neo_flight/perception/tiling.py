"""Tiled detection: the whole frame every frame, plus overlapping tiles for small, distant objects.

A detector with a 416 px input sees a 1242x375 KITTI frame at a third of its size: a 60 px
person becomes 20 px, below what YOLOX-nano or FastestDet find reliably. Tiles of about the
network's input size see them at full size. The whole frame still runs on every frame (the
VIP, near and large, and objects bigger than a tile are found there); the tiles run at most
every `interval_s` (0 = every frame) so that on a small CPU they serve the obstacles at their
own, lower rate.

Merging: a tile's detection that touches an inner tile border is cut by the tile and dropped
(the neighbouring tile, which overlaps, or the whole frame sees the object whole); the rest and
the whole-frame detections go through class-aware NMS, then a box lying mostly (>= 80 %) inside
a better-scored box of the same class is dropped as a fragment of it.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from neo_flight.errors import ModelError
from neo_flight.perception.letterbox import as_bgr_image
from neo_flight.perception.yolo import nms
from neo_flight.types import Box, Detection

__all__ = ["TiledDetector", "tile_grid"]

_EDGE_PX = 2.0
_CONTAINED = 0.8


def _starts(length: int, tile: int, overlap: float) -> list[int]:
    if length <= tile:
        return [0]
    n = math.ceil((length - tile) / (tile * (1.0 - overlap))) + 1
    return [int(round(v)) for v in np.linspace(0, length - tile, n)]


def tile_grid(width: int, height: int, tile_px: int, overlap: float) -> list[tuple[int, int, int, int]]:
    """(x1, y1, x2, y2) of overlapping tiles of side `tile_px` (clipped to the frame) covering it."""
    tw, th = min(tile_px, width), min(tile_px, height)
    return [(x, y, x + tw, y + th) for y in _starts(height, th, overlap) for x in _starts(width, tw, overlap)]


def _cut(b: Box, tile: tuple[int, int, int, int], w: int, h: int) -> bool:
    """Whether the box touches a tile border that is not a frame border."""
    x1, y1, x2, y2 = tile
    return ((x1 > 0 and b.x1 <= x1 + _EDGE_PX) or (y1 > 0 and b.y1 <= y1 + _EDGE_PX)
            or (x2 < w and b.x2 >= x2 - _EDGE_PX) or (y2 < h and b.y2 >= y2 - _EDGE_PX))


def _drop_fragments(dets: list[Detection]) -> list[Detection]:
    kept: list[Detection] = []
    for d in sorted(dets, key=lambda d: -d.score):
        frag = False
        for k in kept:
            if k.class_name != d.class_name:
                continue
            b, o = d.box, k.box
            ix = max(0.0, min(b.x2, o.x2) - max(b.x1, o.x1))
            iy = max(0.0, min(b.y2, o.y2) - max(b.y1, o.y1))
            if ix * iy >= _CONTAINED * b.area:
                frag = True
                break
        if not frag:
            kept.append(d)
    return kept


class TiledDetector:
    """Wraps a detector (`detect(image) -> list[Detection]`): whole frame + tiles, merged."""

    def __init__(self, detector: Any, tile_px: int, overlap: float = 0.25, interval_s: float = 0.0,
                 iou: float | None = None) -> None:
        if tile_px < 32:
            raise ModelError(f"tile side must be >= 32 px, got {tile_px}")
        if not 0.0 <= overlap < 0.9:
            raise ModelError(f"tile overlap must be in [0, 0.9), got {overlap}")
        self.detector, self.tile_px, self.overlap = detector, int(tile_px), float(overlap)
        self.interval_s = float(interval_s)
        self.iou = float(iou if iou is not None else getattr(detector, "iou", 0.45))
        self._last_tiles_t: float | None = None
        self.last_timings: dict[str, float] = {}
        #: Whether the last detect() ran the tiles.
        self.tiled_last = False

    def __getattr__(self, name: str) -> Any:  # path, layout, names, ... of the wrapped detector
        return getattr(self.__dict__["detector"], name)

    def _due(self, t: float | None) -> bool:
        if t is None or self.interval_s <= 0 or self._last_tiles_t is None:
            return True
        return t - self._last_tiles_t >= self.interval_s - 1e-9 or t < self._last_tiles_t

    def _add(self, timings: dict[str, float]) -> None:
        for k, v in getattr(self.detector, "last_timings", {}).items():
            timings[k] = timings.get(k, 0.0) + v

    def detect(self, frame: Any) -> list[Detection]:
        """Whole-frame detections, plus the tiles' when due; best first, in frame pixels."""
        image = as_bgr_image(frame)
        t = getattr(frame, "t", None)
        timings: dict[str, float] = {}
        dets = list(self.detector.detect(image))
        self._add(timings)
        self.tiled_last = self._due(t)
        if not self.tiled_last:
            self.last_timings = timings
            return dets
        t0 = time.perf_counter()
        h, w = image.shape[:2]
        tiles = tile_grid(w, h, self.tile_px, self.overlap)
        for tile in tiles if len(tiles) > 1 else []:
            x1, y1, x2, y2 = tile
            for d in self.detector.detect(image[y1:y2, x1:x2]):
                b = Box(d.box.x1 + x1, d.box.y1 + y1, d.box.x2 + x1, d.box.y2 + y1)
                if not _cut(b, tile, w, h):
                    dets.append(replace(d, box=b))
            self._add(timings)
        self._last_tiles_t = t
        if dets:
            xyxy = np.array([d.box.as_tuple() for d in dets], float)
            scores = np.array([d.score for d in dets], float)
            names = sorted({d.class_name for d in dets})
            cls = np.array([names.index(d.class_name) for d in dets])
            keep = nms(xyxy, scores, cls, 0.0, self.iou, max_det=len(dets))
            dets = _drop_fragments([dets[i] for i in keep])
        timings["tiles"] = time.perf_counter() - t0
        self.last_timings = timings
        return dets
