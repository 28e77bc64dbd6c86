"""Obstacle bands around the VIP (paper §2): imminent <= 1.5 m, caution 1.5-5.5 m.

Both the VIP and each obstacle are placed on the ground plane of the camera frame
(x right, z forward; y, the height, is ignored). The VIP's heading is taken to be
the drone's (paper §2 assumption), i.e. +z, so for an obstacle at (x_o, z_o) and the
VIP at (x_v, z_v): `ahead = z_o - z_v`, `lateral = x_o - x_v` (positive right).

Persistence: an obstacle is raised at a level after `enter_k` of its last `enter_n`
frames reached that level, and lowered or cleared after `clear_m` consecutive frames
below it; hysteresis widens a band's outer edge for a hazard already in it. So one
noisy frame neither raises nor clears a hazard, and a distance jittering across a
band edge does not chatter.

VIP unseen: the last VIP position is kept for `vip_hold_s`; after that there is no
reference to measure from, every hazard is cleared and no hazards are reported
until the VIP is seen again (the supervisor holds and cues "guidance lost" then).
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

from neo_flight.config import ZonesConfig
from neo_flight.errors import InvalidInputError
from neo_flight.types import Hazard, ObjectEstimate
from safety.zone_evidence import TrackEvidence, class_family, nearest_lateral

__all__ = ["HazardZones", "ZoneUpdate", "Transition", "classify", "TRANSITION_KINDS", "SIDES"]

log = logging.getLogger(__name__)

TRANSITION_KINDS = ("raised", "escalated", "de-escalated", "cleared")
#: Side of an obstacle relative to the VIP's heading ("behind" obstacles are never hazards).
SIDES = ("left", "ahead", "right")
#: Severity index -> level name.
_LEVELS = (None, "caution", "imminent")
_SEVERITY = {None: 0, "caution": 1, "imminent": 2}
#: A raised hazard that goes undetected keeps its level this long, s: detectors miss in bursts
#: (occlusion, blur), and clearing it would re-raise it - a new cue - when it is seen again.
_COAST_S = 0.5
#: ... once its identity is established: seen on this many frames.
_COAST_MIN_FRAMES = 5
#: Weight of the newest frame in a track's smoothed position (~3 frames' memory, 0.1 s at 30 fps).
_SMOOTH = 0.35


def classify(distance_to_vip: float, bands: ZonesConfig | tuple[float, float] | None = None) -> str | None:
    """Band of an obstacle-to-VIP distance: "imminent", "caution" or None (edges inclusive).

    `bands` is a `ZonesConfig` or an (imminent_m, caution_m) pair; default (1.5, 5.5).
    """
    if bands is None:
        imminent, caution = 1.5, 5.5
    elif isinstance(bands, ZonesConfig):
        imminent, caution = bands.imminent_m, bands.caution_m
    else:
        imminent, caution = (float(b) for b in bands)
    try:
        d = float(distance_to_vip)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"distance_to_vip must be a number, got {distance_to_vip!r}") from exc
    if not math.isfinite(d) or d < 0:
        raise InvalidInputError(f"distance_to_vip must be finite and >= 0, got {distance_to_vip!r}")
    if d <= imminent:
        return "imminent"
    if d <= caution:
        return "caution"
    return None


@dataclass(frozen=True)
class Transition:
    """A change of one hazard's level between two frames."""

    kind: str  # raised | escalated | de-escalated | cleared
    hazard: Hazard
    t: float
    #: Level before the change (None for "raised").
    previous_level: str | None = None


@dataclass(frozen=True)
class ZoneUpdate:
    """One frame's result: current hazards (most severe, then nearest, first) and changes."""

    t: float
    hazards: list[Hazard]
    transitions: list[Transition]
    #: False when no VIP position (seen or held) was available: no hazards can be measured.
    vip_known: bool = True
    #: Obstacle estimates dropped this frame for bad values (non-finite position).
    dropped: int = 0
    #: Obstacles behind the VIP this frame (never hazards).
    behind: int = 0


