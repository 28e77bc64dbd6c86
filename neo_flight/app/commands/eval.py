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
                        "neo_rc_oracle depth_fixed_scale normalizations")
    p.add_argument("--out", default="eval_out", help="output folder (default: eval_out)")
    p.add_argument("--kitti", metavar="DIR", help="also evaluate a KITTI object-benchmark folder (image_2, label_2, calib, velodyne)")
    p.add_argument("--detector", metavar="FILE", help="ONNX detector for KITTI boxes besides the label boxes")
    p.add_argument("--detector-layout", default="auto", help="detector output layout: auto, yolov8, yolox, fastestdet")
    p.add_argument("--detector-conf", type=float, default=0.25, help="detector score threshold (default 0.25)")
    # Offline there is no rate to keep, so the KITTI evaluation scores the detector with the tiles that find
    # 40-80 px people (320: recall 0.84 on the shared frames, whole frame alone 0.21; README "tiled detection").
    p.add_argument("--detector-tile-px", type=int, default=320, metavar="PX",
                   help="also run the detector on overlapping tiles of this side (frame px; default 320, the side "
                        "that finds 40-80 px people on KITTI frames; 0 = whole frame only)")
    p.add_argument("--depth", metavar="FILE", help="ONNX depth network for KITTI: depth_raw and Neo (with --kitti)")
    p.add_argument("--depth-kind", default="pydnet", help="depth network kind: pydnet (default), monodepth2, midas")
    p.add_argument("--depth-input-width", type=int, default=None, metavar="PX",
                   help="pydnet kind: input width, a multiple of 64 (default 640; the height follows the frame)")
    p.add_argument("--stereo-constant", type=float, default=0.54,
                   help="pydnet kind: stereo baseline (m) of the training pairs, the net's own scale (KITTI 0.54)")
    p.add_argument("--max-distance", type=float, default=30.0, help="KITTI objects up to this label z, m (default 30)")
    p.add_argument("--calibration-scene", default="AM_Simple", help="scene the calibration subset is drawn from")
    p.add_argument("--normalization", default="lt", help="Neo's normalisation strategy (default lt)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--force", action="store_true",
                   help="replace a non-empty --out folder that holds no finished eval (a finished one is replaced)")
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
    from neo_flight.run_dir import mark_finished, prepare_out_dir

    prepare_out_dir(args.out, "eval", force=args.force)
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
    kev = None
    if args.kitti:
        kev = _kitti(args)
        kitti = kev.results
        print(f"kitti {args.kitti}: {len(kitti)} object results ({len(kev.frames)} frames, label z <= "
              f"{args.max_distance:g} m)")
    elif args.depth:
        raise InvalidInputError("--depth evaluates KITTI frames: give --kitti DIR as well")
    rep = write_report(args.out, results, kitti, figures=not args.no_figures, kitti_eval=kev)
    for n in rep.notes:
        print(f"note: {n}")
    mark_finished(args.out, "eval")
    print(f"wrote {', '.join(str(p) for p in rep.files)} and {len(rep.figures)} figures")
    return 0


def _kitti(args: argparse.Namespace):
    from neo_flight.evaluation.kitti_eval import evaluate_kitti_neo

    from neo_flight.app.wiring import make_depth_model, make_detector, models_config

    # the flags are a `models` section (checked as one); the wiring builds what they name
    models = models_config(detector=args.detector, detector_layout=args.detector_layout,
                           detector_conf=args.detector_conf, detector_tile_px=args.detector_tile_px,
                           depth=args.depth, depth_kind=args.depth_kind, depth_input_width=args.depth_input_width,
                           depth_stereo_constant=args.stereo_constant)
    detector, depth = make_detector(models), make_depth_model(models)
    return evaluate_kitti_neo(args.kitti, detector=detector, depth_model=depth, max_distance=args.max_distance,
                              normalization=args.normalization, progress=_Bar("kitti"))
