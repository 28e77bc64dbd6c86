"""Obstacle bands around the VIP (paper §2): imminent <= 1.5 m, caution 1.5-5.5 m.

Both the VIP and each obstacle are placed on the ground plane of the camera frame
(x right, z forward; y, the height, is ignored). The VIP's heading is taken to be
the drone's (paper §2 assumption), i.e. +z, so for an obstacle at (x_o, z_o) and the
VIP at (x_v, z_v): `ahead = z_o - z_v`, `lateral = x_o - x_v` (positive right).

Persistence: an obstacle is raised at a level after `enter_k` of its last `enter_n`
frames reached that level, and lowered or cleared after `clear_frames` consecutive frames
below it; hysteresis widens a band's outer edge for a hazard already in it. So one
noisy frame neither raises nor clears a hazard, and a distance jittering across a
band edge does not chatter. Caution is raised only after `CAUTION_RUN_FRAMES` observations in a
row, and not from nothing while the VIP's reference is unreliable (bending, sitting).

The VIP's position is `safety.zone_reference.vip_reference` of the scene's VIP estimates; tracks,
their identity and smoothing are `safety.zone_tracks`, their evidence `safety.zone_evidence`.

The VIP's own walk: obstacles are measured relative to the VIP, who walks on between two frames. Given the
VIP's ground speed u (`VipTrack.ground_speed`, the VIP filter's own state) and each frame's capture time, a
track's smoothed position moves u * (time since its last observation) nearer along the heading before the new
frame is folded in (a static world seen from a walking VIP), so the smoothing does not lag the VIP's walk.
An object that walks with the VIP reads that lag nearer instead (0.15 m at 1.2 m/s and 15 Hz), the safe side.
Flown over 150 realistic flights of 2026-12-24 (issue 14; seven scenarios and a walk past a bystander, a
bicycle and a scooter close to the path, seeds 0-19): imminent episodes cued in time 0.95 -> 0.975 and
0.95 -> 1.00 (`obstacles`), 25 -> 28 of 30 (the walk), `parked_cars` 0.95 -> 1.00; wrong cues at most 0.8 a
minute. Positions are not predicted on to the decision time across the perception delay: the fused ranges
then read two-wheelers and cars 0.16-0.19 m near (median), and wrong cues were 2-5 times as many.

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

from neo_flight.config import ZonesConfig, checked_section
from neo_flight.errors import InvalidInputError
from neo_flight.types import Hazard, ObjectEstimate
from safety.zone_evidence import TrackEvidence, class_family, nearest_lateral
from safety.zone_reference import vip_reference
from safety.zone_tracks import ZoneTrack as _Track
from safety.zone_tracks import match_tracks

__all__ = ["HazardZones", "ZoneUpdate", "Transition", "classify", "walk_speed", "TRANSITION_KINDS", "SIDES",
           "CAUTION_RUN_FRAMES", "MAX_WALK_SPEED_MPS"]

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
#: A caution is raised only after this many observations in a row in the caution band (issue 14).
#: Caution objects are 7-10 m from the camera, where the fused range errs by ~0.8 m a frame and
#: its errors persist for seconds; a caution is advice, not an alarm, so it waits for the evidence.
#: Imminent (k of n) is not delayed.
#: Replayed over 15 realistic flights: wrong cues 8 -> 5, every caution episode still cued (12 of
#: 39 within 0.5 s of its start against 16).
CAUTION_RUN_FRAMES = 6
#: The VIP's walk is predicted at no more than this, m/s (a brisk walk; a filter speed beyond it is noise),
#: and never below 0: a static object is never moved farther than measured.
MAX_WALK_SPEED_MPS = 2.5


def walk_speed(vip_speed_mps: float | None) -> float:
    """The VIP's speed the zones move their tracks by, m/s: 0 when unknown, else clipped to [0, MAX_WALK_SPEED_MPS]."""
    try:
        u = 0.0 if vip_speed_mps is None else float(vip_speed_mps)
    except (TypeError, ValueError):
        return 0.0
    return min(MAX_WALK_SPEED_MPS, max(0.0, u)) if math.isfinite(u) else 0.0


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