@dataclass
class _Track:
    id: int
    class_name: str
    x: float
    z: float
    first_seen: float
    last_seen: float
    hist: deque
    level: int = 0
    below: int = 0
    missed: int = 0
    lateral: float = 0.0
    ahead: float = 0.0
    distance: float = 0.0
    in_corridor: bool = True
    side: str = "ahead"
    box: tuple | None = None
    #: Identity and confirmation evidence (safety.zone_evidence); None: always confirmed.
    evidence: TrackEvidence | None = None
    s_lat: float = 0.0
    s_ahead: float = 0.0

    @property
    def confirmed(self) -> bool:
        return self.evidence is None or self.evidence.confirmed


class HazardZones:
    """Per-frame obstacle -> VIP bands with persistence, hysteresis and identity across frames."""

    def __init__(self, config: ZonesConfig | None = None) -> None:
        self.config = config or ZonesConfig()
        c = self.config
        self._k, self._n, self._m = c.enter_k, c.enter_n, c.clear_m
        self._hyst = c.hysteresis_m
        self._half_corridor = None if c.corridor_width_m is None else 0.5 * c.corridor_width_m
        # Obstacles farther than this from the VIP cannot reach a band within a frame: not tracked.
        self._track_range = c.caution_m + c.hysteresis_m + c.match_radius_m
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._vip: tuple[float, float] | None = None
        self._vip_t = -math.inf
        self._current: list[Hazard] = []
        #: Running counters: frames, dropped (bad input), raised, cleared, vip_unknown frames.
        self.stats: dict[str, int] = {"frames": 0, "dropped": 0, "raised": 0, "cleared": 0, "vip_unknown": 0}

    # ------------------------------------------------------------------ public
    def current(self) -> list[Hazard]:
        """The hazards of the last update."""
        return list(self._current)

    def reset(self) -> None:
        """Forget every track (a new mission)."""
        self._tracks.clear()
        self._vip = None
        self._vip_t = -math.inf
        self._current = []

    def update(self, t: float, vip: ObjectEstimate | None, obstacles: Sequence[ObjectEstimate]) -> ZoneUpdate:
        """Place the VIP and obstacles on the ground plane, band them, and report changes."""
        self.stats["frames"] += 1
        vip_xz = self._vip_position(t, vip)
        if vip_xz is None:
            self.stats["vip_unknown"] += 1
            transitions = self._clear_all(t)
            self._current = []
            return ZoneUpdate(t, [], transitions, vip_known=False)

        points, dropped, behind = self._candidates(obstacles, vip_xz)
        matched = self._match(points)
        transitions: list[Transition] = []
        for tr in self._tracks:
            p = matched.get(tr.id)
            if p is None:
                tr.missed += 1
                if tr.level > 0 and t - tr.last_seen <= _COAST_S and tr.evidence is not None \
                        and tr.evidence.frames >= _COAST_MIN_FRAMES:
                    continue  # a hazard unseen for a moment (a burst of misses) keeps its level and identity
                raw = 0
            else:
                tr.missed = 0
                tr.last_seen = t
                tr.x, tr.z, tr.box = p[1], p[2], p[7]
                self._evidence(tr, p)
                raw = self._observe(tr, *self._smoothed(tr, p))
            self._step_level(tr, raw, t, transitions)
        for p in points:
            if p[6] is None:  # unmatched: a new tentative track
                tr = _Track(self._next_id, p[0], p[1], p[2], t, t, deque(maxlen=self._n), box=p[7],
                            evidence=TrackEvidence(self.config.confirm_score, self._k))
                self._next_id += 1
                self._evidence(tr, p)
                raw = self._observe(tr, *self._smoothed(tr, p))
                self._tracks.append(tr)
                self._step_level(tr, raw, t, transitions)
        # Drop tracks that are inactive and have not been seen for a whole persistence window.
        self._tracks = [tr for tr in self._tracks if tr.level > 0 or tr.missed < self._n]
        hazards = [self._hazard(tr) for tr in self._tracks if tr.level > 0]
        hazards.sort(key=lambda h: (-_SEVERITY[h.level], h.distance_to_vip))
        self._current = hazards
        if dropped:
            self.stats["dropped"] += dropped
            log.debug("zones: dropped %d obstacle estimates with non-finite positions", dropped)
        return ZoneUpdate(t, hazards, transitions, True, dropped, behind)

    # ------------------------------------------------------------------ steps
    def _vip_position(self, t: float, vip: ObjectEstimate | None) -> tuple[float, float] | None:
        if vip is not None:
            x, _, z = vip.position
            if math.isfinite(x) and math.isfinite(z):
                self._vip = (float(x), float(z))
                self._vip_t = t
                return self._vip
            self.stats["dropped"] += 1
        if self._vip is not None and t - self._vip_t <= self.config.vip_hold_s:
            return self._vip
        return None

    def _candidates(self, obstacles: Sequence[ObjectEstimate], vip_xz: tuple[float, float]):
        """One entry per detected object (the configured method preferred), within tracking range.

        Entry: [class, x, z, lateral, ahead, distance, matched_track_id, box, score, consistent].
        Lateral is to the nearest point of the box's ground extent (`ObjectEstimate.span_x`), not its
        centre: a car's near corner, not its middle, is what the VIP walks into.
        """
        preferred = self.config.method
        chosen: dict[tuple, ObjectEstimate] = {}
        for est in obstacles:
            det = est.detection
            if det.is_vip:
                continue  # the VIP is never an obstacle
            key = (det.class_name, det.box.x1, det.box.y1, det.box.x2, det.box.y2)
            if key not in chosen or (est.method == preferred and chosen[key].method != preferred):
                chosen[key] = est
        xv, zv = vip_xz
        points = []
        dropped = behind = 0
        for est in chosen.values():
            x, _, z = est.position
            if not (math.isfinite(x) and math.isfinite(z)):
                dropped += 1
                continue
            lateral, ahead = nearest_lateral(est.span_x, x - xv, xv), z - zv
            d = math.hypot(lateral, ahead)
            if d > self._track_range:
                continue
            if ahead < -self._hyst:
                behind += 1  # still tracked briefly so a passed hazard clears cleanly
            b = est.detection.box
            points.append([est.detection.class_name, x, z, lateral, ahead, d, None, (b.x1, b.y1, b.x2, b.y2),
                           est.detection.score, est.consistent])
        return points, dropped, behind

    def _match(self, points: list) -> dict[int, list]:
        """Greedy nearest matching of points to tracks of the same class on the ground plane."""
        if not self._tracks or not points:
            return {}
        r = self.config.match_radius_m
        pairs = []
        for tr in self._tracks:
            if tr.level > 0:
                # A hazard missed for a few frames may have moved further (drone and VIP walk on).
                radius = r * (1.0 + 0.5 * min(tr.missed, 2))
            else:
                # A tentative track needs a tight match: random one-frame clutter rarely lines up twice.
                radius = 0.5 * r
            r2 = radius * radius
            fam = class_family(tr.class_name)
            for j, p in enumerate(points):
                if class_family(p[0]) != fam:
                    continue
                dx, dz = p[1] - tr.x, p[2] - tr.z
                d2 = dx * dx + dz * dz
                if d2 <= r2:
                    pairs.append((d2, j, tr.id))
        pairs.sort()
        out: dict[int, list] = {}
        for _, j, tid in pairs:
            p = points[j]
            if p[6] is not None or tid in out:
                continue
            p[6] = tid
            out[tid] = p
        return out

    @staticmethod
    def _smoothed(tr: _Track, p: list) -> tuple[float, float, float]:
        """(lateral, ahead, distance) of the track, exponentially smoothed over frames (`_SMOOTH`):
        per-frame depth noise would otherwise raise a band early on one low reading."""
        if tr.evidence is None or tr.evidence.frames <= 1:
            tr.s_lat, tr.s_ahead = p[3], p[4]
        else:
            tr.s_lat += _SMOOTH * (p[3] - tr.s_lat)
            tr.s_ahead += _SMOOTH * (p[4] - tr.s_ahead)
        return tr.s_lat, tr.s_ahead, math.hypot(tr.s_lat, tr.s_ahead)

    @staticmethod
    def _evidence(tr: _Track, p: list) -> None:
        if tr.evidence is not None:
            tr.evidence.observe(p[0], p[8], p[9])
            tr.class_name = tr.evidence.class_name

    def _observe(self, tr: _Track, lateral: float, ahead: float, d: float) -> int:
        """Raw severity of this frame's measurement, with hysteresis for the track's current level."""
        tr.lateral, tr.ahead, tr.distance = lateral, ahead, d
        lvl = tr.level
        c = self.config
        # Behind the VIP (along the heading): not a hazard; an active one keeps a hysteresis margin.
        if ahead < (-self._hyst if lvl > 0 else 0.0):
            tr.side = "left" if lateral < 0 else "right"
            tr.in_corridor = False
            return 0
        if abs(lateral) <= c.ahead_half_width_m:
            tr.side = "ahead"
        else:
            tr.side = "right" if lateral > 0 else "left"
        if d <= c.imminent_m + (self._hyst if lvl >= 2 else 0.0):
            raw = 2
        elif d <= c.caution_m + (self._hyst if lvl >= 1 else 0.0):
            raw = 1
        else:
            raw = 0
        if self._half_corridor is not None:
            tr.in_corridor = abs(lateral) <= self._half_corridor + (self._hyst if lvl > 0 else 0.0)
            if not tr.in_corridor and raw > 1:
                raw = 1  # well off the path: reported, never cued as imminent
        else:
            tr.in_corridor = True
        return raw

    def _step_level(self, tr: _Track, raw: int, t: float, out: list[Transition]) -> None:
        tr.hist.append(raw)
        hist = tr.hist
        up = 0
        if sum(1 for s in hist if s >= 2) >= self._k:
            up = 2
        elif sum(1 for s in hist if s >= 1) >= self._k:
            up = 1
        old = tr.level
        if up > old and not tr.confirmed:
            up = old  # not (yet) confirmed as a real object: never raised (safety.zone_evidence)
        if up > old:
            tr.level, tr.below = up, 0
            kind = "raised" if old == 0 else "escalated"
            if old == 0:
                self.stats["raised"] += 1
            out.append(Transition(kind, self._hazard(tr), t, _LEVELS[old]))
        elif raw < old:
            tr.below += 1
            if tr.below >= self._m:
                recent = list(hist)[-self._m:]
                new = max(recent)
                tr.level, tr.below = new, 0
                if new == 0:
                    self.stats["cleared"] += 1
                    out.append(Transition("cleared", self._hazard(tr, _LEVELS[old]), t, _LEVELS[old]))
                else:
                    out.append(Transition("de-escalated", self._hazard(tr), t, _LEVELS[old]))
        else:
            tr.below = 0

    def _clear_all(self, t: float) -> list[Transition]:
        out = []
        for tr in self._tracks:
            if tr.level > 0:
                self.stats["cleared"] += 1
                out.append(Transition("cleared", self._hazard(tr, _LEVELS[tr.level]), t, _LEVELS[tr.level]))
        self._tracks.clear()
        return out

    @staticmethod
    def _hazard(tr: _Track, level: str | None = None) -> Hazard:
        return Hazard(
            id=tr.id,
            class_name=tr.class_name,
            level=level or _LEVELS[tr.level] or "caution",
            distance_to_vip=tr.distance,
            side=tr.side,
            first_seen=tr.first_seen,
            last_seen=tr.last_seen,
            lateral=tr.lateral,
            ahead=tr.ahead,
            in_corridor=tr.in_corridor,
            track_id=tr.id,
            box=tr.box,
        )
