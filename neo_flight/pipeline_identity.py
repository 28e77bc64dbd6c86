"""Which vest is the VIP's: the VIP track, re-ID, and the choice among several vests (issue 14).

`VipIdentity` owns the VIP track (the last VIP boxes and their reliable aspects) and the enrolled
re-ID embedding; `Perception` asks it, per frame, which detections are the VIP's vest and person.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np

from neo_flight.config import ModelsConfig
from neo_flight.errors import InvalidInputError, NeoFlightError
from neo_flight.estimation import canonical_class
from neo_flight.perception.vest import VEST_CLASS
from neo_flight.types import Box, Detection, Frame

__all__ = ["DOMINANT_RATIO", "PERSON_CLASSES", "TRACK_TIMEOUT_S", "REBASE_S", "Identified", "VipIdentity",
           "VipTrack", "dominant_vest", "holder_index"]

log = logging.getLogger("neo_flight.pipeline")

#: Before the first VIP track, a vest box this many times taller than every other is the VIP's.
DOMINANT_RATIO = 2.0
#: Detector classes that are people (a VIP candidate when they hold the vest).
PERSON_CLASSES = ("person", "pedestrian", "bystander", "vip person")
#: A person box holds a vest when at least this share of the vest box lies inside it.
_CONTAIN_FRAC = 0.8
#: Track cost (centre shift in box heights + |log size ratio|) beyond which a vest is not the VIP.
_JUMP_COST = 1.0
#: Candidates whose identity costs differ by less than this are ambiguous.
_AMBIGUITY_MARGIN = 0.35
#: The VIP track is forgotten after this long unseen, s.
TRACK_TIMEOUT_S = 2.0
#: After this long continuously unreliable, the posture baseline is rebuilt, s.
REBASE_S = 5.0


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


def _jump_cost(box: Box, ref: Box) -> float:
    """How far `box` lies from the track's `ref` box: centre shift in ref heights + |log height ratio|."""
    (cx, cy), (rx, ry) = box.center, ref.center
    return math.hypot(cx - rx, cy - ry) / ref.height + abs(math.log(box.height / ref.height))


def holder_index(vest: Box, persons: list[Detection]) -> int | None:
    """Index of the person box holding the vest (tightest horizontally centred), or None."""
    best, best_cost = None, math.inf
    for i, p in enumerate(persons):
        ix = max(0.0, min(vest.x2, p.box.x2) - max(vest.x1, p.box.x1))
        iy = max(0.0, min(vest.y2, p.box.y2) - max(vest.y1, p.box.y1))
        if ix * iy < _CONTAIN_FRAC * vest.area:
            continue
        cost = abs(vest.center[0] - p.box.center[0]) / p.box.width + p.box.area / max(vest.area, 1.0) * 1e-3
        if cost < best_cost:
            best, best_cost = i, cost
    return best


@dataclass
class VipTrack:
    """Where the VIP was last seen, and the posture baseline the reliability check compares against."""

    vest: Box
    person: Box | None
    t: float
    #: Recent reliable aspects (h/w) of the vest box and of the untruncated person box.
    vest_aspects: deque = field(default_factory=lambda: deque(maxlen=15))
    person_aspects: deque = field(default_factory=lambda: deque(maxlen=15))
    unreliable_since: float | None = None


@dataclass(frozen=True)
class Identified:
    """One frame's identity answer: the VIP's vest and person detections (None: not seen), the person
    indices that are not obstacles (the VIP, or every vest holder when ambiguous), and why ambiguous."""

    vest: Detection | None
    person: Detection | None
    withheld: frozenset[int]
    ambiguous: bool
    reason: str


