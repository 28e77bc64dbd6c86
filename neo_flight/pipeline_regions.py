"""Box regions for Neo: the part of an obstacle's box the VIP does not cover.

Neo's LT takes the nearest pixels of a box; where the VIP stands in front of an obstacle, those
are the VIP's. `unoccluded_part` keeps the largest strip of the box outside the VIP's (grown) box.
"""
from __future__ import annotations

from neo_flight.types import Box

__all__ = ["unoccluded_part", "VIP_MASK_MARGIN"]


def unoccluded_part(box: Box, occluder: Box, min_fraction: float = 0.3) -> Box | None:
    """The largest sub-rectangle of `box` outside `occluder` (the VIP, nearer than any obstacle
    seen past them), or None when that leaves less than `min_fraction` of the box."""
    ix1, iy1 = max(box.x1, occluder.x1), max(box.y1, occluder.y1)
    ix2, iy2 = min(box.x2, occluder.x2), min(box.y2, occluder.y2)
    if ix2 <= ix1 or iy2 <= iy1:
        return box
    strips = [
        (box.x1, box.y1, ix1, box.y2),  # left of the occluder
        (ix2, box.y1, box.x2, box.y2),  # right
        (box.x1, box.y1, box.x2, iy1),  # above
        (box.x1, iy2, box.x2, box.y2),  # below
    ]
    best = max(strips, key=lambda r: max(0.0, r[2] - r[0]) * max(0.0, r[3] - r[1]))
    area = max(0.0, best[2] - best[0]) * max(0.0, best[3] - best[1])
    if area < min_fraction * box.area:
        return None
    return Box(*best)


#: The VIP's silhouette reaches past a detector's box by its jitter: mask this much more on each side.
VIP_MASK_MARGIN = (0.15, 0.05)


def _grown(box: Box, margin: tuple[float, float] = VIP_MASK_MARGIN) -> Box:
    mx, my = margin[0] * box.width, margin[1] * box.height
    return Box(box.x1 - mx, box.y1 - my, box.x2 + mx, box.y2 + my)
