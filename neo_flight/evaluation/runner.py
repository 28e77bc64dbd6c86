"""Calibrate on the calibration subset the way the paper does, then evaluate every method on the rest.

Calibration subset (paper §5.4): static-VIP frames of one VIP in the calibration scene
(AM_Simple), `frames_per_distance` frames at each calibration distance, spread evenly over that
distance's frames. Regression fits on 2/3/4 m; Neo chooses its pair among 2-4 m (§4.3); Geometric
uses the class-height table and each frame's focal length; Geometric* the labelled true heights.
None of those frames is evaluated.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from neo_flight.errors import CalibrationError, EstimationError
from neo_flight.evaluation.dataset import FrameLabel, LabelledDataset, ObjectLabel
from neo_flight.evaluation.metrics import EstimateRecord, distance_bin
from neo_flight.evaluation.self_reliability import SelfReliability
from neo_flight.types import Box

__all__ = [
    "METHODS",
    "EvalOptions",
    "Calibration",
    "EvalResults",
    "calibration_subset",
    "calibrate",
    "evaluate",
    "map_box",
    "Progress",
]

log = logging.getLogger(__name__)

#: Every method the runner knows. `neo` = static calibration only (Neo-noRC); `neo_rc` = with
#: dynamic recalibration gated by the pipeline's own reliability checks (as in flight,
#: `self_reliability`); `neo_rc_oracle` = the same gated by the truth tags (bend, sit, truncated);
#: `depth_fixed_scale` = one global depth scale from another scene.
METHODS = ("regression", "geometric", "geometric_star", "neo", "neo_rc", "neo_rc_oracle", "depth_fixed_scale",
           "normalizations")
_RC_METHODS = ("neo_rc", "neo_rc_oracle")

#: Adversarial tags that make the Regression reference unreliable for recalibration (paper §6.6).
UNRELIABLE_REFERENCE_TAGS = ("bend", "sit", "truncated")

Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class EvalOptions:
    methods: tuple[str, ...] = METHODS
    calibration_scene: str = "AM_Simple"
    #: Object id of the calibration VIP; None = the first VIP id seen in the calibration scene.
    calibration_vip: str | None = None
    regression_distances: tuple[float, ...] = (2.0, 3.0, 4.0)
    neo_distances: tuple[float, ...] = (2.0, 2.5, 3.0, 3.5, 4.0)
    frames_per_distance: int = 10
    regression_features: tuple[str, ...] = ("w", "h", "area")
    normalization: str = "lt"
    min_separation: float = 1.0
    window: int = 5
    window_s: float = 5.0
    alpha: float = 0.75
    tau: float = 0.30
    fps: float = 30.0
    seed: int = 0
    #: Scene whose ground truth gives the fixed-scale baseline its one global scale; None = the first
    #: scene (sorted) other than the calibration scene. Frames of that scene are not scored for it.
    fixed_scale_scene: str | None = None
    class_heights: Mapping[str, float] | None = None


@dataclass
class Calibration:
    """What calibration produced, and on which frames."""

    frame_indices: set[int]
    vip_id: str | None
    regression: Any = None
    neo_pair: tuple[float, float] | None = None
    neo_m: float | None = None
    neo_s: float | None = None
    neo_pair_table: Any = None
    neo_calib_scores: list[float] = field(default_factory=list)
    neo_calib_distances: list[float] = field(default_factory=list)
    #: normalisation -> (m, s) for the §4.2 study (each strategy calibrated on its own scores).
    norm_coefficients: dict[str, tuple[float, float]] = field(default_factory=dict)
    fixed_scale: float | None = None
    fixed_scale_scene: str | None = None
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        reg = self.regression
        reg_json = None
        if reg is not None:
            reg_json = {k: getattr(reg, k) for k in ("a", "b", "c", "intercept") if hasattr(reg, k)}
        return {
            "frames": len(self.frame_indices),
            "vip_id": self.vip_id,
            "regression": reg_json,
            "neo": None if self.neo_m is None else {"pair": self.neo_pair, "m": self.neo_m, "s": self.neo_s,
                                                     "n_o": len(self.neo_calib_scores)},
            "normalization_coefficients": {k: list(v) for k, v in self.norm_coefficients.items()},
            "fixed_scale": None if self.fixed_scale is None else {"scale": self.fixed_scale,
                                                                   "scene": self.fixed_scale_scene},
            "notes": list(self.notes),
        }


@dataclass
class EvalResults:
    records: list[EstimateRecord]
    calibration: Calibration
    options: EvalOptions
    #: reason -> count of estimates that could not be made (unknown class, empty depth region, ...).
    skipped: dict[str, int] = field(default_factory=dict)
    #: Per recalibrated sequence: times at which Neo refitted (m, s).
    recalibrations: dict[str, list[float]] = field(default_factory=dict)
    dataset_meta: dict[str, Any] = field(default_factory=dict)


def map_box(box: Box, frame: FrameLabel, depth: np.ndarray) -> Box:
    """A frame-pixel box in the depth array's pixels (the map is scaled to the frame), clipped to it."""
    h, w = depth.shape
    b = box.scaled(w / frame.intrinsics.width, h / frame.intrinsics.height).clipped(w, h)
    if b is None:
        raise EstimationError(f"box {box.as_tuple()} lies outside the depth map")
    return b


