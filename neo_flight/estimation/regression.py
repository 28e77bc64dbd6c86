"""Regression distance model for the VIP (paper §3.1, Eq. 1): d = a*w + b*h + c*A + intercept.

Boxes are in frame pixels (the camera's own frame), distances in metres. The paper's
published coefficients are in its own units and omit an intercept: never hard-code them;
fit on your own VIP/camera with `RegressionEstimator.fit`.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from neo_flight.errors import CalibrationError, EstimationError, InvalidInputError
from neo_flight.types import Box

__all__ = ["RegressionEstimator", "FitRange", "REGRESSION_FEATURES"]

log = logging.getLogger(__name__)

#: Features the model may use, in coefficient order (a, b, c).
REGRESSION_FEATURES = ("w", "h", "area")


@dataclass(frozen=True)
class FitRange:
    """Box sizes (frame px) and distances (m) a regression was fitted on."""

    w_min: float
    w_max: float
    h_min: float
    h_max: float
    d_min: float
    d_max: float
    #: Median box aspect h/w of the fitted frames (the monotonicity check's scale direction).
    aspect: float | None = None

    def contains(self, w: float, h: float) -> bool:
        return self.w_min <= w <= self.w_max and self.h_min <= h <= self.h_max


def _wh(box: Box | Sequence[float]) -> tuple[float, float]:
    if isinstance(box, Box):
        return box.width, box.height
    try:
        x1, y1, x2, y2 = (float(v) for v in box)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"box must be a Box or (x1, y1, x2, y2), got {box!r}") from exc
    w, h = x2 - x1, y2 - y1
    if not (math.isfinite(w) and math.isfinite(h)) or w <= 0 or h <= 0:
        raise EstimationError(f"box ({x1}, {y1}, {x2}, {y2}) is empty or not finite")
    return w, h


class RegressionEstimator:
    """d = a*w + b*h + c*A + intercept on the VIP box (frame px) -> metres."""

    def __init__(self, a: float, b: float, c: float = 0.0, intercept: float = 0.0, *,
                 features: Sequence[str] = REGRESSION_FEATURES, fit_range: FitRange | None = None) -> None:
        for name, v in (("a", a), ("b", b), ("c", c), ("intercept", intercept)):
            if not math.isfinite(float(v)):
                raise InvalidInputError(f"regression coefficient {name} must be finite, got {v!r}")
        self.a, self.b, self.c, self.intercept = float(a), float(b), float(c), float(intercept)
        self.features = tuple(features)
        self.fit_range = fit_range
        self.monotonic: bool | None = None
        self.monotonic_note = ""
        if fit_range is not None:
            self.monotonic, self.monotonic_note = self.check_monotonic(fit_range)

    # -- prediction ---------------------------------------------------------------
    def distance(self, box: Box | Sequence[float]) -> float:
        """Distance (m) to the VIP whose box (frame px) is `box`."""
        w, h = _wh(box)
        return self.a * w + self.b * h + self.c * w * h + self.intercept

    def is_extrapolated(self, box: Box | Sequence[float]) -> bool:
        """True when the box's size lies outside the fitted range (unknown range: False)."""
        if self.fit_range is None:
            return False
        w, h = _wh(box)
        return not self.fit_range.contains(w, h)

    def predict(self, box: Box | Sequence[float]) -> tuple[float, bool]:
        """(distance, extrapolated) for one box."""
        return self.distance(box), self.is_extrapolated(box)

    # -- checks -------------------------------------------------------------------
    def check_monotonic(self, fit_range: FitRange, aspect: float | None = None) -> tuple[bool, str]:
        """Is d strictly decreasing as the box grows (fixed aspect h/w) over the fitted heights?

        d(h) = (a/k + b) h + (c/k) h^2 with w = h/k: its slope is linear in h, so checking
        both ends of [h_min, h_max] decides it.
        """
        aspect = aspect if aspect is not None else fit_range.aspect
        k = aspect if aspect is not None else math.sqrt(fit_range.h_min * fit_range.h_max) / math.sqrt(
            fit_range.w_min * fit_range.w_max)
        slopes = [self.a / k + self.b + 2.0 * self.c * h / k for h in (fit_range.h_min, fit_range.h_max)]
        if all(s < 0 for s in slopes):
            return True, ""
        note = (f"regression is not monotonic in box size over the fitted heights "
                f"{fit_range.h_min:.0f}-{fit_range.h_max:.0f} px (slope dd/dh {slopes[0]:.4g} .. {slopes[1]:.4g} m/px); "
                f"larger boxes would not always mean nearer: collect frames at more distances or use features ('w', 'h')")
        return False, note

    # -- fitting ------------------------------------------------------------------
    @classmethod
    def fit(cls, boxes: Sequence[Box | Sequence[float]], distances: Sequence[float],
            features: Sequence[str] = REGRESSION_FEATURES, intercept: bool = True) -> "RegressionEstimator":
        """Least-squares fit on VIP boxes (frame px) at known distances (m)."""
        features = tuple(features)
        bad = [f for f in features if f not in REGRESSION_FEATURES]
        if bad or not features or len(set(features)) != len(features):
            raise CalibrationError(f"regression features must be distinct names from {REGRESSION_FEATURES}, got {features}")
        if len(boxes) != len(distances):
            raise CalibrationError(f"got {len(boxes)} boxes but {len(distances)} distances")
        wh = np.array([_wh(b) for b in boxes], dtype=np.float64).reshape(-1, 2)
        d = np.asarray(distances, dtype=np.float64).ravel()
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise CalibrationError("calibration distances must be finite and positive (metres)")
        n_params = len(features) + int(intercept)
        if d.size < n_params:
            raise CalibrationError(f"regression with {n_params} parameters needs at least {n_params} frames, got {d.size}")
        if np.unique(d).size < 2:
            raise CalibrationError("regression needs frames at >= 2 distinct distances")
        cols = {"w": wh[:, 0], "h": wh[:, 1], "area": wh[:, 0] * wh[:, 1]}
        X = np.column_stack([cols[f] for f in features] + ([np.ones_like(d)] if intercept else []))
        # Scale columns to unit RMS so w (~1e2 px) and area (~1e4 px^2) are conditioned alike.
        scale = np.sqrt(np.mean(X * X, axis=0))
        scale[scale == 0] = 1.0
        coef, _, rank, _ = np.linalg.lstsq(X / scale, d, rcond=None)
        if rank < n_params:
            log.warning("regression features are collinear on this data (rank %d < %d): minimum-norm solution",
                        rank, n_params)
        coef = coef / scale
        values = dict(zip(features, coef[: len(features)]))
        fr = FitRange(float(wh[:, 0].min()), float(wh[:, 0].max()), float(wh[:, 1].min()), float(wh[:, 1].max()),
                      float(d.min()), float(d.max()), float(np.median(wh[:, 1] / wh[:, 0])))
        est = cls(values.get("w", 0.0), values.get("h", 0.0), values.get("area", 0.0),
                  float(coef[-1]) if intercept else 0.0, features=features, fit_range=fr)
        if not est.monotonic:
            log.warning("%s", est.monotonic_note)
        return est

    def __repr__(self) -> str:
        return (f"RegressionEstimator(a={self.a:.6g}, b={self.b:.6g}, c={self.c:.6g}, "
                f"intercept={self.intercept:.6g}, features={self.features})")
