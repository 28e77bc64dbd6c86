"""`neo-flight eval`: the paper's tables and figures on a labelled dataset and/or KITTI frames."""
from __future__ import annotations

import argparse
import sys
import time


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval",
        help="reproduce the paper's evaluation on a labelled dataset (and/or KITTI frames)",
        description="Calibrate on the calibration subset (paper §5.4), evaluate every method on the rest, and "
                    "write results.json, results.csv, report.md and figures.",
    )
    p.add_argument("dataset", nargs="?", help="dataset folder holding labels.jsonl (see neo_flight/evaluation/dataset.py)")
    p.add_argument("--methods", nargs="+", metavar="METHOD",
                   help="methods to run (default: all): regression geometric geometric_star neo neo_rc "
                        "depth_fixed_scale normalizations")
    p.add_argument("--out", default="eval_out", help="output folder (default: eval_out)")
    p.add_argument("--kitti", metavar="DIR", help="also evaluate a KITTI object-benchmark folder (image_2, label_2, calib, velodyne)")
    p.add_argument("--detector", metavar="FILE", help="ONNX detector for KITTI boxes besides the label boxes")
    p.add_argument("--detector-layout", default="auto", help="detector output layout: auto, yolov8, yolox, fastestdet")
    p.add_argument("--calibration-scene", default="AM_Simple", help="scene the calibration subset is drawn from")
    p.add_argument("--normalization", default="lt", help="Neo's normalisation strategy (default lt)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


class _Bar:
    """A one-line progress bar on stderr."""

    def __init__(self, label: str) -> None:
        self.label, self.t0 = label, time.monotonic()

    def __call__(self, done: int, total: int, what: str) -> None:
        n = 30
        k = int(n * done / max(total, 1))
        sys.stderr.write(f"\r{self.label} [{'#' * k}{'.' * (n - k)}] {done}/{total} {what[:24]:<24} "
                         f"{time.monotonic() - self.t0:5.1f} s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    from neo_flight.errors import InvalidInputError
    from neo_flight.evaluation.report import write_report

    if not args.dataset and not args.kitti:
        raise InvalidInputError("give a DATASET folder, --kitti DIR, or both")
    results = kitti = None
    if args.dataset:
        from neo_flight.evaluation.dataset import read_dataset
        from neo_flight.evaluation.runner import METHODS, EvalOptions, evaluate

        ds = read_dataset(args.dataset)
        methods = tuple(args.methods) if args.methods else METHODS
        print(f"dataset {args.dataset}: {len(ds)} frames, scenes {sorted({f.scene for f in ds})}")
        opts = EvalOptions(methods=methods, calibration_scene=args.calibration_scene, normalization=args.normalization)
        results = evaluate(ds, opts, progress=_Bar("evaluating"))
        c = results.calibration
        print(f"calibrated on {len(c.frame_indices)} frames (VIP {c.vip_id}, {args.calibration_scene}); "
              f"Neo pair {c.neo_pair}, {len(results.records)} estimates")
    if args.kitti:
        from neo_flight.evaluation.kitti import evaluate_kitti

        detector = None
        if args.detector:
            from neo_flight.perception import yolo

            detector = yolo.OnnxYoloDetector(args.detector, layout=args.detector_layout)
        kitti = evaluate_kitti(args.kitti, detector=detector, progress=_Bar("kitti"))
        print(f"kitti {args.kitti}: {len(kitti)} object results")
    rep = write_report(args.out, results, kitti, figures=not args.no_figures)
    for n in rep.notes:
        print(f"note: {n}")
    print(f"wrote {', '.join(str(p) for p in rep.files)} and {len(rep.figures)} figures")
    return 0