def _vip_id(o: ObjectLabel) -> str:
    return o.object_id or "vip"


def calibration_subset(ds: LabelledDataset, opts: EvalOptions) -> tuple[dict[float, list[FrameLabel]], str | None]:
    """Calibration frames by distance: `frames_per_distance` per distance, spread evenly, of one VIP."""
    cands = [f for f in ds.frames if f.kind == "static_vip" and f.scene == opts.calibration_scene and f.vip]
    if not cands:
        raise CalibrationError(
            f"no static-VIP frames in scene {opts.calibration_scene!r} to calibrate on; scenes present: "
            f"{sorted({f.scene for f in ds.frames})} (pick one with --calibration-scene)"
        )
    vip = opts.calibration_vip or _vip_id(cands[0].vip)  # type: ignore[arg-type]
    cands = [f for f in cands if _vip_id(f.vip) == vip]  # type: ignore[arg-type]
    wanted = sorted(set(opts.regression_distances) | set(opts.neo_distances))
    by_d: dict[float, list[FrameLabel]] = {}
    for f in sorted(cands, key=lambda f: f.index):
        by_d.setdefault(distance_bin(f.vip.distance), []).append(f)  # type: ignore[union-attr]
    out: dict[float, list[FrameLabel]] = {}
    for d in wanted:
        fs = by_d.get(distance_bin(d), [])
        if not fs:
            continue
        n = min(opts.frames_per_distance, len(fs))
        idx = np.unique(np.linspace(0, len(fs) - 1, n).round().astype(int))
        out[distance_bin(d)] = [fs[i] for i in idx]
    return out, vip


def calibrate(ds: LabelledDataset, opts: EvalOptions) -> Calibration:
    """Fit Regression, Neo (best pair), each normalisation's (m, s), and the fixed scale."""
    from neo_flight import estimation as est

    subset, vip = calibration_subset(ds, opts)
    cal = Calibration(frame_indices={f.index for fs in subset.values() for f in fs}, vip_id=vip)
    methods = set(opts.methods)
    if "regression" in methods or methods & set(_RC_METHODS):
        boxes, dists = [], []
        for d in opts.regression_distances:
            for f in subset.get(distance_bin(d), []):
                boxes.append(f.vip.box)  # type: ignore[union-attr]
                dists.append(f.vip.distance)  # type: ignore[union-attr]
        try:
            cal.regression = est.RegressionEstimator.fit(boxes, dists, features=opts.regression_features,
                                                         intercept=True)
        except (CalibrationError, EstimationError) as exc:
            cal.notes.append(f"regression not calibrated: {exc}")
    depth_methods = methods & {"neo", "neo_rc", "neo_rc_oracle", "normalizations", "depth_fixed_scale"}
    if depth_methods:
        norms = list(est.NORMALIZATIONS) if "normalizations" in methods else [opts.normalization]
        if opts.normalization not in norms:
            norms.append(opts.normalization)
        samples: dict[str, dict[float, list[float]]] = {n: {} for n in norms}
        for d in opts.neo_distances:
            for f in subset.get(distance_bin(d), []):
                if not f.has_depth:
                    continue
                depth = ds.load_depth(f)
                box = map_box(f.vip.box, f, depth)  # type: ignore[union-attr]
                for n in norms:
                    try:
                        samples[n].setdefault(distance_bin(d), []).append(est.normalize_score(depth, box, n))
                    except EstimationError:
                        continue
        for n in norms:
            try:
                pair, m, s, table = est.select_calibration_pair(samples[n], min_separation=opts.min_separation)
            except CalibrationError as exc:
                cal.notes.append(f"neo[{n}] not calibrated: {exc}")
                continue
            cal.norm_coefficients[n] = (float(m), float(s))
            if n == opts.normalization:
                cal.neo_pair, cal.neo_m, cal.neo_s, cal.neo_pair_table = tuple(pair), float(m), float(s), table
                for d in pair:
                    sc = samples[n][distance_bin(d)]
                    cal.neo_calib_scores.extend(sc)
                    cal.neo_calib_distances.extend([float(d)] * len(sc))
    if "depth_fixed_scale" in methods:
        _calibrate_fixed_scale(ds, opts, cal)
    return cal


