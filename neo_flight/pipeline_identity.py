"""Choosing the VIP among several vests before any VIP track exists (issue 14)."""
from __future__ import annotations

from typing import Sequence

__all__ = ["DOMINANT_RATIO", "dominant_vest"]

#: Before the first VIP track, a vest box this many times taller than every other is the VIP's.
DOMINANT_RATIO = 2.0


def dominant_vest(cands: Sequence[tuple]) -> int | None:
    """Index of the vest candidate `(vest detection, holder)` whose box is `DOMINANT_RATIO` times taller
    than any other's: at take-off the VIP stands in front of the drone at the follow distance (the
    enrolment position); a bystander's vest that much smaller is someone farther away. None: no such vest."""
    heights = [v.box.height for v, _ in cands]
    if len(heights) < 2:
        return None
    i = max(range(len(heights)), key=heights.__getitem__)
    others = [h for j, h in enumerate(heights) if j != i]
    return i if heights[i] >= DOMINANT_RATIO * max(others) else None
