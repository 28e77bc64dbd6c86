"""Neo on a real depth network, on real KITTI frames: every method, label and detector boxes.

For every labelled Pedestrian, Cyclist and Car within `max_distance` (30 m; the truth is the
label's camera z), on label boxes and, with a detector, on matched detector boxes
(`matching.match_objects`: optimal one-to-one, IoU >= 0.5, class-compatible):

- `geometric` (class-height table; Cyclist from KITTI's own statistics, see below) and
  `geometric_star` (the label's 3D height);
- `depth[<n>]`: normalisation n on the projected LiDAR in metres (`depth[lt]` is `lt_lidar`);
- `depth_fixed_scale` (`depth_raw` in objects.csv): the network's own stereo metric scale,
  LT-normalised over the box, uncalibrated;
- `neo` and `neo[<n>]`: the network's depth-like scores through Neo's (m, s), calibrated
  leave-one-frame-out: on the clean label-box objects of the same class in every other frame
  (never the frame being evaluated), with the paper's best-pair selection (§4.3) over those
  objects' distances. Same class because the paper calibrates on the VIP, a person, and because
  the label z is the 3D box centre: a car's nearest surface sits up to 2 m before it, a
  pedestrian's 0.4 m, so a line fitted on cars reads pedestrians too far.
  `neo_all` is the same with every class's objects (more data, that bias included).
  Clean = KITTI's "moderate" difficulty: occlusion <= 1, truncation <= 0.30, box >= 25 px tall.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from neo_flight.errors import CalibrationError, EstimationError
from neo_flight.evaluation.kitti import KittiFrame, KittiObject, KittiObjectResult, _estimate_kitti_box, read_kitti
from neo_flight.types import Box

__all__ = ["EVAL_TYPES", "KITTI_CYCLIST_HEIGHT_M", "NeoFit", "KittiEval", "evaluate_kitti_neo", "is_clean",
           "kitti_heights"]

EVAL_TYPES = ("Pedestrian", "Cyclist", "Car")
#: Mean 3D height of KITTI's Cyclist labels (rider on a bicycle), m: the class-mean size of the
#: KITTI training labels (w 0.60, l 1.76, h 1.73 m) that SECOND and PointPillars use as their
#: Cyclist anchor. The two Cyclists of the shared frames are 1.86 and 1.72 m (mean 1.79).
KITTI_CYCLIST_HEIGHT_M = 1.73
#: KITTI "moderate" difficulty: the calibration objects.
CALIB_MAX_OCCLUDED, CALIB_MAX_TRUNCATED, CALIB_MIN_BOX_PX = 1, 0.30, 25.0


def kitti_heights(base: dict | None = None) -> dict[str, float]:
    """The Geometric class-height table with the KITTI Cyclist height added."""
    from neo_flight import estimation as est

    h = dict(base) if base is not None else dict(est.DEFAULT_CLASS_HEIGHTS)
    h.setdefault("cyclist", KITTI_CYCLIST_HEIGHT_M)
    return h


def is_clean(obj: KittiObject) -> bool:
    """KITTI's moderate difficulty: occlusion <= 1, truncation <= 0.3, box at least 25 px tall."""
    return obj.occluded <= CALIB_MAX_OCCLUDED and obj.truncated <= CALIB_MAX_TRUNCATED \
        and obj.box.height >= CALIB_MIN_BOX_PX


@dataclass(frozen=True)
class NeoFit:
    """Neo's (m, s) for one evaluated frame and normalisation, or why there is none."""

    m: float | None = None
    s: float | None = None
    pair: tuple[float, float] | None = None
    n_objects: int = 0
    reason: str = ""


@dataclass
class KittiEval:
    results: list[KittiObjectResult]
    #: (frame, KITTI type or "all") -> normalisation -> fit
    fits: dict[tuple[str, str], dict[str, NeoFit]]
    normalization: str
    frames: list[str]
    detector: str | None = None
    depth: str | None = None
    max_distance: float = 30.0
    notes: list[str] = field(default_factory=list)


@dataclass
class _Row:
    frame: KittiFrame
    obj: KittiObject
    index: int
    source: str
    box: Box | None
    class_name: str
    iou: float | None
    estimates: dict[str, float]
    notes: list[str]
    scores: dict[str, float] = field(default_factory=dict)


def _depth_values(row: _Row, dm: Any, metric: np.ndarray | None, est: Any) -> None:
    b = dm.to_map(row.box).clipped(dm.width, dm.height)
    if b is None:
        row.notes.append("box outside the depth map")
        return
    for n in est.NORMALIZATIONS:
        try:
            row.scores[n] = float(est.normalize_score(dm.scores, b, n))
        except EstimationError as exc:
            row.notes.append(f"neo[{n}]: {exc}")
    if metric is not None:
        row.estimates["depth_fixed_scale"] = float(est.normalize_score(metric, b, "lt"))


