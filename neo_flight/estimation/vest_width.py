"""The VIP's distance from the vest's width, the width learned in flight: a source that bending does not fool.

Regression and Geometric read the vest box's height (Regression its width and area too). When the VIP
bends or sits, the vest leans away from the camera and its image foreshortens vertically, so the box
gets shorter and both read far: the unsafe side of the 2 m rule. Seen from behind, the vest's width
barely changes with posture. The paper gives the vest's height only (0.63 m), and vests and wearers
differ, so the width is learned during the flight. While the VIP stands (the vest box's aspect h/w is
within `aspect_tol` of its standing baseline, and the box does not touch a side of the frame), each frame
gives a sample of the vest's width by the pinhole model (paper Eq. final, applied to the box's width),

    W_i = w_px,i * d_ref,i / f,

with d_ref the height-based reference estimate of the same frame. W is the median of the last `window`
samples, and then

    d_width = f * W / w_px.

The focal length cancels out (W * f = w_px * d_ref is what is learned), so no focal length enters.

The standing baseline is the median of the aspects near their shorth median (the median of the densest half;
within twice `aspect_tol` of it), over the last `window` frames whose reference check passed. Turns push the aspects one way (+50 % seen side-on), bends
and sits the other (-37 %, -44 %); a plain median of every frame was pulled 10-20 % up by the turns of
`turns` (realistic, seed 9: 1.65-1.80 against a standing 1.50), and the standing frames after each turn
then looked foreshortened. The shorth stays on the standing cluster while it holds half the window; the
median of that cluster's members is steadier than the shorth alone (which, on the correlated box jitter of a
20 s flight, moved enough to flag a walking VIP's vest for a second: `low_battery`, ideal, band 0.99 -> 0.86).

A VIP turned sideways shows a narrower vest, so this source reads far, while the height sources do
not. Each source fails in a different posture, and the filter's `nearest` (the smallest credible
recent source, controllers/kalman.py) holds the d_min rules on whichever one is right.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Iterable

import numpy as np

from neo_flight.errors import EstimationError
from neo_flight.types import Box

__all__ = ["VestWidthEstimator", "VEST_WIDTH_METHOD", "shorth_median", "standing_baseline"]

#: The method name of this source (estimates, filter measurements, metrics).
VEST_WIDTH_METHOD = "vest_width"


def shorth_median(values: Iterable[float]) -> float:
    """The median of the shortest half of `values` (the shorth): their centre while up to half of them
    lie off to one side of it."""
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    h = n // 2 + 1
    if n < 3:
        return float(np.median(x))
    i = int(np.argmin(x[h - 1:] - x[:n - h + 1]))
    return float(np.median(x[i:i + h]))


def standing_baseline(values: Iterable[float], half_width: float) -> float:
    """The median of the values within `half_width` (a fraction) of their shorth median: the shorth finds the
    standing cluster, the median of its members is the steadier estimate of its centre."""
    x = np.asarray(list(values), dtype=float)
    loc = shorth_median(x)
    near = x[np.abs(x / loc - 1.0) <= half_width]
    return float(np.median(near)) if near.size else loc


class VestWidthEstimator:
    """Learns the vest's width while the VIP stands and gives distances from the box's width."""

    def __init__(self, window: int = 450, min_samples: int = 30, aspect_tol: float = 0.08) -> None:
        if window < 1 or min_samples < 1 or min_samples > window:
            raise ValueError(f"need 1 <= min_samples ({min_samples}) <= window ({window})")
        if not aspect_tol > 0.0:
            raise ValueError(f"aspect_tol must be > 0, got {aspect_tol}")
        self.window, self.min_samples, self.aspect_tol = int(window), int(min_samples), float(aspect_tol)
        self._aspects: deque[float] = deque(maxlen=self.window)
        self._widths: deque[float] = deque(maxlen=self.window)
        self._width: float | None = None
        #: The shorth median of `_aspects`, kept until the next box joins them (the pipeline asks `posture` and
        #: then `observe` of every frame: one median of up to `window` values per frame, not two).
        self._aspect_median: float | None = None

    @property
    def width_times_focal(self) -> float | None:
        """The learned vest width times the focal length (W * f, m px), or None before `min_samples`."""
        return self._width

    def aspect_change(self, box: Box) -> float:
        """The box's aspect (h/w) against its standing baseline (module doc), minus 1 (0 before any box): below
        -`aspect_tol` the vest is foreshortened (bending, sitting), above +`aspect_tol` narrowed (turned)."""
        if not self._aspects:
            return 0.0
        if self._aspect_median is None:
            self._aspect_median = standing_baseline(self._aspects, 2.0 * self.aspect_tol)
        return box.aspect / self._aspect_median - 1.0

    def standing(self, box: Box) -> bool:
        """Whether the box's aspect (h/w) lies within `aspect_tol` of its standing baseline."""
        return abs(self.aspect_change(box)) <= self.aspect_tol

    def posture(self, box: Box) -> str:
        """"standing", "foreshortened" (shorter than it stands: the height sources read far) or
        "narrowed" (narrower: turned, this source reads far), from `aspect_change`."""
        return self.posture_of(self.aspect_change(box))

    def posture_of(self, change: float) -> str:
        """`posture` from an `aspect_change` already taken."""
        if change < -self.aspect_tol:
            return "foreshortened"
        return "narrowed" if change > self.aspect_tol else "standing"

    def observe(self, box: Box, reference_m: float | None, frame_width: int, *, reliable: bool) -> bool:
        """Fold in one frame's vest box and its height-based distance; True when it became a width sample.

        Every reliable box cut by neither side of the frame joins the aspect baseline (a lasting change of how
        the vest sits is learned once the reference check rebases on it, pipeline_identity.REBASE_S); only a
        standing, reliable frame with a finite reference is a width sample."""
        if box.reaches_side(frame_width, frac=0.0) or not (box.width > 0.0 and box.height > 0.0):
            return False
        accept = (reliable and reference_m is not None and math.isfinite(reference_m) and reference_m > 0.0
                  and self.standing(box))
        if reliable:
            self._aspects.append(box.aspect)
            self._aspect_median = None
        if not accept:
            return False
        self._widths.append(box.width * float(reference_m))
        if len(self._widths) >= self.min_samples:
            self._width = float(np.median(self._widths))
        return True

    def distance(self, box: Box, frame_width: int) -> float:
        """Forward distance, m, from the box's width; EstimationError when it cannot be read."""
        if self._width is None:
            raise EstimationError(f"vest width not learned yet ({len(self._widths)} of {self.min_samples} samples)")
        if box.reaches_side(frame_width, frac=0.0):
            raise EstimationError("vest box cut by a side of the frame: its width is not the vest's")
        if not box.width > 0.0:
            raise EstimationError(f"vest box has no width ({box.as_tuple()})")
        return self._width / box.width
