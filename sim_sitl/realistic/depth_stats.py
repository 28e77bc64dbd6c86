"""Error statistics of a depth map against a (sparse) true depth: one function for PyDNet vs LiDAR
(`fit_pydnet`) and for the simulated network vs the renderer's truth (the profile's test).

Everything is scale-free (log depth, a fitted offset removed), because a monocular network's depth is
known only up to a scale: `compress_b` is the slope of log(predicted) on log(true) (1 = linear, < 1 =
compressive at range); the residual r = log(pred) - (a + b log(true)) is split into a smooth part (the
mean over coarse cells, `sigma_smooth`) and the rest (`sigma_iid`); `low_bias` is the mean residual in
the lowest quarter of the valid rows minus the mean elsewhere (near, low surfaces; negative = read
nearer); `edge_ratio` is the median |r| within `edge_px` of a true depth discontinuity over the median
|r| elsewhere; `abs_rel` is mean |pred/true - 1| after the median scale is removed.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

__all__ = ["DepthErrorStats", "depth_error_stats", "CELLS"]

#: Coarse grid (rows, columns) over which the smooth part of the residual is averaged.
CELLS = (4, 12)


@dataclass(frozen=True)
class DepthErrorStats:
    spearman: float
    compress_b: float
    abs_rel: float
    sigma_smooth: float
    sigma_iid: float
    low_bias: float
    edge_ratio: float
    points: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


def _edge_mask(true_dense: np.ndarray, edge_px: int, jump: float = 0.25) -> np.ndarray:
    logd = np.log(np.maximum(true_dense, 1e-3)).astype(np.float32)
    k = 2 * edge_px + 1
    hi = cv2.dilate(logd, np.ones((k, k), np.uint8))
    lo = cv2.erode(logd, np.ones((k, k), np.uint8))
    return (hi - lo) > math.log1p(jump)


def depth_error_stats(pred: np.ndarray, true: np.ndarray, true_dense: np.ndarray | None = None,
                      edge_px: int = 4, d_range: tuple[float, float] = (1.0, 80.0)) -> DepthErrorStats:
    """Statistics of `pred` (any positive depth-like map, same shape) against `true` (m, NaN = none).

    `true_dense` (the truth with its holes filled) locates the discontinuities; default `true`.
    """
    pred = np.asarray(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    dense = true if true_dense is None else np.asarray(true_dense, dtype=np.float64)
    ok = np.isfinite(true) & (true >= d_range[0]) & (true <= d_range[1]) & np.isfinite(pred) & (pred > 0)
    ys, xs = np.nonzero(ok)
    lt, lp = np.log(true[ok]), np.log(pred[ok])
    b, a = np.polyfit(lt, lp, 1)
    res = lp - (a + b * lt)
    h, w = true.shape
    cell = (ys * CELLS[0] // h) * CELLS[1] + xs * CELLS[1] // w
    sums = np.bincount(cell, res, minlength=CELLS[0] * CELLS[1])
    counts = np.bincount(cell, minlength=CELLS[0] * CELLS[1])
    means = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    smooth = means[cell]
    rows = np.unique(ys)
    low = ys >= rows[int(0.75 * (len(rows) - 1))]
    edge = _edge_mask(np.nan_to_num(dense, nan=float(np.nanmax(dense))), edge_px)[ok]
    ratio = pred[ok] / true[ok]
    ratio /= np.median(ratio)
    rt, rp = _ranks(true[ok]), _ranks(pred[ok])
    return DepthErrorStats(
        spearman=float(np.corrcoef(rt, rp)[0, 1]),
        compress_b=float(b),
        abs_rel=float(np.mean(np.abs(ratio - 1.0))),
        sigma_smooth=float(np.std(smooth)),
        sigma_iid=float(np.std(res - smooth)),
        low_bias=float(np.mean(res[low]) - np.mean(res[~low])) if low.any() and (~low).any() else 0.0,
        edge_ratio=float(np.median(np.abs(res[edge])) / max(1e-9, np.median(np.abs(res[~edge]))))
        if edge.any() and (~edge).any() else 1.0,
        points=int(ok.sum()),
    )
