"""`neo-flight calibrate DATA.jsonl --out calib.yaml` and `neo-flight calibrate --show FILE`.

DATA.jsonl holds one JSON object per line, one per frame of the VIP at a known distance:

    {"box": [x1, y1, x2, y2], "distance_m": 3.0, "score": 4.21}
    {"box": [x1, y1, x2, y2], "distance_m": 2.5, "depth_npy": "maps/000123.npy", "frame_size": [960, 720]}

- box: the VIP's vest box in frame pixels (top-left origin) — Regression and the focal
  length (with --vest-height) are fitted on it.
- distance_m: the known camera-to-VIP distance, metres.
- score: the already-normalized depth score of the box; or depth_npy: a 2-D .npy of
  depth-like scores (larger = farther), path relative to the JSONL file, normalized here
  with --method. frame_size [width, height] is the frame the box is in, when it differs
  from the depth map's size (the box is scaled onto the map).
- optional t (s) and image (path) are kept for the record and otherwise ignored.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

_ROW_KEYS = {"box", "distance_m", "score", "depth_npy", "frame_size", "t", "image"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit Regression, focal length and Neo (m, s) from labelled frames",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="?", help="calibration set (JSONL, one frame per line)")
    p.add_argument("--out", help="calibration YAML to write")
    p.add_argument("--show", metavar="FILE", help="print a calibration YAML and exit")
    p.add_argument("--vest-height", type=float, default=0.63, help="true vest height, m (default 0.63)")
    p.add_argument("--method", default="lt", help="depth-score normalization (default lt)")
    p.add_argument("--percentile", type=float, default=10.0, help="LT percentile (default 10)")
    p.add_argument("--stride", type=int, default=1, help="pixel sampling stride for lt/median/mean (default 1)")
    p.add_argument("--features", default="w,h,area", help="regression features, comma-separated (default w,h,area)")
    p.add_argument("--min-separation", type=float, default=1.0, help="least distance between a calibration pair, m")
    p.add_argument("--allow-nonmonotonic", action="store_true",
                   help="write a regression even when larger boxes would not always mean nearer (refused otherwise)")
    p.add_argument("--force", action="store_true", help="overwrite an --out file that is not a calibration file")
    p.set_defaults(func=run)


def _load_rows(path: Path, method: str, percentile: float, stride: int):
    import numpy as np

    from neo_flight.errors import CalibrationError, NeoFlightError
    from neo_flight.estimation import normalize_score
    from neo_flight.types import Box

    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration set {path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"calibration set {path} is not a text file (byte {exc.start} is not UTF-8); "
                               f"give a JSONL file, one JSON object per line") from exc
    boxes, dists, scores, problems = [], [], [], []
    for no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{no}"
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            problems.append(f"{where}: not valid JSON ({exc.msg})")
            continue
        if not isinstance(row, dict):
            problems.append(f"{where}: expected a JSON object")
            continue
        extra = set(row) - _ROW_KEYS
        if extra:
            problems.append(f"{where}: unknown keys {sorted(extra)} (known: {', '.join(sorted(_ROW_KEYS))})")
            continue
        try:
            box = Box(*[float(v) for v in row["box"]]) if len(row.get("box", ())) == 4 else None
        except (TypeError, ValueError, NeoFlightError):
            box = None
        if box is None:
            problems.append(f"{where}: box must be [x1, y1, x2, y2] with x2 > x1, y2 > y1, got {row.get('box')!r}")
            continue
        d = row.get("distance_m")
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0:
            problems.append(f"{where}: distance_m must be a positive number of metres, got {d!r}")
            continue
        if ("score" in row) == ("depth_npy" in row):
            problems.append(f"{where}: give exactly one of score or depth_npy")
            continue
        if "score" in row:
            sc = row["score"]
            if isinstance(sc, bool) or not isinstance(sc, (int, float)) or not np.isfinite(sc):
                problems.append(f"{where}: score must be a finite number, got {sc!r}")
                continue
            score = float(sc)
        else:
            npy = (path.parent / str(row["depth_npy"]))
            try:
                depth = np.load(npy, allow_pickle=False)
            except (OSError, ValueError) as exc:
                problems.append(f"{where}: cannot load depth map {npy}: {exc}")
                continue
            if depth.ndim != 2:
                problems.append(f"{where}: depth map {npy} must be 2-D, got shape {depth.shape}")
                continue
            mbox = box
            fs = row.get("frame_size")
            if fs is not None:
                if not (isinstance(fs, list) and len(fs) == 2 and all(isinstance(v, (int, float)) and v > 0 for v in fs)):
                    problems.append(f"{where}: frame_size must be [width, height] in pixels, got {fs!r}")
                    continue
                mbox = box.scaled(depth.shape[1] / fs[0], depth.shape[0] / fs[1])
            try:
                score = normalize_score(depth, mbox, method, percentile=percentile, stride=stride)
            except NeoFlightError as exc:
                problems.append(f"{where}: {exc}")
                continue
        boxes.append(box)
        dists.append(float(d))
        scores.append(score)
    if problems:
        raise CalibrationError(f"calibration set {path} has {len(problems)} bad row(s):\n  - " + "\n  - ".join(problems))
    if not boxes:
        raise CalibrationError(f"calibration set {path} holds no frames")
    return boxes, dists, scores


def calibrate(path: Path, *, vest_height: float = 0.63, method: str = "lt", percentile: float = 10.0,
              stride: int = 1, features: tuple[str, ...] = ("w", "h", "area"), min_separation: float = 1.0,
              allow_nonmonotonic: bool = True):
    """Fit every model on the calibration set at `path`; returns a `Calibration`."""
    from collections import defaultdict

    from neo_flight.calibration_file import Calibration, FocalCalibration, NeoCalibration, RegressionCalibration
    from neo_flight.errors import CalibrationError
    from neo_flight.estimation import NORMALIZATIONS, RegressionEstimator, calibrate_focal_length, select_calibration_pair

    if method not in NORMALIZATIONS:
        raise CalibrationError(f"--method {method!r}: expected one of {', '.join(NORMALIZATIONS)}")
    boxes, dists, scores = _load_rows(path, method, percentile, stride)
    notes: list[str] = []
    reg = RegressionEstimator.fit(boxes, dists, features=features)
    if not reg.monotonic:
        if not allow_nonmonotonic:
            raise CalibrationError(f"{reg.monotonic_note}. Not written; pass --allow-nonmonotonic to keep it anyway")
        notes.append(reg.monotonic_note)
    fe = calibrate_focal_length([b.height for b in boxes], vest_height, dists)
    samples: dict[float, list[float]] = defaultdict(list)
    for d, s in zip(dists, scores):
        samples[d].append(s)
    pair, m, s, table = select_calibration_pair(samples, min_separation=min_separation)
    n_o = [(sc, d) for sc, d in zip(scores, dists) if d in pair]
    pairs = tuple({"pair_m": [r.pair[0], r.pair[1]], "m": r.m, "s": r.s,
                   "sum_abs_median_error_m": r.sum_abs_median_error,
                   "sum_signed_median_error_m": r.sum_signed_median_error} for r in table)
    neo = NeoCalibration(m, s, method, percentile, stride, pair, tuple(v for v, _ in n_o), tuple(d for _, d in n_o),
                         pairs)
    rc = RegressionCalibration(reg.a, reg.b, reg.c, reg.intercept, reg.features, reg.fit_range, reg.monotonic)
    return Calibration(rc, FocalCalibration(fe.median, fe.q1, fe.q3, fe.n), neo, vest_height, str(path), notes=tuple(notes))


def run(args: argparse.Namespace) -> int:
    from neo_flight.calibration_file import format_calibration, read_calibration, write_calibration
    from neo_flight.app.commands.out_file import prepare_out_file

    if args.show:
        print(format_calibration(read_calibration(args.show)))
        return 0
    if not args.data or not args.out:
        print("neo-flight calibrate: give DATA.jsonl and --out FILE (or --show FILE)", file=sys.stderr)
        return 2
    prepare_out_file(args.out, _is_calibration, "a calibration file", force=args.force)
    feats = tuple(f.strip() for f in args.features.split(",") if f.strip())
    cal = calibrate(Path(args.data), vest_height=args.vest_height, method=args.method, percentile=args.percentile,
                    stride=args.stride, features=feats, min_separation=args.min_separation,
                    allow_nonmonotonic=args.allow_nonmonotonic)
    out = write_calibration(cal, args.out)
    print(format_calibration(cal))  # its warning lines say what the file will not do
    print(f"wrote {out}")
    return 0


def _is_calibration(path: Path) -> bool:
    from neo_flight.calibration_file import read_calibration
    from neo_flight.errors import CalibrationError

    try:
        read_calibration(path)
    except CalibrationError:
        return False
    return True
