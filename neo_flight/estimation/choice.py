"""Which estimate places an obstacle: Neo inside its calibrated range, Geometric where Neo extrapolates.

Neo's line d = m*score + s is fitted at 2-4 m (paper §4.3). Far beyond that, the depth network's
affine-ambiguous inverse depth bends the score, and Neo places far objects much too near
(seen in the simulator: a bystander 11 m away at 5.8 m, a cue 5 m early). The pinhole model
with a class-height prior has no such range limit. So: the preferred method's estimate, unless
it is Neo's, beyond `trusted_max_m`, and Geometric contradicts it by more than `max_ratio`
(either way: a Geometric estimate much nearer wins too, which errs on the side of a warning).
"""
from __future__ import annotations

from typing import Iterable, Sequence

from neo_flight.types import ObjectEstimate

__all__ = ["choose_estimate", "choose_per_detection", "NEO_TRUSTED_MAX_M", "MAX_DISAGREEMENT"]

#: Neo is trusted up to this distance (its 2-4 m calibration range and a margin).
NEO_TRUSTED_MAX_M = 5.0
#: Beyond it, a Geometric estimate this many times farther (or nearer) overrules Neo.
MAX_DISAGREEMENT = 1.5


def choose_estimate(estimates: Sequence[ObjectEstimate], preferred: str = "neo", *,
                    trusted_max_m: float = NEO_TRUSTED_MAX_M, max_ratio: float = MAX_DISAGREEMENT) -> ObjectEstimate | None:
    """One estimate for one detected object from its per-method estimates."""
    if not estimates:
        return None
    by_method = {e.method: e for e in estimates}
    first = by_method.get(preferred) or estimates[0]
    geo = by_method.get("geometric")
    # Only where Neo itself says "beyond my calibration": a truncated obstacle close by, which
    # Geometric over-estimates (paper §6), keeps Neo's distance.
    if first.method == "neo" and geo is not None and first.distance > trusted_max_m:
        lo, hi = sorted((first.distance, geo.distance))
        if lo > 0 and hi / lo > max_ratio:
            return geo
    return first


def choose_per_detection(estimates: Iterable[ObjectEstimate], preferred: str = "neo") -> list[ObjectEstimate]:
    """`choose_estimate` for every detection in a scene (estimates grouped by their detection)."""
    groups: dict[int, list[ObjectEstimate]] = {}
    for e in estimates:
        groups.setdefault(id(e.detection), []).append(e)
    out = []
    for group in groups.values():
        chosen = choose_estimate(group, preferred)
        if chosen is not None:
            out.append(chosen)
    return out
