"""Tiled detection: the whole frame every frame, plus overlapping tiles for small, distant objects.

A detector with a 416 px input sees a 1242x375 KITTI frame at a third of its size: a 60 px
person becomes 20 px, below what YOLOX-nano or FastestDet find reliably. Tiles of about the
network's input size see them at full size. The whole frame still runs on every frame (the
VIP, near and large, and objects bigger than a tile are found there). With `interval_s` > 0 each
tile is refreshed once per `interval_s`, the tiles taken in turn and spread evenly over the frames
in between (a 15-tile grid at 0.5 s and 10 frames/s: 3 tiles a frame), so that no frame pays for
the whole grid and the VIP's rate holds; frames slower than 10 Hz get no more tiles than a 10 Hz
frame, so on a CPU that falls behind the tiles refresh more slowly instead. `interval_s` 0 runs
every tile on every frame.

Merging: a tile's detection that touches an inner tile border is cut by the tile and dropped
(the neighbouring tile, which overlaps, or the whole frame sees the object whole). The rest, the
detections kept from the tiles that did not run on this frame (at most `interval_s` old while the
CPU keeps up), and the whole-frame detections go through class-aware NMS, then a box lying mostly
(>= 80 %) inside a better box of the same class is dropped as a fragment of it. "Better" ranks
this frame's detections above the kept ones, then by score: a kept box never replaces a fresh one.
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
#: The longest frame gap (s) that earns tiles: a 10 Hz frame's.
_MAX_FRAME_GAP_S = 0.1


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


def _drop_fragments(dets: list[Detection], rank: list[float]) -> list[Detection]:
    kept: list[Detection] = []
    for _, d in sorted(zip(rank, dets), key=lambda t: -t[0]):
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
        self._grid: tuple[int, int] | None = None  # the frame size the kept tile detections belong to
        self._kept: dict[int, tuple[float | None, list[Detection]]] = {}  # tile -> (frame time, its detections)
        self._cursor = 0
        self._credit = 0.0
        self._prev_t: float | None = None
        self.last_timings: dict[str, float] = {}
        #: Whether the last detect() ran any tile; `tiles_last`: how many.
        self.tiled_last = False
        self.tiles_last = 0

    def __getattr__(self, name: str) -> Any:  # path, layout, names, ... of the wrapped detector
        return getattr(self.__dict__["detector"], name)

    def _due(self, t: float | None, n_tiles: int, size: tuple[int, int]) -> int:
        """How many tiles run on this frame: all of them, or this frame's even share of one pass per interval."""
        prev, self._prev_t = self._prev_t, t
        if t is None or self.interval_s <= 0 or prev is None or size != self._grid or t < prev:
            self._grid, self._kept, self._cursor, self._credit = size, {}, 0, 0.0  # start afresh
            return n_tiles
        # A slow frame earns no more than a 10 Hz frame's share: were the tiles owed for the whole gap, a
        # slow frame would owe more tiles, be slower still, and spiral down to a whole pass every frame.
        # When the CPU falls behind, the tiles slow down, not the VIP (issue 15: VIP estimates >= 10 Hz).
        gap = min(t - prev, _MAX_FRAME_GAP_S)
        self._credit = min(float(n_tiles), self._credit + n_tiles * gap / self.interval_s)
        due = int(math.floor(self._credit + 1e-9))
        self._credit -= due
        return due

    def _add(self, timings: dict[str, float]) -> None:
        for k, v in getattr(self.detector, "last_timings", {}).items():
            timings[k] = timings.get(k, 0.0) + v

    def _run_tile(self, image: np.ndarray, tile: tuple[int, int, int, int], w: int, h: int) -> list[Detection]:
        x1, y1, x2, y2 = tile
        out = []
        for d in self.detector.detect(image[y1:y2, x1:x2]):
            b = Box(d.box.x1 + x1, d.box.y1 + y1, d.box.x2 + x1, d.box.y2 + y1)
            if not _cut(b, tile, w, h):
                out.append(replace(d, box=b))
        return out

    def detect(self, frame: Any) -> list[Detection]:
        """Whole-frame detections, plus the tiles' (this frame's and the kept ones); best first, in frame pixels."""
        image = as_bgr_image(frame)
        t = getattr(frame, "t", None)
        timings: dict[str, float] = {}
        dets = list(self.detector.detect(image))
        self._add(timings)
        h, w = image.shape[:2]
        tiles = tile_grid(w, h, self.tile_px, self.overlap)
        due = self._due(t, len(tiles), (w, h)) if len(tiles) > 1 else 0
        self.tiles_last, self.tiled_last = due, due > 0
        t0 = time.perf_counter()
        ran = set()
        for _ in range(due):
            k = self._cursor % len(tiles)
            self._cursor = k + 1
            self._kept[k] = (t, self._run_tile(image, tiles[k], w, h))
            dets.extend(self._kept[k][1])
            ran.add(k)
            self._add(timings)
        fresh = len(dets)
        for k, (_, kd) in sorted(self._kept.items()):
            if k not in ran:
                dets.extend(kd)
        if len(dets) > fresh or due:
            # this frame's detections outrank every kept one: their rank is lifted above the best score
            lift = 1.0 + max((abs(d.score) for d in dets), default=0.0)
            rank = [d.score + (lift if i < fresh else 0.0) for i, d in enumerate(dets)]
            xyxy = np.array([d.box.as_tuple() for d in dets], float).reshape(-1, 4)
            names = sorted({d.class_name for d in dets})
            cls = np.array([names.index(d.class_name) for d in dets], int)
            keep = nms(xyxy, np.array(rank, float), cls, -1.0, self.iou, max_det=len(dets))
            dets = _drop_fragments([dets[i] for i in keep], [rank[i] for i in keep])
        timings["tiles"] = time.perf_counter() - t0
        self.last_timings = timings
        return dets
