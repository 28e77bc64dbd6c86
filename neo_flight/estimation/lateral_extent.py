"""An obstacle's lateral extent from its own depth pixels (issue 14: the parked car cued "imminent").

A box's edges placed at the object's near depth say where the box is, not where the object is. A car
parked beside the path and seen from behind is the case that matters: its side facing the path is a vertical
plane at lateral L, running from its rear (the near depth z_n) to its front (z_f). Every pixel of that side
images it at its own depth z, at the image column u = cx + fx L / z, so x = z (u - cx) / fx = L for each of
them; the box's edge towards the path is the front corner, and placed at z_n it reads L z_n / z_f, a metre or
more nearer the path than the car is. So each pixel here is placed at its own Neo depth
(z = m * score + s, the flight's calibration) and the extent is read off those laterals.

- Only the upper `rows_frac` of the box: its lower part images the ground beside the object, which is
  nearer the path than the object is (an over-call, never an under-call, but no information either).
- Each edge is a percentile of the laterals near the extreme, not the extreme itself (the 5th on the left,
  the 95th on the right): the extremes are single pixels of depth noise or of depth bled across the edge.
  The edge nearer the path is then close to the object's extreme towards it. 15 % read the parked car of
  `obstacles` 0.1-0.2 m too far from the path and cued its imminent episode 0.66 s late; 5 % cued it in time.
- Background pixels inside the box lie beyond the object: at a greater depth their lateral is further from
  the optical axis, so they never pull an edge towards the path.
"""
from __future__ import annotations

import math

import numpy as np

from neo_flight.types import Box

__all__ = ["pixel_lateral_span", "SPAN_ROWS_FRAC", "SPAN_PERCENTILE"]

#: Upper share of the box whose pixels place the extent (below: the ground beside the object).
SPAN_ROWS_FRAC = 0.6
#: Percentile of the pixels' laterals read as each edge, on the path's side (module doc).
SPAN_PERCENTILE = 5.0


def pixel_lateral_span(scores: np.ndarray, map_box: Box, m: float, s: float, *, px_per_map_px: float,
                       cx: float, fx: float, rows_frac: float = SPAN_ROWS_FRAC,
                       percentile: float = SPAN_PERCENTILE, stride: int = 1) -> tuple[float, float] | None:
    """(left, right) lateral x (m, camera frame, x right) of the object in `map_box` (depth-map pixels) of
    `scores` (depth-like, larger = farther), each pixel at its depth m * score + s; `px_per_map_px` scales a
    map column to frame pixels, `cx`, `fx` are the frame's intrinsics; `stride` reads every stride-th row and
    column (as `estimation.stride` does for the LT score). None when the box holds too few pixels, a non-finite
    score or a depth <= 0."""
    h, w = scores.shape
    box = map_box.clipped(w, h)
    if box is None or not (math.isfinite(fx) and fx > 0.0):
        return None
    r0 = int(math.floor(box.y1))
    r1 = max(r0 + 1, int(math.ceil(box.y1 + rows_frac * box.height)))
    c0, c1 = int(math.floor(box.x1)), int(math.ceil(box.x2))
    step = max(1, int(stride))
    block = np.asarray(scores[r0:r1:step, c0:c1:step], dtype=np.float64)
    if block.size < 4 or not np.all(np.isfinite(block)):
        return None
    z = m * block + s
    if not np.all(z > 0.0):
        return None
    u = (np.arange(c0, c1, step, dtype=np.float64) + 0.5) * px_per_map_px
    lateral = z * ((u - cx) / fx)[None, :]
    lo, hi = np.percentile(lateral, [percentile, 100.0 - percentile])
    return float(lo), float(hi)