class VipIdentity:
    """The VIP's identity across frames (see module doc)."""

    def __init__(self, models: ModelsConfig, reid: Any = None) -> None:
        self.reid = reid
        self.reid_embedding: np.ndarray | None = None
        self.reid_threshold = models.reid_threshold
        self.track: VipTrack | None = None
        #: Whether a VIP track ever existed (before it, `dominant_vest` picks the VIP among several vests).
        self.ever_tracked = False
        self._vip_classes = {canonical_class(VEST_CLASS), canonical_class(models.vip_class)}
        self._person_classes = {canonical_class(c) for c in PERSON_CLASSES}

    def enroll(self, frame: Frame | np.ndarray, box: Box) -> np.ndarray:
        """Store the VIP's re-ID embedding from their person box in a calibration frame."""
        if self.reid is None:
            raise InvalidInputError("no re-ID model configured (models.reid): nothing to enroll")
        self.reid_embedding = self.reid.embed(frame, box)
        return self.reid_embedding

    def split(self, dets: list[Detection]) -> tuple[list[Detection], list[Detection], list[Detection]]:
        """(vests, persons, others); the same vest from two detectors is kept once (the better one)."""
        vests, persons, others = [], [], []
        for d in dets:
            c = canonical_class(d.class_name)
            if d.is_vip or c in self._vip_classes:
                vests.append(d)
            elif c in self._person_classes:
                persons.append(d)
            else:
                others.append(d)
        vests.sort(key=lambda d: -d.score)
        unique: list[Detection] = []
        for v in vests:
            if all(v.box.iou(u.box) < 0.6 for u in unique):
                unique.append(v)
        return unique, persons, others

    def _costs(self, frame: Frame, cands: list[tuple[Detection, int | None]], persons: list[Detection]
               ) -> tuple[list[float], list[float | None]]:
        """Per candidate: the track cost (+ the re-ID cost) and the re-ID similarity (None: not measured)."""
        track = self.track
        costs, sims = [], []
        for v, hi in cands:
            cost = 0.0
            if track is not None:
                # The vest itself must fit the VIP's vest track, not only the person box that holds it: a
                # stranger crossing close in front holds (contains) a far vest in their big box, which then
                # sits where the VIP's person box was (second_vest: 1 frame taken for the VIP, issue 13).
                cost += _jump_cost(v.box, track.vest)
                if hi is not None and track.person is not None:
                    cost = max(cost, _jump_cost(persons[hi].box, track.person))
            sim = None
            if self.reid_embedding is not None and self.reid is not None and frame.image is not None:
                box = persons[hi].box if hi is not None else v.box
                try:
                    sim = float(np.dot(self.reid.embed(frame, box), self.reid_embedding))
                    cost += 2.0 * (1.0 - sim)
                except (NeoFlightError, ValueError, cv2.error) as exc:
                    log.debug("re-ID failed: %s", exc)
            costs.append(cost)
            sims.append(sim)
        return costs, sims

    def identify(self, frame: Frame, vests: list[Detection], persons: list[Detection]) -> Identified:
        """Which vest (and its holder) is the VIP's in this frame; see `Identified`."""
        track = self.track
        if track is not None and frame.t - track.t > TRACK_TIMEOUT_S:
            track = self.track = None
        if not vests:
            # The vest is hidden but the person at the VIP's last box is still the VIP, not an obstacle.
            withheld = set()
            if track is not None and track.person is not None:
                withheld = {i for i, p in enumerate(persons) if p.box.iou(track.person) >= 0.5}
            return Identified(None, None, frozenset(withheld), False, "")
        cands = [(v, holder_index(v.box, persons)) for v in vests]
        if len(cands) == 1 and self.reid_embedding is None and track is None:
            v, hi = cands[0]
            return Identified(v, persons[hi] if hi is not None else None,
                              frozenset({hi} if hi is not None else ()), False, "")
        costs, sims = self._costs(frame, cands, persons)
        order = sorted(range(len(cands)), key=lambda i: costs[i])
        best = order[0]
        ambiguous, reason = False, ""
        thr = self.reid_threshold
        if sims[best] is not None and sims[best] < thr:
            ambiguous, reason = True, f"re-ID similarity {sims[best]:.2f} of the best VIP candidate is below {thr:.2f}"
        elif track is not None and costs[best] > _JUMP_COST:
            # the only (or best) vest is far from where the VIP just was: a stranger in a vest, or the
            # VIP reappearing elsewhere; hold until the track times out rather than follow a stranger
            ambiguous, reason = True, (f"the best vest candidate jumps from the VIP's track (cost {costs[best]:.2f} "
                                       f"> {_JUMP_COST})")
        elif len(cands) > 1:
            have_cue = track is not None or any(s is not None for s in sims)
            dom = None if have_cue or self.ever_tracked else dominant_vest(cands)
            if dom is not None:
                best = dom  # issue 14: before the first track, the VIP is the one standing in front
            elif not have_cue:
                ambiguous, reason = True, (f"{len(cands)} vest candidates and no VIP track or re-ID to choose "
                                           "between them")
            elif costs[order[1]] - costs[best] < _AMBIGUITY_MARGIN:
                ambiguous, reason = True, (f"{len(cands)} vest candidates fit the VIP track almost equally "
                                           f"(costs {costs[best]:.2f} vs {costs[order[1]]:.2f})")
        v, hi = cands[best]
        # When ambiguous, no vest holder is reported as an obstacle: the supervisor holds instead.
        withheld = {h for _, h in cands if h is not None} if ambiguous else ({hi} if hi is not None else set())
        return Identified(v, persons[hi] if hi is not None else None, frozenset(withheld), ambiguous, reason)

    def update_track(self, t: float, vest: Box, person: Box | None, reliable: bool, w: int, h: int) -> None:
        """Move the VIP track to this frame's boxes; reliable frames extend the posture baseline."""
        track = self.track
        if track is None:
            track = self.track = VipTrack(vest, person, t)
            self.ever_tracked = True
        track.vest, track.person, track.t = vest, person, t
        if reliable:
            track.vest_aspects.append(vest.aspect)
            if person is not None and not person.touches_edge(w, h, 2.0):
                track.person_aspects.append(person.aspect)
            track.unreliable_since = None
        elif track.unreliable_since is None:
            track.unreliable_since = t
        elif t - track.unreliable_since > REBASE_S:
            # A long new posture: rebuild the baseline from here rather than flag it forever.
            track.vest_aspects.clear()
            track.person_aspects.clear()
            track.unreliable_since = None