class HazardZones:
    """Per-frame obstacle -> VIP bands with persistence, hysteresis and identity across frames."""

    def __init__(self, config: ZonesConfig | None = None, *, caution_run_frames: int = CAUTION_RUN_FRAMES) -> None:
        self.config = checked_section(config or ZonesConfig(), "safety.zones")
        c = self.config
        self._k, self._n, self._m = c.enter_k, c.enter_n, c.clear_frames
        self._caution_run = max(1, int(caution_run_frames))
        self._reference_reliable = True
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

    def update(self, t: float, vip: ObjectEstimate | Sequence[ObjectEstimate] | None,
               obstacles: Sequence[ObjectEstimate], vip_reliable: bool = True, *,
               capture_t: float | None = None, vip_speed_mps: float | None = None) -> ZoneUpdate:
        """Place the VIP and obstacles on the ground plane, band them, and report changes.

        `vip`: the scene's VIP estimates (the reference is chosen among them: safety.zone_reference),
        or one estimate taken as it is; `vip_reliable`: whether the vest-based estimates place the VIP
        (`safety.zone_reference.vest_reference_reliable`); `capture_t`: when the estimates' frame was
        captured (default t); `vip_speed_mps`: the VIP's ground speed along the heading (None: not known, the
        tracks are not moved; module doc, "the VIP's own walk")."""
        self.stats["frames"] += 1
        u = walk_speed(vip_speed_mps)
        tc = float(capture_t) if capture_t is not None and math.isfinite(capture_t) else float(t)
        vip_xz = self._vip_position(t, vip, vip_reliable)
        self._reference_reliable = bool(vip_reliable)
        if vip_xz is None:
            self.stats["vip_unknown"] += 1
            transitions = self._clear_all(t)
            self._current = []
            return ZoneUpdate(t, [], transitions, vip_known=False)

        points, dropped, behind = self._candidates(obstacles, vip_xz)
        matched = match_tracks(self._tracks, points, self.config.match_radius_m)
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
                advance = u * (tc - tr.t_obs) if tc > tr.t_obs else 0.0
                tr.t_obs = tc
                raw = self._observe(tr, *tr.smooth(p[3], p[4], advance))
            self._step_level(tr, raw, t, transitions)
        for p in points:
            if p[6] is None:  # unmatched: a new tentative track
                tr = _Track(self._next_id, p[0], p[1], p[2], t, t, deque(maxlen=self._n), box=p[7],
                            evidence=TrackEvidence(self.config.confirm_score, self._k), t_obs=tc)
                self._next_id += 1
                self._evidence(tr, p)
                raw = self._observe(tr, *tr.smooth(p[3], p[4]))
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
    def _vip_position(self, t: float, vip: ObjectEstimate | Sequence[ObjectEstimate] | None,
                      reliable: bool = True) -> tuple[float, float] | None:
        if vip is not None:
            xz = vip_reference(vip, reliable=reliable)
            if xz is not None:
                self._vip = xz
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
            whole_vehicle = class_family(est.detection.class_name) == "vehicle" and not est.side_cut
            lateral, ahead = nearest_lateral(est.span_x, x - xv, xv, est.span_at_edge_depth, whole_vehicle), z - zv
            d = math.hypot(lateral, ahead)
            if d > self._track_range:
                continue
            if ahead < -self._hyst:
                behind += 1  # still tracked briefly so a passed hazard clears cleanly
            b = est.detection.box
            points.append([est.detection.class_name, x, z, lateral, ahead, d, None, (b.x1, b.y1, b.x2, b.y2),
                           est.detection.score, est.consistent])
        return points, dropped, behind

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
        if tr.confirmed and not tr.supported:
            # kept alive only by unsupported detections (a ghost in its box): let it clear, and never raise it
            # again on them (a cleared track re-raised by the same ghost cued "car, half a metre")
            raw = 0
        tr.hist.append(raw)
        tr.caution_run = tr.caution_run + 1 if raw >= 1 else 0
        hist = tr.hist
        up = 0
        if sum(1 for s in hist if s >= 2) >= self._k:
            up = 2
        elif sum(1 for s in hist if s >= 1) >= self._k and tr.caution_run >= self._caution_run:
            up = 1
        old = tr.level
        if up == 1 and old == 0 and not self._reference_reliable:
            # the VIP bends or sits: the reference is Neo's (safety.zone_reference), ~20 % off, and a VIP
            # who has stopped walks into nothing 5 m away; no new caution then (imminent still rises)
            up = 0
        if up > old and not tr.confirmed:
            up = old  # not (yet) confirmed as a real object: never raised (safety.zone_evidence)
        if up > old and tr.evidence is not None and not tr.evidence.supported_within(self._k):
            up = old  # the frames voting for it are a ghost's that inherited the track (safety.zone_evidence)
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
