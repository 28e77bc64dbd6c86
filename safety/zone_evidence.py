"""Track-level evidence for the hazard zones (issue 14): identity across confusable classes, the
nearest ground point of a box, and when a track is confirmed enough to become a hazard.

Frame-to-frame persistence (k of n) stops one-frame clutter, not a false positive that repeats at
one place for seconds. A track is therefore *confirmed* only when, over its life:

- it has been observed on at least `min_frames` frames;
- at least one of its detections scored `confirm_score` or more (ByteTrack's rule, Zhang et al.
  2022: tracks are born only from high-confidence detections; low-confidence ones only extend them);
- where Neo and Geometric both placed it (`ObjectEstimate.consistent` not None), they agreed on at
  least as many frames as they disagreed (a box with nothing of its size behind it - Neo reads the
  ground under it, Geometric places it far away - is the usual false positive).

A confirmed track must also keep being *supported*: at least one of its last `SUPPORT_FRAMES`
observations scored `confirm_score` or had Neo and Geometric agree. A persistent false positive
(a low-score box that stays at one place in the image, nothing of its size behind it) otherwise
inherits a real object's confirmed track when that object passes through its box, and keeps it
raised long after the object has gone. An unsupported track is held at level 0 (cleared, never
raised again) until a supported observation comes.

A raise or an escalation needs support among the observations that vote for it (`supported_within`
the last `enter_k`): a ghost that inherits a confirmed track is not supported, so it cannot take the
track from caution to imminent in the ~0.7 s before the track's support runs out.

Detectors confuse bicycle with motorcycle and car with truck from frame to frame; a track keeps its
identity across such a family (`class_family`) and reports its majority class.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

__all__ = ["class_family", "TrackEvidence", "nearest_lateral", "SUPPORT_FRAMES"]

#: Observations (about 1 s of perception results) over which a confirmed track needs support.
SUPPORT_FRAMES = 20

#: Classes a detector confuses with each other: one track across them.
_FAMILIES = {
    "bicycle": "two_wheeler", "motorcycle": "two_wheeler", "scooter": "two_wheeler",
    "car": "vehicle", "truck": "vehicle", "bus": "vehicle",
    "person": "person", "pedestrian": "person", "bystander": "person",
}


def class_family(name: str) -> str:
    """The identity family of a detector class (itself when not a known confusable class)."""
    return _FAMILIES.get(str(name).lower(), str(name).lower())


def nearest_lateral(span: tuple[float, float] | None, centre_lateral: float, x_vip: float,
                    at_edge_depth: bool = False, whole_vehicle: bool = False) -> float:
    """Signed lateral offset (m) from the VIP's path to the nearest point of the object's ground
    extent; 0 when the path runs through it.

    `at_edge_depth`: `span` is the object's own extent (neo_flight/estimation/lateral_extent.py), used as it
    is. Otherwise `span` holds the box edges placed at the object's measured (near) depth. For an object seen
    obliquely the edge nearer the path is often its far end, at a greater depth, so the edge at the
    near depth over-states how far the object reaches towards the path; the box centre under-states
    it. The estimate is the midpoint of the two (the extent at half width), except for `whole_vehicle`.

    `whole_vehicle`: a car, truck or bus whose box no side of the frame cuts; its box edges at the near depth are
    used as they are. Measured over 50 realistic flights (`obstacles`, `default`, `adversarial` and two walks past
    cars parked 1.3 and 1.5 m from the path, seeds 0-9), on cars within 3 m of the VIP, the zones' distance minus
    the true footprint distance: whole boxes read +0.25 m (median; p10 -0.03, p90 +0.55) by the midpoint, too
    far, and -0.06 m (p10 -0.33, p90 +0.29) by the edges; boxes cut by a side read +0.01 m by the midpoint and
    -0.24 m by the edges (the visible part's near depth is then at the cut side, not at the edge towards the
    path). Two-wheelers and people read -0.08 and +0.06 m by the midpoint, and keep it."""
    if span is None:
        return centre_lateral
    lo, hi = sorted(span)
    if at_edge_depth or whole_vehicle:
        lo, hi = lo - x_vip, hi - x_vip
    else:
        c = centre_lateral + x_vip
        lo, hi = 0.5 * (lo + c) - x_vip, 0.5 * (hi + c) - x_vip
    if lo <= 0.0 <= hi:
        return 0.0
    return lo if lo > 0.0 else hi


@dataclass
class TrackEvidence:
    """What a zone track has shown so far (module doc)."""

    confirm_score: float
    min_frames: int
    frames: int = 0
    best_score: float = 0.0
    agree: int = 0
    disagree: int = 0
    classes: Counter = field(default_factory=Counter)
    confirmed: bool = False
    recent: deque = field(default_factory=lambda: deque(maxlen=SUPPORT_FRAMES))

    def observe(self, class_name: str, score: float | None, consistent: bool | None) -> None:
        self.frames += 1
        self.classes[class_name] += 1
        if score is not None:
            self.best_score = max(self.best_score, float(score))
        self.recent.append((score is not None and float(score) >= self.confirm_score) or consistent is True)
        if consistent is True:
            self.agree += 1
        elif consistent is False:
            self.disagree += 1
        if not self.confirmed:
            self.confirmed = (self.frames >= self.min_frames and self.best_score >= self.confirm_score
                              and self.agree >= self.disagree)

    @property
    def supported(self) -> bool:
        """Confirmed, and supported by a confident or agreeing observation lately (module doc)."""
        return self.confirmed and any(self.recent)

    def supported_within(self, n: int) -> bool:
        """Whether one of the last `n` observations was confident or had its estimators agree."""
        recent = self.recent
        return any(recent[i] for i in range(max(0, len(recent) - int(n)), len(recent)))

    @property
    def class_name(self) -> str:
        return self.classes.most_common(1)[0][0] if self.classes else ""
