"""Depth-score normalization per object (paper §4.2): one representative score per box.

Scores are depth-like (larger = farther). `box` is in the score array's own pixel
coordinates (use `DepthMap.to_map` for a frame box); it is clipped to the array and
only the pixels inside it are read. Pixel (row i, col j) covers [j, j+1) x [i, i+1),
so a box touches columns floor(x1) .. ceil(x2)-1.

Radii and weights the paper leaves open (documented decisions):
- `disc`: mean of the pixels whose centres lie within r of the box centre,
  r = min(disc_diameter_px / 2, half the box's shorter side), so the disc is inscribed.
- `ring`: the pixels of that circle's rim: r - ring_width_px < distance <= r
  (ring_width_px = 2 by default), same r as `disc`.
- `five_point_*`: the centre plus the centres of the four quadrants; `center_weighted`
  gives the centre 1/2 and each quadrant point 1/8.
- `lt` (Low Threshold): mean of every score at or below the `percentile`-th percentile
  (numpy's "lower"/"linear" definitions give the same set): the nearest pixels.
  Found with `np.partition` (partial selection), never a full sort.
- `stride` subsamples the box (every stride-th row and column) for `lt`, `median`, `mean`.
Any non-finite score among the pixels a method reads raises `EstimationError`.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from neo_flight.errors import EstimationError, InvalidInputError
from neo_flight.types import Box

__all__ = ["NORMALIZATIONS", "normalize_score", "box_slices"]

NORMALIZATIONS = (
    "center",
    "five_point_uniform",
    "five_point_center_weighted",
    "disc",
    "ring",
    "lt",
    "median",
    "mean",
)

_QUADRANT_POINTS = ((0.5, 0.5), (0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75))
_CENTER_WEIGHTED = (0.5, 0.125, 0.125, 0.125, 0.125)


def _as_array(depth: Any) -> np.ndarray:
    arr = getattr(depth, "scores", depth)
    if not isinstance(arr, np.ndarray) or arr.ndim != 2:
        shape = getattr(arr, "shape", None)
        raise InvalidInputError(f"depth scores must be a 2-D numpy array, got {type(arr).__name__} shape {shape}")
    return arr


def _box_coords(box: Box | Sequence[float]) -> tuple[float, float, float, float]:
    if isinstance(box, Box):
        return box.x1, box.y1, box.x2, box.y2
    try:
        x1, y1, x2, y2 = (float(v) for v in box)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"box must be a Box or (x1, y1, x2, y2), got {box!r}") from exc
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or x2 <= x1 or y2 <= y1:
        raise EstimationError(f"box ({x1}, {y1}, {x2}, {y2}) is empty or not finite")
    return x1, y1, x2, y2


def box_slices(shape: tuple[int, int], box: Box | Sequence[float]) -> tuple[int, int, int, int, tuple[float, float, float, float]]:
    """Integer (r0, r1, c0, c1) of the pixels `box` touches, clipped to `shape`, and the clipped float box."""
    x1, y1, x2, y2 = _box_coords(box)
    h, w = shape
    fx1, fy1 = max(0.0, x1), max(0.0, y1)
    fx2, fy2 = min(float(w), x2), min(float(h), y2)
    if fx2 <= fx1 or fy2 <= fy1:
        raise EstimationError(
            f"box ({x1:.1f}, {y1:.1f}, {x2:.1f}, {y2:.1f}) lies outside the {w}x{h} depth map: no pixels to read"
        )
    c0, c1 = int(math.floor(fx1)), int(math.ceil(fx2))
    r0, r1 = int(math.floor(fy1)), int(math.ceil(fy2))
    return r0, r1, c0, c1, (fx1, fy1, fx2, fy2)


def _finite_or_raise(value: float, method: str) -> float:
    if not math.isfinite(value):
        raise EstimationError(f"non-finite depth scores in the box ({method}): the depth map is corrupt; drop this frame")
    return value


def _pixel(arr: np.ndarray, x: float, y: float, r0: int, r1: int, c0: int, c1: int) -> float:
    col = min(max(int(x), c0), c1 - 1)
    row = min(max(int(y), r0), r1 - 1)
    return float(arr[row, col])


def _circle(arr: np.ndarray, r0: int, r1: int, c0: int, c1: int, fb: tuple[float, float, float, float],
            diameter: float, ring_width: float | None) -> np.ndarray:
    fx1, fy1, fx2, fy2 = fb
    cx, cy = 0.5 * (fx1 + fx2), 0.5 * (fy1 + fy2)
    r = min(0.5 * diameter, 0.5 * min(fx2 - fx1, fy2 - fy1))
    rr0, rr1 = max(r0, int(math.floor(cy - r))), min(r1, int(math.ceil(cy + r)))
    cc0, cc1 = max(c0, int(math.floor(cx - r))), min(c1, int(math.ceil(cx + r)))
    ys = (np.arange(rr0, rr1) + 0.5 - cy)[:, None]
    xs = (np.arange(cc0, cc1) + 0.5 - cx)[None, :]
    d2 = ys * ys + xs * xs
    mask = d2 <= r * r
    if ring_width is not None:
        inner = max(0.0, r - ring_width)
        mask &= d2 > inner * inner
    vals = arr[rr0:rr1, cc0:cc1][mask]
    if vals.size == 0:  # box narrower than a pixel's reach: fall back to the centre pixel
        vals = np.array([_pixel(arr, cx, cy, r0, r1, c0, c1)])
    return vals


def _lt(region: np.ndarray, percentile: float) -> float:
    n = region.size
    k = int(math.floor(percentile / 100.0 * (n - 1)))
    part = region.flatten()  # the one copy of the box; the selection then runs in place
    part.partition(k)
    if not math.isfinite(float(part.sum())):  # NaN or +/-inf anywhere in the box
        _finite_or_raise(math.nan, "lt")
    v = part[k]
    low = float(part[: k + 1].sum(dtype=np.float64))
    ties = 0
    if k + 1 < n:
        high = part[k + 1:]
        if high.min() == v:  # scores equal to the threshold are "at" it (rare for real maps)
            ties = int(np.count_nonzero(high == v))
    return _finite_or_raise((low + float(v) * ties) / (k + 1 + ties), "lt")


def normalize_score(
    depth: Any,
    box: Box | Sequence[float],
    method: str = "lt",
    *,
    percentile: float = 10.0,
    disc_diameter_px: float = 40.0,
    stride: int = 1,
    ring_width_px: float = 2.0,
) -> float:
    """One representative depth score for `box` (array pixel coords) of `depth` (2-D array or DepthMap)."""
    arr = _as_array(depth)
    r0, r1, c0, c1, fb = box_slices(arr.shape, box)
    if method == "lt" or method == "median" or method == "mean":
        if not isinstance(stride, (int, np.integer)) or stride < 1:
            raise InvalidInputError(f"stride must be an integer >= 1, got {stride!r}")
        region = arr[r0:r1:stride, c0:c1:stride]
        if method == "lt":
            if not 0.0 < percentile <= 100.0:
                raise InvalidInputError(f"percentile must be in (0, 100], got {percentile!r}")
            return _lt(region, percentile)
        if method == "mean":
            return _finite_or_raise(float(region.mean(dtype=np.float64)), method)
        _finite_or_raise(float(region.sum(dtype=np.float64)), method)
        return float(np.median(region))
    fx1, fy1, fx2, fy2 = fb
    if method == "center":
        return _finite_or_raise(_pixel(arr, 0.5 * (fx1 + fx2), 0.5 * (fy1 + fy2), r0, r1, c0, c1), method)
    if method == "five_point_uniform" or method == "five_point_center_weighted":
        w, h = fx2 - fx1, fy2 - fy1
        vals = [_pixel(arr, fx1 + w * px, fy1 + h * py, r0, r1, c0, c1) for px, py in _QUADRANT_POINTS]
        if method == "five_point_uniform":
            return _finite_or_raise(sum(vals) / 5.0, method)
        return _finite_or_raise(sum(wt * v for wt, v in zip(_CENTER_WEIGHTED, vals)), method)
    if method == "disc" or method == "ring":
        if not disc_diameter_px > 0:
            raise InvalidInputError(f"disc_diameter_px must be > 0, got {disc_diameter_px!r}")
        if method == "ring" and not ring_width_px > 0:
            raise InvalidInputError(f"ring_width_px must be > 0, got {ring_width_px!r}")
        vals = _circle(arr, r0, r1, c0, c1, fb, disc_diameter_px, ring_width_px if method == "ring" else None)
        return _finite_or_raise(float(vals.mean(dtype=np.float64)), method)
    raise InvalidInputError(f"unknown normalization {method!r}; expected one of {', '.join(NORMALIZATIONS)}")
