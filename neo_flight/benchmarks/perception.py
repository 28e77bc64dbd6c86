"""Perception stages for `neo-flight bench`: network pre/inference/post times and the pipeline's overhead.

Without files, the overhead stage runs the whole `Perception.process` on a rendered 1280x720 frame
with tiny generated ONNX graphs of the YOLOv8 and Monodepth2 layouts (1024x320) and the vest
detector, and subtracts the networks' own inference time: target <= 8 ms median.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from neo_flight.benchmarks import StageResult, time_stage

__all__ = ["stages", "OVERHEAD_TARGET_MS"]

#: Everything but the networks' inference, per 1280x720 frame (issue 15: <= 3 ms).
OVERHEAD_TARGET_MS = 3.0
_W, _H = 1280, 720


def _frame(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.integers(60, 160, (_H, _W, 3), dtype=np.uint8)
    img[300:510, 560:728] = (40, 255, 220)        # a vest 210 px tall
    img[200:420, 900:1150] = 255                  # a bright "object" for the bright-box graph
    return img


def _bench_image(path: str | None) -> np.ndarray:
    """The synthetic frame, or a real image resized to 1280x720 with the same vest patch painted on."""
    if not path:
        return _frame()
    import cv2

    from neo_flight.errors import InvalidInputError

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidInputError(f"--image {path}: not a readable image")
    img = cv2.resize(img, (_W, _H), interpolation=cv2.INTER_AREA)
    img[300:510, 1000:1168] = (40, 255, 220)  # the VIP's vest, beside the image's own objects
    return img


def _result(name: str, samples: np.ndarray, notes: dict) -> StageResult:
    q1, med, q3, p99 = np.percentile(samples, [25, 50, 75, 99])
    return StageResult(name, len(samples), float(med), float(p99), float(q1), float(q3), float(samples.min()), notes)


def _network_stages(prefix: str, pre, run, post, n: int) -> list[StageResult]:
    blob_meta = pre()
    out = run(blob_meta[0])
    return [
        time_stage(f"{prefix}.preprocess", pre, n=n),
        time_stage(f"{prefix}.inference", lambda: run(blob_meta[0]), n=n),
        time_stage(f"{prefix}.postprocess", lambda: post(out, blob_meta[1]), n=n),
    ]


def stages(args: Any) -> list[StageResult]:
    from neo_flight.app.wiring import make_depth_model, make_detector, make_perception, models_config
    from neo_flight.calibration_file import Calibration, NeoCalibration, RegressionCalibration
    from neo_flight.config import FlightConfig
    from neo_flight.perception import tiny_graphs as tg
    from neo_flight.types import CameraIntrinsics, Frame

    n = int(getattr(args, "n", None) or 50)
    img = _bench_image(getattr(args, "image", None))
    out: list[StageResult] = []
    det_path, depth_path = getattr(args, "detector", None), getattr(args, "depth", None)
    with tempfile.TemporaryDirectory() as tmp:
        if det_path:
            det = make_detector(models_config(detector=det_path,
                                              detector_tile_px=getattr(args, "detector_tile_px", None) or None,
                                              detector_tile_interval_s=getattr(args, "detector_tile_interval", None)))
            whole = getattr(det, "detector", det)  # a TiledDetector's whole-frame network
            out += _network_stages(f"perception.detector[{whole.layout}]", lambda: whole.preprocess(img),
                                   whole.infer, whole.postprocess, n)
        else:
            det = make_detector(models_config(detector=str(tg.save(
                tg.bright_box_yolov8(names=["person", "car"], n_anchors=8400), Path(tmp) / "det.onnx"))))
        if depth_path:
            depth = make_depth_model(models_config(depth=depth_path, depth_kind=getattr(args, "depth_kind", None),
                                                   depth_input_width=getattr(args, "depth_input_width", None)))
            out += _network_stages(f"perception.depth[{depth.kind}]", lambda: depth.preprocess(img),
                                   depth.infer_blob, depth.postprocess, n)
        else:
            depth = make_depth_model(models_config(depth=str(tg.save(
                tg.channel_mean_depth("monodepth2", size=(1024, 320)), Path(tmp) / "depth.onnx"))))
        cal = Calibration(regression=RegressionCalibration(0.0, -0.02, 0.0, 7.2),
                          neo=NeoCalibration(1.0, 0.0, scores=(2.0, 2.0, 4.0, 4.0), distances=(2.0, 2.0, 4.0, 4.0)))
        intr = CameraIntrinsics(_W, _H, 1000.0, 1000.0, _W / 2, _H / 2)
        p = make_perception(FlightConfig(), detector=det, depth_model=depth, intrinsics=intr, calibration=cal)
        for i in range(5):
            p.process(Frame(img, i / 30.0, i))
        total, overhead = np.empty(n), np.empty(n)
        for i in range(n):
            f = Frame(img, (i + 5) / 30.0, i + 5)
            t0 = time.perf_counter()
            scene = p.process(f)
            dt = time.perf_counter() - t0
            total[i] = dt
            overhead[i] = dt - scene.timings.get("detector.inference", 0.0) - scene.timings.get("depth.inference", 0.0)
        which = "given networks" if (det_path or depth_path) else "tiny generated graphs"
        out.append(_result("perception.pipeline_total", total, {"networks": which}))
        med = float(np.median(overhead)) * 1e3
        out.append(_result("perception.pipeline_overhead", overhead,
                           {"target_ms": OVERHEAD_TARGET_MS, "meets_target": "yes" if med <= OVERHEAD_TARGET_MS else "no",
                            "frame": f"{_W}x{_H}"}))
        from neo_flight.benchmarks.overhead import overhead_stages

        out += overhead_stages(det, depth, img, intr, cal, n, OVERHEAD_TARGET_MS)
        if det_path and depth_path and float(getattr(args, "seconds", 10.0) or 0) > 0:
            from neo_flight.benchmarks.realtime import realtime_stages

            out += realtime_stages(args, det, depth, img, intr, cal)
    return out
