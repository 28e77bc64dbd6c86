"""The height sources' doubt and the stopped-VIP witness, for the VIP filter's `nearest` (controllers/kalman.py).

The doubt: a frame's height readings (Regression, Geometric) are in doubt when one comes with `may_read_far` (a
foreshortened or cut vest box, a blurred crop; `not reliable` where the field is None) or the frame is not the
identified VIP's. The heights are in doubt while at least `neo_doubt_fraction` of their frames of the last
`neo_doubt_window_s` were, or the last `neo_doubt_consecutive` were (the onset of a bend). A bend or a sit, the
postures that make every box source read far (the vest leans away), holds it; a turn narrows the vest, fools only
the width, and does not put the heights in doubt.

The stopped-VIP witness (`stop_witness`): when the heights come into doubt, the witness is the distance the VIP
would be at had they walked on at the filtered speed until the doubt's first flagged frame and then stopped: the
filter's last undoubted state before that frame, moved by the VIP's speed to that frame and by the drone's own
flight since. People stop to bend or to sit, and the box sources then read far: at the bend onsets of
`adversarial` seeds 10 and 26 (realistic) all four sources, Neo too, read 0.3-0.6 m far while the drone flew on
at 1.2 m/s and came within 2.00 and 1.99 m. The witness holds while the doubt does and is dropped after
`neo_doubt_consecutive` undoubted frames in a row. It errs near by the VIP's own stopping distance.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from typing import Callable, Sequence

from neo_flight.config import FilterConfig
from neo_flight.types import VipMeasurement

__all__ = ["HeightDoubt", "HEIGHT_SOURCES", "STOP_ANCHOR_HISTORY_S", "may_read_far"]

log = logging.getLogger(__name__)

#: The box sources a bend or a sit fools (the vest box shortens, they read far); a turn narrows the box and fools
#: the width instead.
HEIGHT_SOURCES = ("regression", "geometric")

#: The filter states (t, d, u) of the undoubted frames of the last this many seconds are kept: the witness anchors
#: on the newest one before a doubt's first flagged frame.
STOP_ANCHOR_HISTORY_S = 1.0


def may_read_far(m: VipMeasurement) -> bool:
    """Whether a height reading puts the heights in doubt: its `may_read_far`, else (None) not reliable."""
    flag = getattr(m, "may_read_far", None)
    return (not m.reliable) if flag is None else bool(flag)


class HeightDoubt:
    """The doubt window over the height sources' frames and the stopped-VIP witness (module doc)."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        #: (t, in doubt) of the recent frames with height readings.
        self._frames: deque[tuple[float, bool]] = deque()
        self._run = 0
        self._run_start: float | None = None
        self._clear_run = 0
        #: The last time the heights were in doubt.
        self.doubt_t: float | None = None
        #: Filter states (t, d, u) of the recent undoubted frames; the anchor (t, d at t had the VIP stopped).
        self._calm: deque[tuple[float, float, float]] = deque()
        self._anchor: tuple[float, float] | None = None

    def forget_states(self) -> None:
        """The filter re-initialised: its earlier states describe another state of affairs."""
        self._calm.clear()

    @property
    def anchored(self) -> bool:
        return self._anchor is not None

    @property
    def clear(self) -> bool:
        """The last `neo_doubt_consecutive` height frames came undoubted."""
        return self._clear_run >= self.config.neo_doubt_consecutive

    def in_doubt(self, t: float) -> bool:
        """Whether the heights were in doubt within `neo_doubt_hold_s` of t."""
        return self.doubt_t is not None and t - self.doubt_t <= self.config.neo_doubt_hold_s

    def note(self, t: float, measurements: Sequence[VipMeasurement], is_vip: bool,
             state: tuple[float, float, float] | None) -> None:
        """Fold in one frame's readings at t; `state` is the filter's (t, d, u) before them (None: none yet)."""
        heights = [m for m in measurements if m.source in HEIGHT_SOURCES]
        try:
            t = float(t)
        except (TypeError, ValueError):
            return
        if not heights or not math.isfinite(t):
            return
        c = self.config
        doubted = (not is_vip) or any(may_read_far(m) for m in heights)
        frames = self._frames
        frames.append((t, doubted))
        while frames and frames[0][0] < t - c.neo_doubt_window_s:
            frames.popleft()
        if doubted:
            if self._run == 0:
                self._run_start = t
            self._run += 1
            self._clear_run = 0
        else:
            self._run = 0
            self._clear_run += 1
        flagged = [ft for ft, f in frames if f]
        # a lasting flag (a bend, a sit), or its onset: jitter alone rarely flags this many frames in a row
        by_run = self._run >= c.neo_doubt_consecutive
        if (flagged and len(flagged) >= c.neo_doubt_fraction * len(frames)) or by_run:
            self.doubt_t = t if self.doubt_t is None else max(self.doubt_t, t)
            if c.stop_witness and self._anchor is None:
                first = flagged[0] if flagged else t
                if by_run and self._run_start is not None:
                    first = min(first, self._run_start)
                self._anchor_before(first)
        if self._anchor is not None and self.clear:
            log.debug("VIP stop witness released at t=%.2f", t)
            self._anchor = None
        if not doubted and self._anchor is None and state is not None:
            self._calm.append(state)
        while self._calm and self._calm[0][0] < t - STOP_ANCHOR_HISTORY_S:
            self._calm.popleft()

    def _anchor_before(self, first: float) -> None:
        before = [x for x in self._calm if x[0] < first]
        if not before:
            return
        t_a, d_a, u_a = before[-1]
        self._anchor = (t_a, d_a + u_a * (first - t_a))
        log.debug("VIP stop witness anchored: %.2f m at t=%.2f (doubt from t=%.2f)", d_a, t_a, first)

    def witness(self, t: float, displacement: Callable[[float, float], float]) -> float | None:
        """The witness at t (`displacement(t0, t1)`: how far the drone flew towards the VIP), None unanchored."""
        if self._anchor is None:
            return None
        t_a, d_a = self._anchor
        return d_a - displacement(t_a, t)
