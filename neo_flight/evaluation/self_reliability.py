"""The pipeline's own reference-reliability check, for `neo-flight eval`'s `neo_rc` (issue 14).

`neo_rc_oracle` gates recalibration on the dataset's truth tags (bend, sit, truncated), which no
flight has. `neo_rc` gates it the way the flight pipeline does (`Perception._reliability`, paper
§5.6), from the VIP box alone: the box must not touch the frame edge, and its aspect (h/w) must not
differ by more than `reference_jump` from the median of its recent reliable aspects, nor its height
jump by more than that from the previous frame's. A posture held longer than `rebase_s` becomes the
new baseline (as in flight).
"""
from __future__ import annotations

from collections import deque

import numpy as np

from neo_flight.types import Box

__all__ = ["SelfReliability"]


class SelfReliability:
    """Per-sequence reliability of the VIP box, from the box alone (module doc)."""

    def __init__(self, reference_jump: float = 0.25, rebase_s: float = 5.0, history: int = 15) -> None:
        self.jump = float(reference_jump)
        self.rebase_s = float(rebase_s)
        self._aspects: deque = deque(maxlen=history)
        self._prev: Box | None = None
        self._unreliable_since: float | None = None

    def check(self, t: float, box: Box, width: float, height: float) -> bool:
        """Whether the reference (Regression on this box) is reliable at time t; updates the history."""
        ok = not box.touches_edge(width, height, margin=2.0)
        if self._aspects and abs(box.aspect / float(np.median(self._aspects)) - 1.0) > self.jump:
            ok = False
        if self._prev is not None and self._prev.height > 0 and abs(box.height / self._prev.height - 1.0) > self.jump:
            ok = False
        self._prev = box
        if ok:
            self._aspects.append(box.aspect)
            self._unreliable_since = None
        elif self._unreliable_since is None:
            self._unreliable_since = t
        elif t - self._unreliable_since > self.rebase_s:
            self._aspects.clear()
            self._unreliable_since = None
        return ok
