"""Measure YOLOX-nano's recall by apparent box height on the shared KITTI frames.

`python -m sim_sitl.realistic.fit_yolox [KITTI_ROOT] [MODEL]` prints the matched objects, recall in
box-height bins (as a fraction of the image height, so it transfers to other cameras), the fitted
logistic `recall(h) = 1 / (1 + exp(-(h - h50) / width))`, false positives per frame and the box-edge
error of the matches. The numbers are stored in `sim_sitl.realistic.detector_errors` (`YOLOX_FIT`).
Needs onnxruntime and the model; 9 frames, 2 cores: about 1 s.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from neo_flight.evaluation.kitti import read_kitti
from neo_flight.types import Frame

__all__ = ["fit_yolox", "fit_logistic"]

#: KITTI class -> the COCO classes that count as finding it (a cyclist is found as a person or a bicycle).
_WANT = {"Pedestrian": {"person"}, "Person_sitting": {"person"}, "Cyclist": {"person", "bicycle"},
         "Car": {"car"}, "Van": {"car", "truck"}, "Truck": {"truck", "car"}}
MIN_IOU = 0.5


def fit_logistic(h: np.ndarray, hit: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood (h50, width) of a logistic recall curve, by grid search (few samples)."""
    best, arg = -math.inf, (0.1, 0.02)
    for h50 in np.linspace(0.01, 0.5, 99):
        for w in np.linspace(0.005, 0.2, 40):
            p = np.clip(1.0 / (1.0 + np.exp(-(h - h50) / w)), 1e-4, 1 - 1e-4)
            ll = float(np.sum(hit * np.log(p) + (1 - hit) * np.log(1 - p)))
            if ll > best:
                best, arg = ll, (float(h50), float(w))
    return arg


def fit_yolox(kitti_root: str | Path, model: str | Path, conf: float = 0.25) -> dict:
    from neo_flight.app.wiring import make_detector, models_config

    det = make_detector(models_config(detector=str(model), detector_input_size=416, detector_conf=conf,
                                      detector_layout="yolox", threads=2))
    rows, fps, edge_err = [], 0, []
    frames = read_kitti(kitti_root)
    for fr in frames:
        img = cv2.imread(str(fr.image_path), cv2.IMREAD_COLOR)
        dets = det.detect(Frame(img, 0.0, 0, fr.intrinsics))
        used: set[int] = set()
        for obj in fr.objects:
            want = _WANT.get(obj.type)
            if want is None:
                continue
            best, best_iou = None, 0.0
            for i, d in enumerate(dets):
                if d.class_name in want and i not in used and obj.box.iou(d.box) > best_iou:
                    best, best_iou = i, obj.box.iou(d.box)
            hit = best is not None and best_iou >= MIN_IOU
            if hit:
                used.add(best)
                b, o = dets[best].box, obj.box
                edge_err += [(b.x1 - o.x1) / o.width, (b.x2 - o.x2) / o.width,
                             (b.y1 - o.y1) / o.height, (b.y2 - o.y2) / o.height]
            rows.append({"frame": fr.frame_id, "type": obj.type, "h_frac": obj.box.height / fr.height,
                         "occluded": obj.occluded, "truncated": obj.truncated, "hit": bool(hit),
                         "iou": round(best_iou, 3)})
        labelled = [o.box for o in fr.objects]
        fps += sum(1 for i, d in enumerate(dets) if i not in used and d.class_name in
                   ("person", "bicycle", "car", "motorcycle") and all(d.box.iou(b) < 0.1 for b in labelled))
    h = np.array([r["h_frac"] for r in rows])
    hit = np.array([r["hit"] for r in rows], dtype=float)
    h50, width = fit_logistic(h, hit)
    bins = [0.0, 0.05, 0.1, 0.2, 0.4, 1.0]
    by_bin = {}
    for lo, hi in zip(bins, bins[1:]):
        m = (h >= lo) & (h < hi)
        by_bin[f"{lo:.2f}-{hi:.2f}"] = {"n": int(m.sum()), "recall": float(hit[m].mean()) if m.any() else None}
    occ = np.array([r["occluded"] for r in rows])
    return {"objects": rows, "recall_by_height": by_bin, "h50": h50, "width": width,
            "recall_unoccluded": float(hit[occ == 0].mean()) if (occ == 0).any() else None,
            "recall_occluded": float(hit[occ > 0].mean()) if (occ > 0).any() else None,
            "fp_per_frame": fps / max(1, len(frames)),
            "edge_sigma_frac": float(np.std(edge_err)) if edge_err else None}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else "../shared/data/kitti"
    model = argv[1] if len(argv) > 1 else "../shared/models/yolox_nano/yolox_nano.onnx"
    out = fit_yolox(root, model)
    print(json.dumps({k: v for k, v in out.items() if k != "objects"}, indent=1))
    for r in out["objects"]:
        print(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