def _calibrate_fixed_scale(ds: LabelledDataset, opts: EvalOptions, cal: Calibration) -> None:
    """One global scale = median(true / score) over every object of another scene (Monodepth2's KITTI way)."""
    from neo_flight import estimation as est

    scenes = sorted({f.scene for f in ds.frames if f.has_depth} - {opts.calibration_scene})
    scene = opts.fixed_scale_scene or (scenes[0] if scenes else None)
    if scene is None:
        cal.notes.append("fixed-scale baseline skipped: it needs a scene other than the calibration scene")
        return
    ratios = []
    for f in ds.frames:
        if f.scene != scene or not f.has_depth or f.index in cal.frame_indices:
            continue
        depth = ds.load_depth(f)
        for o in f.objects:
            try:
                sc = est.normalize_score(depth, map_box(o.box, f, depth), opts.normalization)
            except EstimationError:
                continue
            if sc > 0:
                ratios.append(o.distance / sc)
    if not ratios:
        cal.notes.append(f"fixed-scale baseline skipped: no usable depth scores in scene {scene!r}")
        return
    cal.fixed_scale, cal.fixed_scale_scene = float(np.median(ratios)), scene


def _count(skipped: dict[str, int], reason: str) -> None:
    skipped[reason] = skipped.get(reason, 0) + 1


