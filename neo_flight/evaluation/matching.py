"""One-to-one matching of labelled objects to detector boxes: optimal by IoU, gated, class-compatible.

- Optimal: `scipy.optimize.linear_sum_assignment` maximises the summed IoU over the allowed
  (object, detection) pairs, so a poor match to one object can never take a good detection
  from another; a detection serves at most one object.
- Gated: a pair below `min_iou` (0.5, KITTI's and PASCAL's rule) is not a match at all.
- Class-compatible: `COMPATIBLE` lists, per KITTI type, the detector classes that may match it.
  A type not in the table (Misc, Tram, DontCare, ...) matches nothing.
- Cyclist: KITTI boxes a rider and their bicycle together, a COCO detector boxes them apart.
  Each person box that stands on a bicycle box (the person's lower half overlaps the bicycle
  and they overlap horizontally) also forms a composite "cyclist" candidate, the union of the
  two boxes, which consumes both detections. Composites compete with the single boxes; where
  the optimum uses a composite and one of its parts elsewhere, the lower-IoU composite is
  dropped and the assignment solved again, so the result stays one-to-one in detections.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from neo_flight.types import Box, Detection

__all__ = ["COMPATIBLE", "CYCLIST_CLASS", "Match", "cyclist_composites", "match_objects"]

#: Class name of a composite rider + bicycle candidate.
CYCLIST_CLASS = "cyclist"

#: KITTI type -> detector classes (COCO names) that may match it; unlisted types match nothing.
COMPATIBLE: dict[str, tuple[str, ...]] = {
    "Pedestrian": ("person",),
    "Person_sitting": ("person",),
    "Cyclist": (CYCLIST_CLASS, "person", "bicycle"),
    "Car": ("car",),
    "Van": ("car", "truck"),
    "Truck": ("truck",),
}


@dataclass(frozen=True)
class Match:
    """The detection (or composite) matched to object `index`, with its IoU; det None = unmatched."""

    index: int
    detection: Detection | None
    iou: float
    #: Indices into the detection list this match consumes (two for a composite cyclist).
    parts: tuple[int, ...] = ()
    #: Best IoU of any compatible candidate, matched or not (for "not detected" notes).
    best_iou: float = 0.0


def _stands_on(person: Box, bike: Box) -> bool:
    ox = min(person.x2, bike.x2) - max(person.x1, bike.x1)
    lower = Box(person.x1, person.y1 + 0.5 * person.height, person.x2, person.y2)
    oy = min(lower.y2, bike.y2) - max(lower.y1, bike.y1)
    return ox >= 0.5 * min(person.width, bike.width) and oy > 0


def cyclist_composites(dets: Sequence[Detection]) -> list[tuple[Detection, tuple[int, int]]]:
    """Every (person ∪ bicycle) candidate and the two detection indices it consumes."""
    out = []
    for i, p in enumerate(dets):
        if p.class_name != "person":
            continue
        for j, b in enumerate(dets):
            if b.class_name == "bicycle" and _stands_on(p.box, b.box):
                u = Box(min(p.box.x1, b.box.x1), min(p.box.y1, b.box.y1), max(p.box.x2, b.box.x2),
                        max(p.box.y2, b.box.y2))
                out.append((Detection(u, CYCLIST_CLASS, min(p.score, b.score)), (i, j)))
    return out


def _solve(iou: np.ndarray) -> list[tuple[int, int]]:
    from scipy.optimize import linear_sum_assignment

    if iou.size == 0:
        return []
    rows, cols = linear_sum_assignment(iou, maximize=True)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if iou[r, c] > 0]


def match_objects(boxes: Sequence[Box], types: Sequence[str], dets: Sequence[Detection],
                  min_iou: float = 0.5, compatible: dict[str, tuple[str, ...]] | None = None) -> list[Match]:
    """One `Match` per object (same order): optimal one-to-one by IoU, gated at `min_iou`."""
    table = COMPATIBLE if compatible is None else compatible
    cands: list[tuple[Detection, tuple[int, ...]]] = [(d, (i,)) for i, d in enumerate(dets)]
    if any(t == "Cyclist" for t in types):
        cands += [(d, parts) for d, parts in cyclist_composites(dets)]
    raw = np.zeros((len(boxes), len(cands)))
    for r, (box, typ) in enumerate(zip(boxes, types)):
        allowed = table.get(typ, ())
        for c, (d, parts) in enumerate(cands):
            if d.class_name in allowed and not (d.class_name == CYCLIST_CLASS and typ != "Cyclist"):
                raw[r, c] = box.iou(d.box)
    gated = np.where(raw >= min_iou, raw, 0.0)
    while True:
        pairs = _solve(gated)
        used: dict[int, list[tuple[int, int]]] = {}
        for r, c in pairs:
            for part in cands[c][1]:
                used.setdefault(part, []).append((r, c))
        clash = [ps for ps in used.values() if len(ps) > 1]
        if not clash:
            break
        # drop the weakest composite of the first clash, then solve again
        composite = [(gated[r, c], c) for r, c in clash[0] if len(cands[c][1]) > 1]
        gated[:, min(composite)[1]] = 0.0
    by_row = dict(pairs)
    out = []
    for r in range(len(boxes)):
        best = float(raw[r].max()) if raw.shape[1] else 0.0
        c = by_row.get(r)
        if c is None:
            out.append(Match(r, None, 0.0, (), best))
        else:
            out.append(Match(r, cands[c][0], float(raw[r, c]), cands[c][1], best))
    return out
