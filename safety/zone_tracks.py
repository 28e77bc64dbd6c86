"""Zone tracks (issue 14): one per obstacle, kept across frames by box overlap and ground distance,
with its position relative to the VIP smoothed over frames.

Identity: a detector's box for one object moves a few pixels between frames, while its estimated
ground position jumps with the range estimate (about 11 % a frame at 5 m on the realistic
profile: more than the 1 m match radius). So a detection joins a track of its class family when
its box overlaps the track's last box (IoU >= `MATCH_IOU`, the usual SORT-style gate) or its ground
position lies within the match radius; overlapping boxes are preferred.

Smoothing: the relative position (lateral, ahead) is smoothed exponentially with gain `ALPHA`
(~3 frames' memory at 30 fps); a single range outlier is held back (`ZoneTrack.smooth`). Between two
observations the smoothed position first moves nearer by the VIP's own walk (`advance_m`, the static-world
model: what the VIP walks towards comes nearer at the VIP's speed), so the memory adds no lag to it.
Tried and dropped: an alpha-beta filter predicting the position from the capture time to the
decision time (perception is 0.2-0.3 s late). Replayed over 15 realistic flights its rate
estimate was noise-driven: wrong cues 13 -> 20 for one more imminent episode cued in time.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from safety.zone_evidence import TrackEvidence, class_family

__all__ = ["ZoneTrack", "match_tracks", "box_iou", "MATCH_IOU", "ALPHA", "OUTLIER_FRAC", "OUTLIER_MIN_M"]

#: Box overlap that keeps a detection on a track whatever its range estimate says.
MATCH_IOU = 0.3
#: Weight of the newest frame in a track's smoothed position.
ALPHA = 0.35
#: Range outlier gate: a share of the object's range (3 sigma of the fused range's ~11 % a frame) ...
OUTLIER_FRAC = 0.33
#: ... and at least this, m.
OUTLIER_MIN_M = 1.0
#: Only a track observed more often than this has a position to call a measurement an outlier of
#: (a young track's first reading may be the outlier itself).
OUTLIER_AFTER_FRAMES = 3


def box_iou(a: tuple | None, b: tuple | None) -> float:
    """IoU of two (x1, y1, x2, y2) pixel boxes; 0 when either is None."""
    if a is None or b is None:
        return 0.0
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


@dataclass
class ZoneTrack:
    """One obstacle as the zones know it."""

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
    #: Smoothed relative position, m.
    s_lat: float = 0.0
    s_ahead: float = 0.0
    #: Measurements in a row held back as range outliers.
    outliers: int = 0
    #: Observations in a row at caution level or above.
    caution_run: int = 0
    #: Capture time of the last observation, s (NaN before the first).
    t_obs: float = math.nan

    @property
    def confirmed(self) -> bool:
        return self.evidence is None or self.evidence.confirmed

    @property
    def supported(self) -> bool:
        """Confirmed and lately supported (safety.zone_evidence): else it is let clear."""
        return self.evidence is None or self.evidence.supported

    def smooth(self, lateral: float, ahead: float, advance_m: float = 0.0) -> tuple[float, float, float]:
        """Fold in one measurement of the relative position; the smoothed (lateral, ahead, distance).

        `advance_m`: how far the VIP walked along the heading since the last observation; the smoothed position
        moves nearer by it first (a static object is that much nearer), so smoothing adds no lag to the walk.

        A measurement further from the smoothed position than `OUTLIER_FRAC` of the object's range
        (and at least `OUTLIER_MIN_M`) is held back: one such frame is a range outlier (the track
        keeps its box, so its identity, through it); a second in a row is a real move, taken as it is.
        Not before the track has `OUTLIER_AFTER_FRAMES` observations."""
        if self.evidence is None or self.evidence.frames <= 1:
            self.s_lat, self.s_ahead, self.outliers = lateral, ahead, 0
            return self.s_lat, self.s_ahead, math.hypot(self.s_lat, self.s_ahead)
        self.s_ahead -= advance_m
        if self.evidence.frames > OUTLIER_AFTER_FRAMES and \
                math.hypot(lateral - self.s_lat, ahead - self.s_ahead) > max(OUTLIER_MIN_M, OUTLIER_FRAC * self.z):
            self.outliers += 1
            if self.outliers >= 2:
                self.s_lat, self.s_ahead, self.outliers = lateral, ahead, 0
        else:
            self.outliers = 0
            self.s_lat += ALPHA * (lateral - self.s_lat)
            self.s_ahead += ALPHA * (ahead - self.s_ahead)
        return self.s_lat, self.s_ahead, math.hypot(self.s_lat, self.s_ahead)


def match_tracks(tracks: list[ZoneTrack], points: list, radius_m: float) -> dict[int, list]:
    """Greedy matching of candidate points to tracks of the same class family (module doc).

    A point is [class, x, z, lateral, ahead, distance, matched_track_id, box, ...]; the matched
    track's id is written into it. Returns {track id: point}."""
    if not tracks or not points:
        return {}
    pairs = []
    for tr in tracks:
        if tr.level > 0:
            # A hazard missed for a few frames may have moved further (drone and VIP walk on).
            radius = radius_m * (1.0 + 0.5 * min(tr.missed, 2))
        else:
            # A tentative track needs a tight match: random one-frame clutter rarely lines up twice.
            radius = 0.5 * radius_m
        fam = class_family(tr.class_name)
        for j, p in enumerate(points):
            if class_family(p[0]) != fam:
                continue
            d = math.hypot(p[1] - tr.x, p[2] - tr.z)
            iou = box_iou(tr.box, p[7]) if tr.missed <= 2 else 0.0
            if d > radius and iou < MATCH_IOU:
                continue
            pairs.append((-iou if iou >= MATCH_IOU else 0.0, d, j, tr.id))
    pairs.sort()
    out: dict[int, list] = {}
    for _, _, j, tid in pairs:
        p = points[j]
        if p[6] is not None or tid in out:
            continue
        p[6] = tid
        out[tid] = p
    return out