def evaluate(ds: LabelledDataset, opts: EvalOptions | None = None, progress: Progress | None = None) -> EvalResults:
    """Calibrate, then estimate every labelled object of every non-calibration frame with each method."""
    from neo_flight import estimation as est

    opts = opts or EvalOptions()
    unknown = set(opts.methods) - set(METHODS)
    if unknown:
        raise CalibrationError(f"unknown method(s) {sorted(unknown)}; choose from {list(METHODS)}")
    cal = calibrate(ds, opts)
    res = EvalResults(records=[], calibration=cal, options=opts, dataset_meta=dict(ds.meta))
    methods = set(opts.methods)
    heights = dict(opts.class_heights) if opts.class_heights is not None else dict(est.DEFAULT_CLASS_HEIGHTS)
    geo_cache: dict[float, Any] = {}

    def geometric(fy: float) -> Any:
        if fy not in geo_cache:
            geo_cache[fy] = est.GeometricEstimator(fy, heights)
        return geo_cache[fy]

    neo = None
    if cal.neo_m is not None:
        neo = est.NeoEstimator(cal.neo_m, cal.neo_s, method=opts.normalization)

    # Frames grouped by sequence, in time order: the recalibrator walks each sequence.
    seqs: dict[str, list[FrameLabel]] = {}
    for f in ds.frames:
        seqs.setdefault(f.sequence, []).append(f)
    total = len(ds.frames)
    done = 0
    for seq_name in sorted(seqs):
        frames = sorted(seqs[seq_name], key=lambda f: (f.t, f.index))
        recals = {}
        if neo is not None and cal.regression is not None and len(cal.neo_calib_scores) >= 2:
            recals = {m: est.Recalibrator(cal.neo_m, cal.neo_s, cal.neo_calib_scores, cal.neo_calib_distances,
                                          window=opts.window, window_s=opts.window_s, alpha=opts.alpha,
                                          tau=opts.tau, fps=opts.fps, seed=opts.seed)
                      for m in _RC_METHODS if m in methods}
        rc = {m: (cal.neo_m, cal.neo_s) for m in recals}
        own = SelfReliability()
        for f in frames:
            done += 1
            if progress is not None and (done % 25 == 0 or done == total):
                progress(done, total, seq_name)
            calib_frame = f.index in cal.frame_indices
            depth = ds.load_depth(f) if f.has_depth and methods & {"neo", "neo_rc", "neo_rc_oracle", "normalizations",
                                                                   "depth_fixed_scale"} else None
            # The recalibrators see every VIP frame, calibration frames included (they are their past).
            if recals and f.vip is not None and depth is not None:
                gates = {"neo_rc_oracle": not (set(f.vip.adversarial) & set(UNRELIABLE_REFERENCE_TAGS)),
                         "neo_rc": own.check(f.t, f.vip.box, f.intrinsics.width, f.intrinsics.height)}
                try:
                    score = est.normalize_score(depth, map_box(f.vip.box, f, depth), opts.normalization)
                    ref = cal.regression.distance(f.vip.box)
                    for m, recal in recals.items():
                        m_rc, s_rc, refit = recal.update(f.t, score, ref, reliable=gates[m])
                        rc[m] = (m_rc, s_rc)
                        if refit and m == ("neo_rc_oracle" if "neo_rc_oracle" in recals else "neo_rc"):
                            res.recalibrations.setdefault(seq_name, []).append(f.t)
                except EstimationError:
                    _count(res.skipped, "neo_rc: VIP depth region empty")
            if calib_frame:
                continue
            for o in f.objects:
                _estimate_object(res, f, o, depth, cal, opts, geometric, neo, rc, est)
    return res


def _estimate_object(res: EvalResults, f: FrameLabel, o: ObjectLabel, depth: np.ndarray | None,
                     cal: Calibration, opts: EvalOptions, geometric: Callable[[float], Any], neo: Any,
                     rc: dict[str, tuple[float | None, float | None]], est: Any) -> None:
    methods = set(opts.methods)

    def add(method: str, predicted: float) -> None:
        if not math.isfinite(predicted):
            _count(res.skipped, f"{method}: non-finite estimate")
            return
        res.records.append(EstimateRecord(
            method=method, class_name=o.class_name, scene=f.scene, kind=f.kind, true_distance=o.distance,
            predicted=float(predicted), frame_index=f.index, t=f.t, sequence=f.sequence, is_vip=o.is_vip,
            object_id=o.object_id, adversarial=o.adversarial, tags=f.tags + o.tags,
        ))

    if "regression" in methods and o.is_vip and cal.regression is not None:
        add("regression", cal.regression.distance(o.box))
    if "geometric" in methods:
        try:
            add("geometric", geometric(f.intrinsics.fy).distance(o.box, o.class_name))
        except EstimationError:
            _count(res.skipped, f"geometric: no table height for class {o.class_name!r}")
    if "geometric_star" in methods and o.height is not None:
        add("geometric_star", geometric(f.intrinsics.fy).distance(o.box, o.class_name, true_height=o.height))
    if depth is None:
        return
    try:
        box = map_box(o.box, f, depth)
        score = est.normalize_score(depth, box, opts.normalization)
    except EstimationError:
        _count(res.skipped, "depth: empty or non-finite region in the box")
        return
    if "neo" in methods and neo is not None:
        add("neo", neo.distance(depth, box))
    for m, (m_rc, s_rc) in rc.items():
        if m in methods and m_rc is not None:
            add(m, m_rc * score + s_rc)
    if "depth_fixed_scale" in methods and cal.fixed_scale is not None and f.scene != cal.fixed_scale_scene:
        add("depth_fixed_scale", cal.fixed_scale * score)
    if "normalizations" in methods:
        for n, (m, s) in cal.norm_coefficients.items():
            try:
                add(f"neo[{n}]", m * est.normalize_score(depth, box, n) + s)
            except EstimationError:
                _count(res.skipped, f"neo[{n}]: empty region")