def _frame_rows(fr: KittiFrame, detector: Any, depth_model: Any, max_distance: float, min_iou: float,
                heights: dict, est: Any) -> list[_Row]:
    import cv2

    from neo_flight.evaluation.matching import match_objects

    image = cv2.imread(str(fr.image_path), cv2.IMREAD_COLOR)
    sparse = fr.depth_map() if fr.velodyne_path is not None else None
    dm = metric = None
    if depth_model is not None:
        dm = depth_model.infer(image)
        if getattr(depth_model, "nhwc", False):
            metric = depth_model.metric_depth(dm, fr.intrinsics.fx)
    wanted = [k for k, o in enumerate(fr.objects) if o.type in EVAL_TYPES and 0.0 < o.distance <= max_distance]
    rows = [_Row(fr, fr.objects[k], k, "label", fr.objects[k].box, fr.objects[k].class_name, None, {}, [])
            for k in wanted]
    if detector is not None:
        dets = list(detector.detect(image))
        # every labelled object takes part, so a far car keeps the detection that fits it best
        ms = match_objects([o.box for o in fr.objects], [o.type for o in fr.objects], dets, min_iou=min_iou)
        for k in wanted:
            m, o = ms[k], fr.objects[k]
            if m.detection is None:
                rows.append(_Row(fr, o, k, "detector", None, o.class_name, None, {},
                                 [f"not detected (best compatible IoU {m.best_iou:.2f}, gate {min_iou})"]))
            else:
                rows.append(_Row(fr, o, k, "detector", m.detection.box, m.detection.class_name, m.iou, {},
                                 [f"detected as {m.detection.class_name} {m.detection.score:.2f}"]))
    for r in rows:
        if r.box is None:
            continue
        e, notes = _estimate_kitti_box(fr, r.obj, r.box, r.class_name, sparse, est, heights)
        r.estimates.update(e)
        r.notes += notes
        if dm is not None:
            _depth_values(r, dm, metric, est)
    return rows


def _fit(frame_id: str, rows: Sequence[_Row], n: str, est: Any, typ: str | None = None) -> NeoFit:
    calib = [r for r in rows if r.source == "label" and r.frame.frame_id != frame_id and is_clean(r.obj)
             and n in r.scores and (typ is None or r.obj.type == typ)]
    if len(calib) < 2:
        what = f"clean {typ}" if typ else "clean"
        return NeoFit(n_objects=len(calib), reason=f"{len(calib)} {what} calibration object(s) in the other frames, "
                                                   f"need 2")
    samples: dict[float, list[float]] = {}
    for r in calib:
        samples.setdefault(round(r.obj.distance, 3), []).append(r.scores[n])
    try:
        pair, m, s, _ = est.select_calibration_pair(samples, min_separation=1.0)
    except CalibrationError as exc:
        return NeoFit(n_objects=len(calib), reason=str(exc))
    return NeoFit(float(m), float(s), (float(pair[0]), float(pair[1])), len(calib))


def evaluate_kitti_neo(root: str | Path, detector: Any = None, depth_model: Any = None,
                       frame_ids: Sequence[str] | None = None, max_distance: float = 30.0, min_iou: float = 0.5,
                       normalization: str = "lt", class_heights: dict | None = None,
                       progress: Callable[[int, int, str], None] | None = None) -> KittiEval:
    """Every method on every Pedestrian/Cyclist/Car within `max_distance` of a KITTI folder."""
    from neo_flight import estimation as est

    if normalization not in est.NORMALIZATIONS:
        raise CalibrationError(f"unknown normalisation {normalization!r}; choose from {list(est.NORMALIZATIONS)}")
    heights = kitti_heights(class_heights)
    frames = read_kitti(root, frame_ids)
    rows: list[_Row] = []
    for i, fr in enumerate(frames):
        if progress is not None:
            progress(i + 1, len(frames), fr.frame_id)
        rows += _frame_rows(fr, detector, depth_model, max_distance, min_iou, heights, est)
    fits: dict[tuple[str, str], dict[str, NeoFit]] = {}
    if depth_model is not None:
        for fr in frames:
            for typ in EVAL_TYPES:
                fits[(fr.frame_id, typ)] = {n: _fit(fr.frame_id, rows, n, est, typ) for n in est.NORMALIZATIONS}
            fits[(fr.frame_id, "all")] = {normalization: _fit(fr.frame_id, rows, normalization, est)}
    results = []
    for r in rows:
        notes = list(r.notes)
        if depth_model is not None and r.box is not None:
            for n, f in fits[(r.frame.frame_id, r.obj.type)].items():
                if f.m is None:
                    if n == normalization:
                        notes.append(f"neo: not calibratable: {f.reason}")
                elif n in r.scores:
                    v = f.m * r.scores[n] + f.s
                    r.estimates[f"neo[{n}]"] = v
                    if n == normalization:
                        r.estimates["neo"] = v
            fa = fits[(r.frame.frame_id, "all")][normalization]
            if fa.m is not None and normalization in r.scores:
                r.estimates["neo_all"] = fa.m * r.scores[normalization] + fa.s
        box = r.box.as_tuple() if r.box is not None else r.obj.box.as_tuple()
        results.append(KittiObjectResult(r.frame.frame_id, r.obj.type, r.class_name, r.obj.distance, r.obj.height,
                                         r.obj.occluded, r.source, box, r.iou, r.estimates, tuple(notes),
                                         r.obj.truncated, r.index))
    return KittiEval(results, fits, normalization, [f.frame_id for f in frames],
                     str(getattr(detector, "path", "")) or None, str(getattr(depth_model, "path", "")) or None,
                     max_distance)
