"""Estimation-stage benchmarks for `neo-flight bench`.

A synthetic 1024x320 depth map (float32 depth-like scores, as the depth model emits)
with one VIP and 10 obstacles whose boxes come from a 960x720 frame. Stages:
- estimation.scene[_stride2]: the whole per-frame estimation work for all 11 objects
  (frame->map box, LT score, Neo and Geometric distances, Regression + recalibrator on
  the VIP, ObjectEstimate records). Target <= 1 ms median.
- estimation.lt_partition / lt_fullsort: LT over the same 11 boxes with np.partition
  vs a full-sort implementation, measured side by side; the ratio is reported (target >= 3x).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from neo_flight.config import EstimationConfig
from neo_flight.benchmarks import StageResult, time_stage
from neo_flight.estimation import GeometricEstimator, NeoEstimator, Recalibrator, RegressionEstimator, normalize_score
from neo_flight.estimation.normalize import box_slices
from neo_flight.types import Box, CameraIntrinsics, DepthMap, Detection, ObjectEstimate

__all__ = ["stages", "make_scene", "lt_full_sort"]

FRAME_W, FRAME_H = 960, 720
MAP_W, MAP_H = 1024, 320

# (class, frame box) for the VIP (vest) and 10 obstacles: typical pavement sizes in a 960x720 frame.
_OBJECTS = [
    ("vip_vest", (430, 250, 540, 600)),
    ("car", (60, 330, 360, 600)),
    ("car", (620, 340, 900, 580)),
    ("bicycle", (300, 380, 470, 620)),
    ("person", (560, 150, 650, 600)),
    ("person", (150, 200, 240, 560)),
    ("motorcycle", (700, 380, 860, 620)),
    ("bench", (40, 520, 300, 700)),
    ("dog", (480, 560, 600, 700)),
    ("fire hydrant", (880, 500, 950, 680)),
    ("potted plant", (250, 450, 360, 640)),
]


def make_scene(seed: int = 0) -> tuple[DepthMap, list[Detection]]:
    """A depth map with a far background ramp and nearer noisy objects, plus their detections."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(30.0, 4.0, MAP_H, dtype=np.float32)[:, None]  # far at the top, ground nearer below
    scores = (rows + 0.3 * rng.standard_normal((MAP_H, MAP_W), dtype=np.float32)).astype(np.float32)
    dets = []
    sx, sy = MAP_W / FRAME_W, MAP_H / FRAME_H
    for i, (cls, fb) in enumerate(_OBJECTS):
        box = Box(*fb)
        mb = box.scaled(sx, sy)
        r0, r1, c0, c1 = int(mb.y1), int(math.ceil(mb.y2)), int(mb.x1), int(math.ceil(mb.x2))
        obj = 2.0 + 0.4 * i + 0.2 * rng.standard_normal((r1 - r0, c1 - c0), dtype=np.float32)
        scores[r0:r1, c0:c1] = np.minimum(scores[r0:r1, c0:c1], obj)
        dets.append(Detection(box, cls, 0.9, is_vip=(i == 0)))
    return DepthMap(scores, scores, FRAME_W, FRAME_H), dets


def lt_full_sort(depth: np.ndarray, box: Box, percentile: float = 10.0) -> float:
    """LT by sorting every pixel of the box: the slow reference the partition is measured against."""
    r0, r1, c0, c1, _ = box_slices(depth.shape, box)
    v = np.sort(depth[r0:r1, c0:c1], axis=None)
    k = int(math.floor(percentile / 100.0 * (v.size - 1)))
    j = int(np.searchsorted(v, v[k], side="right"))
    return float(v[:j].mean(dtype=np.float64))


def _scene_fn(depth: DepthMap, dets: list[Detection], stride: int):
    intr = CameraIntrinsics.from_fov(FRAME_W, FRAME_H, 82.6)
    geo = GeometricEstimator(intr.fy)
    neo = NeoEstimator(0.9, 0.1, "lt", percentile=10.0, stride=stride)
    reg = RegressionEstimator(-0.004, -0.006, 0.0, 4.5)
    rec = Recalibrator(0.9, 0.1, [2.0, 2.1, 4.0, 4.1], [2.5, 2.5, 4.0, 4.0])
    state = {"t": 0.0}

    def run() -> list[ObjectEstimate]:
        state["t"] += 1.0 / 30.0
        out = []
        for det in dets:
            b = det.box
            score = neo.score(depth, depth.to_map(b))
            d_neo = neo.m * score + neo.s
            d_geo = geo.distance(b, det.class_name)
            cx, cy = b.center
            bearing = intr.bearing(cx)
            x, y = d_neo * (cx - intr.cx) / intr.fx, d_neo * (cy - intr.cy) / intr.fy
            out.append(ObjectEstimate(det, "neo", d_neo, bearing, (x, y, d_neo), score=score))
            out.append(ObjectEstimate(det, "geometric", d_geo, bearing, (x, y, d_geo)))
            if det.is_vip:
                d_reg, extra = reg.predict(b)
                out.append(ObjectEstimate(det, "regression", d_reg, bearing, (x, y, d_reg), extrapolated=extra))
                neo.m, neo.s, _ = rec.update(state["t"], score, d_reg)
        return out

    return run


def stages(args: Any) -> list[StageResult]:
    """Time the estimation stage and LT partition vs full sort on one synthetic scene."""
    n = int(getattr(args, "n", None) or 300)
    depth, dets = make_scene()
    map_boxes = [depth.to_map(d.box) for d in dets]
    pixels = sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1, _ in (box_slices(depth.scores.shape, b) for b in map_boxes))
    arr = depth.scores
    results = []
    for stride in (1, 2):
        name = "estimation.scene" + ("" if stride == 1 else f"_stride{stride}")
        results.append(time_stage(name, _scene_fn(depth, dets, stride), n=n, warmup=20,
                                  notes={"objects": len(dets), "box_px": pixels, "target_ms": "<=1"}))

    def lt_partition(stride: int = 1):
        return [normalize_score(arr, b, "lt", percentile=10.0, stride=stride) for b in map_boxes]

    def lt_sorted():
        return [lt_full_sort(arr, b, 10.0) for b in map_boxes]

    diff = max(abs(a - b) for a, b in zip(lt_partition(), lt_sorted()))
    part = time_stage("estimation.lt_partition", lt_partition, n=n, warmup=20)
    full = time_stage("estimation.lt_fullsort", lt_sorted, n=n, warmup=20)
    part2 = time_stage("estimation.lt_partition_stride2", lambda: lt_partition(2), n=n, warmup=20)
    ratio = full.median / part.median
    ratio2 = full.median / part2.median
    default_stride = EstimationConfig().stride
    # the target (>= 3x) is on LT as the stack runs it: partition over the configured sampling stride
    results.append(_with_notes(part, {"speedup_vs_fullsort": ratio, "max_abs_diff": diff}))
    results.append(full)
    results.append(_with_notes(part2, {"speedup_vs_fullsort": ratio2, "target": ">=3x",
                                       "default_stride": default_stride,
                                       "meets_target": "yes" if ratio2 >= 3.0 else "no"}))
    return results


def _with_notes(r: StageResult, notes: dict) -> StageResult:
    return StageResult(r.name, r.n, r.median, r.p99, r.q1, r.q3, r.minimum, {**r.notes, **notes})
