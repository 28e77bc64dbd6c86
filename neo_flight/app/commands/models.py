"""`neo-flight models check FILE`: load a model, print its I/O and metadata and the layout it fits."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("models", help="inspect perception model files")
    msub = p.add_subparsers(dest="models_command", metavar="ACTION", required=True)
    c = msub.add_parser("check", help="load an ONNX model and say which known layout it fits")
    c.add_argument("file", help="ONNX model file")
    c.add_argument("--kind", choices=("auto", "detector", "monodepth2", "midas", "pydnet"), default="auto",
                   help="what the model should be (default: try every known layout)")
    c.set_defaults(func=_check)


def _check(args: argparse.Namespace) -> int:
    from neo_flight.app.wiring import make_depth_model, make_detector, models_config
    from neo_flight.errors import ModelError, PerceptionError
    from neo_flight.perception.onnx_session import create_session, model_info

    info = model_info(create_session(args.file), args.file)  # ModelError for a missing/unreadable file
    print(f"{args.file}")
    print(f"  producer: {info.producer or '?'}")
    for t in info.inputs:
        print(f"  input   {t.describe()}")
    for t in info.outputs:
        print(f"  output  {t.describe()}")
    for k, v in info.metadata.items():
        print(f"  meta    {k} = {v if len(v) <= 120 else v[:117] + '...'}")
    fits, why = [], []
    if args.kind in ("auto", "detector"):
        try:
            d = make_detector(models_config(detector=args.file))
            _probe_finite(d)
            fits.append(f"detector layout {d.layout} ({d.num_classes} classes, input {d.input_w}x{d.input_h})")
        except (ModelError, PerceptionError) as exc:
            why.append(f"detector: {exc}")
    from neo_flight.perception.depth import DEPTH_KINDS

    for kind in DEPTH_KINDS:
        if args.kind not in ("auto", kind):
            continue
        try:
            m = make_depth_model(models_config(depth=args.file, depth_kind=kind))
            size = (f"input {m.input_w}x{m.input_h}" if not m.nhwc else
                    f"NHWC disparity, input sides multiples of 64 at the frame's aspect, e.g. {m.input_w}x{m.input_h}; "
                    f"stereo constant {m.stereo_constant} m")
            fits.append(f"depth model usable as {kind} ({size})")
        except ModelError as exc:
            why.append(f"{kind}: {exc}")
    if fits:
        for f in fits:
            print(f"  fits    {f}")
        return 0
    print("  fits no known layout:")
    for w in why:
        print(f"    - {w}")
    return 1


def _probe_finite(detector) -> None:
    """Run the detector once on a mid-grey frame: a NaN/inf output raises PerceptionError (never 'no detections')."""
    import numpy as np

    detector.detect(np.full((detector.input_h, detector.input_w, 3), 114, np.uint8))
