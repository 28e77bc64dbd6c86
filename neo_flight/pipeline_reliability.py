"""Whether this frame's VIP reference can be trusted: posture and truncation (paper §5.6), and blur.

Regression and Geometric read the vest box's size, so a bending, sitting or truncated VIP makes them
wrong; a blurred crop makes every box unsteady. Both checks only flag: the estimators still run and
the VIP filter decides what a flagged measurement is worth.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from neo_flight.pipeline_identity import VipTrack
from neo_flight.types import Box, Frame

__all__ = ["EDGE_MARGIN_PX", "is_blurred", "reference_reliability"]

#: A box within this many pixels of the frame edge is truncated.
EDGE_MARGIN_PX = 2.0


def reference_reliability(vest: Box, person: Box | None, w: int, h: int, track: VipTrack | None,
                          jump: float) -> tuple[bool, str]:
    """(reliable, why not): the vest box (the reference's input) must not touch the frame edge, and
    neither the vest box nor the (untruncated) person box may jump by more than `jump` (a fraction) in
    aspect or height against the VIP track."""
    reasons = []
    if vest.touches_edge(w, h, margin=EDGE_MARGIN_PX):
        reasons.append("vest box truncated at the frame edge")
    if track is not None:
        pairs = [("vest", vest, track.vest, track.vest_aspects)]
        if person is not None and track.person is not None and not person.touches_edge(w, h, EDGE_MARGIN_PX) \
                and not track.person.touches_edge(w, h, EDGE_MARGIN_PX):
            pairs.append(("person", person, track.person, track.person_aspects))
        for name, box, prev, aspects in pairs:
            if aspects:
                base = float(np.median(aspects))
                if abs(box.aspect / base - 1.0) > jump:
                    reasons.append(f"{name} box aspect {box.aspect:.2f} vs {base:.2f} (bending or sitting)")
            if abs(box.height / prev.height - 1.0) > jump:
                reasons.append(f"{name} box height jumped {prev.height:.0f} -> {box.height:.0f} px")
    return not reasons, "; ".join(reasons)


def is_blurred(frame: Frame, box: Box, threshold: float) -> bool:
    """Whether the crop of `box` is blurred: the variance of its Laplacian is below `threshold`."""
    img = frame.image
    if img is None:
        return False
    b = box.clipped(img.shape[1], img.shape[0])
    if b is None:
        return False
    crop = img[int(b.y1):int(math.ceil(b.y2)), int(b.x1):int(math.ceil(b.x2))]
    if crop.shape[0] < 3 or crop.shape[1] < 3:
        return False
    grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY) if crop.ndim == 3 else crop
    # The variance of the Laplacian, in C. The 3x3 Laplacian of uint8 lies in [-1020, 1020], so 16-bit
    # output is exact and 3x cheaper than float64 (meanStdDev accumulates in double either way).
    _, std = cv2.meanStdDev(cv2.Laplacian(grey, cv2.CV_16S))
    return float(std[0, 0]) ** 2 < threshold
