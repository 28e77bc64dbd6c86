"""Whether this frame's VIP reference can be trusted: posture and truncation (paper §5.6), and blur.

Regression and Geometric read the vest box's size, so a bending, sitting or truncated VIP makes them
wrong; a blurred crop makes every box unsteady. Both checks only flag: the estimators still run and
the VIP filter decides what a flagged measurement is worth.

Which way a flag errs matters to the 2 m rule: a box that got shorter or was cut (a bend, a sit, the frame
edge) makes the height sources read *far*, and puts them in doubt for the filter's `nearest`
(controllers/kalman.py); a box that only got narrower against the baseline (h/w up: a VIP turned sideways,
or standing up again from a posture the baseline had learned) leaves the vest's height, and so the height
sources, right or reading far only through Regression's width term, never near.
"""
from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from neo_flight.pipeline_identity import VipTrack
from neo_flight.types import Box, Frame

__all__ = ["EDGE_MARGIN_PX", "ReferenceCheck", "is_blurred", "reference_check", "reference_reliability"]

#: A box within this many pixels of the frame edge is truncated.
EDGE_MARGIN_PX = 2.0


@dataclasses.dataclass(frozen=True)
class ReferenceCheck:
    """One frame's reference check: whether it passed, why not, and whether a failure can make the height
    sources read far (module doc); a check failed only by narrowed boxes has `may_read_far` False."""

    reliable: bool
    why: str
    may_read_far: bool


def reference_reliability(vest: Box, person: Box | None, w: int, h: int, track: VipTrack | None,
                          jump: float) -> tuple[bool, str]:
    """(reliable, why not) of `reference_check`."""
    check = reference_check(vest, person, w, h, track, jump)
    return check.reliable, check.why


def reference_check(vest: Box, person: Box | None, w: int, h: int, track: VipTrack | None,
                    jump: float) -> ReferenceCheck:
    """The vest box (the reference's input) must not touch the frame edge, and neither the vest box nor the
    (untruncated) person box may jump by more than `jump` (a fraction) in aspect or height against the VIP
    track."""
    reasons = []
    far = False  # a reason that can make the height sources read far
    if vest.touches_edge(w, h, margin=EDGE_MARGIN_PX):
        reasons.append("vest box truncated at the frame edge")
        far = True
    if track is not None:
        pairs = [("vest", vest, track.vest, track.vest_aspects)]
        if person is not None and track.person is not None and not person.touches_edge(w, h, EDGE_MARGIN_PX) \
                and not track.person.touches_edge(w, h, EDGE_MARGIN_PX):
            pairs.append(("person", person, track.person, track.person_aspects))
        for name, box, prev, aspects in pairs:
            if aspects:
                base = float(np.median(aspects))
                change = box.aspect / base - 1.0
                if change < -jump:
                    reasons.append(f"{name} box aspect {box.aspect:.2f} vs {base:.2f} (bending or sitting)")
                    far = True
                elif change > jump:
                    reasons.append(f"{name} box aspect {box.aspect:.2f} vs {base:.2f} (narrowed: turned, or "
                                   "standing up)")
            if abs(box.height / prev.height - 1.0) > jump:
                reasons.append(f"{name} box height jumped {prev.height:.0f} -> {box.height:.0f} px")
                far = True  # either way: a box that jumps is not a measurement to vouch for
    return ReferenceCheck(not reasons, "; ".join(reasons), far)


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
