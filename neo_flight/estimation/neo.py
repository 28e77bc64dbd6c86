"""Neo estimator (paper §4, Eq. 10): d = m * score + s on a normalized depth score.

Calibration (§4.3): fit (m, s) by least squares on frames at two known distances,
trying every distance pair at least `min_separation` apart and keeping the one with
the lowest sum of absolute median errors over all distances.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from neo_flight.errors import CalibrationError, InvalidInputError
from neo_flight.estimation.normalize import NORMALIZATIONS, normalize_score
from neo_flight.types import Box

__all__ = ["NeoEstimator", "fit_depth_coefficients", "select_calibration_pair", "PairResult", "pair_rank"]


class NeoEstimator:
    """Distance from a depth map: normalize the box's scores, then d = m*score + s.

    `m`, `s` are plain attributes so recalibration can replace them for every object.
    """

    def __init__(self, m: float, s: float, method: str = "lt", **normalize_kwargs: Any) -> None:
        if method not in NORMALIZATIONS:
            raise InvalidInputError(f"unknown normalization {method!r}; expected one of {', '.join(NORMALIZATIONS)}")
        unknown = set(normalize_kwargs) - {"percentile", "disc_diameter_px", "stride", "ring_width_px"}
        if unknown:
            raise InvalidInputError(f"unknown normalization options {sorted(unknown)}")
        self.set_coefficients(m, s)
        self.method = method
        self.normalize_kwargs = dict(normalize_kwargs)

    def set_coefficients(self, m: float, s: float) -> None:
        if not (math.isfinite(float(m)) and math.isfinite(float(s))):
            raise InvalidInputError(f"depth coefficients must be finite, got m={m!r}, s={s!r}")
        self.m, self.s = float(m), float(s)

    def score(self, depth: Any, box: Box | Sequence[float]) -> float:
        """Representative score of `box` (depth-map pixel coords) in `depth` (array or DepthMap)."""
        return normalize_score(depth, box, self.method, **self.normalize_kwargs)

    def distance_from_score(self, score: float) -> float:
        return self.m * score + self.s

    def distance(self, depth: Any, box: Box | Sequence[float]) -> float:
        """Distance (m) to the object in `box` (depth-map pixel coords)."""
        return self.m * self.score(depth, box) + self.s

    def __repr__(self) -> str:
        return f"NeoEstimator(m={self.m:.6g}, s={self.s:.6g}, method={self.method!r})"


def fit_depth_coefficients(scores: Sequence[float], distances: Sequence[float]) -> tuple[float, float]:
    """Least-squares (m, s) of d = m*score + s; needs >= 2 distinct distances and distinct scores."""
    x = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(distances, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise CalibrationError(f"got {x.size} scores but {y.size} distances")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise CalibrationError("calibration scores and distances must be finite")
    if np.unique(y).size < 2:
        raise CalibrationError("depth calibration needs frames at >= 2 distinct known distances")
    xm, ym = x.mean(), y.mean()
    dx = x - xm
    sxx = float(dx @ dx)
    if sxx <= 1e-24 * max(1.0, float(xm * xm)) * x.size:
        raise CalibrationError("all calibration scores are equal: the depth map does not change with distance")
    m = float(dx @ (y - ym)) / sxx
    return m, float(ym - m * xm)


@dataclass(frozen=True)
class PairResult:
    """One candidate calibration pair, its fit and its median errors (m) per distance."""

    pair: tuple[float, float]
    m: float
    s: float
    sum_abs_median_error: float
    sum_signed_median_error: float
    median_errors: dict[float, float] = field(default_factory=dict)


def _clean(samples: Mapping[float, Sequence[float]], what: str) -> dict[float, np.ndarray]:
    out: dict[float, np.ndarray] = {}
    for d, vals in samples.items():
        dd = float(d)
        arr = np.asarray(vals, dtype=np.float64).ravel()
        if not math.isfinite(dd) or dd <= 0:
            raise CalibrationError(f"{what}: distance {d!r} must be a positive number of metres")
        if arr.size == 0:
            raise CalibrationError(f"{what}: no scores at {dd} m")
        if not np.all(np.isfinite(arr)):
            raise CalibrationError(f"{what}: non-finite scores at {dd} m")
        out[dd] = np.concatenate([out[dd], arr]) if dd in out else arr
    return out


def select_calibration_pair(
    samples: Mapping[float, Sequence[float]],
    min_separation: float = 1.0,
    validation: Mapping[float, Sequence[float]] | None = None,
) -> tuple[tuple[float, float], float, float, list[PairResult]]:
    """Best (pair, m, s, table) over every distance pair >= `min_separation` apart.

    Each pair is fitted on all its frames; it is judged on every distance of `validation`
    (default: `samples`) by the sum of absolute median errors, ties by |sum of signed ones|.
    """
    data = _clean(samples, "calibration samples")
    val = data if validation is None else _clean(validation, "validation samples")
    dists = sorted(data)
    eps = 1e-9
    table: list[PairResult] = []
    for d1, d2 in itertools.combinations(dists, 2):
        if d2 - d1 < min_separation - eps:
            continue
        x = np.concatenate([data[d1], data[d2]])
        y = np.concatenate([np.full(data[d1].size, d1), np.full(data[d2].size, d2)])
        try:
            m, s = fit_depth_coefficients(x, y)
        except CalibrationError:
            continue  # identical scores at both distances: this pair cannot calibrate
        med = {d: float(np.median(m * v + s - d)) for d, v in sorted(val.items())}
        table.append(PairResult((d1, d2), m, s, float(sum(abs(e) for e in med.values())),
                                float(sum(med.values())), med))
    if not table:
        raise CalibrationError(
            f"no usable calibration pair: need frames at two distances >= {min_separation} m apart "
            f"with different depth scores (distances seen: {dists})"
        )
    best = min(table, key=pair_rank)
    return best.pair, best.m, best.s, table


def pair_rank(r: PairResult) -> tuple[float, float]:
    """Sort key of a candidate: sum of |median errors| (to 1 nm), then |sum of signed median errors|."""
    return (round(r.sum_abs_median_error, 9), abs(r.sum_signed_median_error))
