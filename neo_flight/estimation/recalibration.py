"""Dynamic recalibration of the Neo depth coefficients (paper §4.4, Algorithm 1).

Every VIP frame (30 FPS) goes to `update`. Once a second (the 1 FPS detection window)
the absolute difference between the reference distance (Regression) and Neo's
distance with the current (m, s) joins a window of `window` samples; when the window is
full and its mean exceeds `tau`, (m, s) are refitted on the n_o original calibration
samples plus n_new = n_o*(1-alpha)/alpha samples drawn (seeded RNG, without
replacement when enough are held) from the (score, reference) pairs of the last
`window_s` seconds.

Decisions where the paper is silent (Algorithm 1's flag never resets):
- n_new rounds to the nearest integer (halves up), at least 1.
- After each refit the detection window restarts empty, so the next trigger needs
  `window` fresh samples judged with the new coefficients. The recent-pairs buffer is kept.
- Frames with `reliable=False` (VIP bending or sitting: paper §5.6) or non-finite
  inputs are skipped entirely: neither sampled nor stored.
- Gating in flight (issue 14): a frame whose depth map is older than `max_depth_age_s` is
  skipped too (counted in `skipped_stale`). The depth network runs at its own rate, so the score
  may come from a frame the VIP has since walked on from while the reference is current: at
  1.4 m/s a 0.1 s old map is 0.14 m off, half of tau, and such pairs would refit (m, s) to the
  walk rather than to the scene. The caller also gates a reference the Regression had to
  extrapolate beyond its calibrated box sizes (`reliable=False`).
At alpha = 0.75 one refit moves (m, s) only part of the way towards a new scene, so a
large drift can trigger several windows in a row.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from typing import Sequence

import numpy as np

from neo_flight.errors import CalibrationError, InvalidInputError
from neo_flight.estimation.neo import fit_depth_coefficients

__all__ = ["Recalibrator", "new_sample_count"]

log = logging.getLogger(__name__)


def new_sample_count(n_o: int, alpha: float) -> int:
    """n_new = n_o * (1 - alpha) / alpha, rounded to the nearest integer (halves up), >= 1."""
    return max(1, int(math.floor(n_o * (1.0 - alpha) / alpha + 0.5)))


class Recalibrator:
    """Algorithm 1: detect a persistent Neo-vs-reference error and refit (m, s)."""

    def __init__(self, m: float, s: float, calib_scores: Sequence[float], calib_distances: Sequence[float], *,
                 window: int = 5, window_s: float = 5.0, alpha: float = 0.75, tau: float = 0.30,
                 fps: float = 30.0, seed: int = 0, max_depth_age_s: float = 0.1) -> None:
        self.calib_scores = np.asarray(calib_scores, dtype=np.float64).ravel()
        self.calib_distances = np.asarray(calib_distances, dtype=np.float64).ravel()
        if self.calib_scores.size != self.calib_distances.size or self.calib_scores.size < 2:
            raise CalibrationError(
                f"recalibration needs the n_o >= 2 original calibration samples as matching scores and distances, "
                f"got {self.calib_scores.size} scores and {self.calib_distances.size} distances"
            )
        if not (np.all(np.isfinite(self.calib_scores)) and np.all(np.isfinite(self.calib_distances))):
            raise CalibrationError("original calibration samples must be finite")
        if int(window) < 1:
            raise InvalidInputError(f"window must be >= 1 sample, got {window!r}")
        if not 0.0 < alpha < 1.0:
            raise InvalidInputError(f"alpha must lie in (0, 1), got {alpha!r}")
        for name, v in (("window_s", window_s), ("tau", tau), ("fps", fps), ("max_depth_age_s", max_depth_age_s)):
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"{name} must be > 0, got {v!r}")
        if not (math.isfinite(m) and math.isfinite(s)):
            raise InvalidInputError(f"depth coefficients must be finite, got m={m!r}, s={s!r}")
        self.m, self.s = float(m), float(s)
        self.window, self.window_s, self.alpha, self.tau, self.fps = int(window), float(window_s), float(alpha), \
            float(tau), float(fps)
        self.n_o = int(self.calib_scores.size)
        self.n_new = new_sample_count(self.n_o, self.alpha)
        self._rng = np.random.default_rng(seed)
        self._errors: deque[float] = deque(maxlen=self.window)
        self._recent: deque[tuple[float, float, float]] = deque()  # (t, score, reference)
        self._last_sample_t: float | None = None
        self.max_depth_age_s = float(max_depth_age_s)
        self.recalibrations = 0
        self.skipped = 0
        #: Frames skipped because their depth map was older than `max_depth_age_s`.
        self.skipped_stale = 0

    @classmethod
    def from_config(cls, m: float, s: float, calib_scores: Sequence[float], calib_distances: Sequence[float],
                    cfg: object) -> "Recalibrator":
        """Build from a `RecalibrationConfig`."""
        return cls(m, s, calib_scores, calib_distances, window=cfg.window, window_s=cfg.window_s,
                   alpha=cfg.alpha, tau=cfg.tau, fps=cfg.fps, seed=cfg.seed)

    @property
    def window_error(self) -> float | None:
        """Mean |d_ref - d_neo| of the current detection window (None while empty)."""
        return float(sum(self._errors) / len(self._errors)) if self._errors else None

    def update(self, t: float, score: float, reference_distance: float,
               reliable: bool = True, depth_age_s: float | None = None) -> tuple[float, float, bool]:
        """Feed one VIP frame; returns (m, s, recalibrated-on-this-frame). `depth_age_s`: how old the
        depth map behind `score` is (None or 0: made from this frame)."""
        if not reliable or not (math.isfinite(t) and math.isfinite(score) and math.isfinite(reference_distance)):
            self.skipped += 1
            return self.m, self.s, False
        if depth_age_s is not None and not depth_age_s <= self.max_depth_age_s:
            self.skipped += 1
            self.skipped_stale += 1
            return self.m, self.s, False
        recent = self._recent
        recent.append((t, score, reference_distance))
        horizon = t - self.window_s
        while recent and recent[0][0] <= horizon:
            recent.popleft()
        # 1 FPS detection sampling; half a frame of slack absorbs float timestamps.
        if self._last_sample_t is not None and t - self._last_sample_t < 1.0 - 0.5 / self.fps:
            return self.m, self.s, False
        self._last_sample_t = t
        self._errors.append(abs(reference_distance - (self.m * score + self.s)))
        if len(self._errors) < self.window or self.window_error <= self.tau:
            return self.m, self.s, False
        return self._refit()

    def _refit(self) -> tuple[float, float, bool]:
        pool = self._recent
        idx = self._rng.choice(len(pool), size=self.n_new, replace=len(pool) < self.n_new)
        new_scores = np.fromiter((pool[i][1] for i in idx), dtype=np.float64, count=idx.size)
        new_dists = np.fromiter((pool[i][2] for i in idx), dtype=np.float64, count=idx.size)
        before = self.window_error
        self._errors.clear()  # restart detection with the new coefficients
        try:
            m, s = fit_depth_coefficients(np.concatenate([self.calib_scores, new_scores]),
                                          np.concatenate([self.calib_distances, new_dists]))
        except CalibrationError as exc:  # never crash the flight loop: keep the old coefficients
            log.warning("recalibration skipped: %s", exc)
            return self.m, self.s, False
        log.info("recalibrated Neo: window error %.3f m > tau %.3f m; (m, s) %.4g, %.4g -> %.4g, %.4g",
                 before, self.tau, self.m, self.s, m, s)
        self.m, self.s = m, s
        self.recalibrations += 1
        return m, s, True
