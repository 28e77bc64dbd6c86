"""objects.csv and the report.md section of the KITTI evaluation on a real depth network.

objects.csv (the per-object contract): one row per object x box source x method, columns
`frame, object, class, true_distance_m, truncated, occluded, box_source, method, estimate_m,
error_m, iou`; error_m = estimate - truth (m); an empty estimate means the method gave none
(not detected, not calibratable, no LiDAR), with the reason in report.md.
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["OBJECTS_COLUMNS", "CSV_METHODS", "write_objects_csv", "kitti_eval_markdown", "method_errors",
           "PAPER_CLAIM"]

OBJECTS_COLUMNS = ("frame", "object", "class", "true_distance_m", "truncated", "occluded", "box_source", "method",
                   "estimate_m", "error_m", "iou")
#: objects.csv method name -> internal estimate key (results.csv keeps the internal names).
CSV_METHODS = {"geometric": "geometric", "geometric_star": "geometric_star", "lt_lidar": "depth[lt]",
               "depth_raw": "depth_fixed_scale", "neo": "neo", "neo_all": "neo_all"}
PAPER_CLAIM = ("The paper (NeoARCADE, abstract and §6.5) reports Neo's errors up to 5.3–14.6× lower than the "
               "alternatives on 2–4 m campus objects: 5.3× lower than Geo*, 14.3× than MiDaS+ZoeDepth and 14.6× "
               "than Monodepth2 at its KITTI median scale. That is the paper's claim, not a result of this run.")


def _methods(results: Sequence[Any]) -> list[tuple[str, str]]:
    norms = sorted({k[4:-1] for r in results for k in r.estimates if k.startswith("neo[")})
    return list(CSV_METHODS.items()) + [(f"neo[{n}]", f"neo[{n}]") for n in norms]


def write_objects_csv(path: str | Path, results: Sequence[Any]) -> Path:
    p = Path(path)
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(OBJECTS_COLUMNS)
        for r in results:
            for name, key in _methods(results):
                v = r.estimates.get(key)
                w.writerow([r.frame_id, r.object_index, r.type, f"{r.label_distance:.3f}", f"{r.truncated:.2f}",
                            r.occluded, r.box_source, name, "" if v is None else f"{v:.4f}",
                            "" if v is None else f"{v - r.label_distance:.4f}",
                            "" if r.iou is None else f"{r.iou:.4f}"])
    return p


def method_errors(results: Iterable[Any], key: str) -> np.ndarray:
    """Signed % errors of one method over the results that have it."""
    return np.array([r.error_pct(key) for r in results if key in r.estimates], float)


def _cell(e: np.ndarray) -> str:
    return "–" if e.size == 0 else f"{np.median(np.abs(e)):.1f} % ({np.median(e):+.1f}, n={e.size})"


def _group_table(results: Sequence[Any], keys: Sequence[str], label: str, groups: dict[str, Any]) -> list[str]:
    head = [label] + [k for k in keys]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for gname, pred in groups.items():
        rows = [r for r in results if pred(r)]
        if rows:
            md.append("| " + " | ".join([gname] + [_cell(method_errors(rows, CSV_METHODS.get(k, k))) for k in keys])
                      + " |")
    return md + [""]


def _trunc_bin(t: float) -> str:
    return "0" if t <= 0.0 else ("(0, 0.3]" if t <= 0.3 else "> 0.3")


def _neo_vs_raw(results: Sequence[Any]) -> list[str]:
    both = [r for r in results if "neo" in r.estimates and "depth_fixed_scale" in r.estimates]
    md = ["### Neo beside the network's own scale, beside the paper", ""]
    if not both:
        return md + ["No object has both a Neo and a depth_raw estimate.", "", PAPER_CLAIM, ""]
    neo, raw = method_errors(both, "neo"), method_errors(both, "depth_fixed_scale")
    ratio = np.median(np.abs(raw)) / max(np.median(np.abs(neo)), 1e-9)
    md += [f"On the {len(both)} object results with both: Neo median |error| {np.median(np.abs(neo)):.1f} %, "
           f"depth_raw {np.median(np.abs(raw)):.1f} %: Neo is **{ratio:.2f}×** "
           f"{'better' if ratio >= 1 else 'worse'} than the raw network here.", "", PAPER_CLAIM, ""]
    loses = [r for r in both if abs(r.error_pct("neo")) > abs(r.error_pct("depth_fixed_scale"))]
    if loses:
        md += ["**Where Neo loses** (|Neo error| > |depth_raw error|): " + "; ".join(
            f"{r.frame_id} {r.type}#{r.object_index} {r.box_source} ({r.label_distance:.1f} m, occl. {r.occluded}, "
            f"trunc. {r.truncated:.2f}): Neo {r.error_pct('neo'):+.0f} % vs raw {r.error_pct('depth_fixed_scale'):+.0f} %"
            for r in loses) + ".", ""]
    geo = [r for r in both if "geometric_star" in r.estimates]
    worse = [r for r in geo if abs(r.error_pct("neo")) > abs(r.error_pct("geometric_star"))]
    if worse:
        md += [f"Neo is also worse than Geometric* (which knows each object's true height) on {len(worse)} of "
               f"{len(geo)} object results.", ""]
    return md


def _recall(results: Sequence[Any], max_distance: float = 25.0) -> list[str]:
    det = [r for r in results if r.box_source == "detector"]
    if not det:
        return []
    md = ["### Detector recall (IoU ≥ 0.5, one-to-one)", "", "| class | subset | found / labelled | recall |",
          "|---|---|---|---|"]
    for typ in ("Pedestrian", "Cyclist", "Car"):
        for name, pred in (("all within eval range", lambda r: True),
                           (f"unoccluded, ≤ {max_distance:.0f} m", lambda r: r.occluded == 0
                            and r.label_distance <= max_distance)):
            rows = [r for r in det if r.type == typ and pred(r)]
            if rows:
                found = sum(1 for r in rows if r.iou is not None)
                md.append(f"| {typ} | {name} | {found} / {len(rows)} | {found / len(rows):.2f} |")
    return md + [""]


def kitti_eval_markdown(kev: Any) -> list[str]:
    """The report section: setup, errors by class / occlusion / truncation, Neo vs raw vs paper, recall."""
    from neo_flight.evaluation.kitti_eval import KITTI_CYCLIST_HEIGHT_M

    res = kev.results
    keys = [k for k in ("geometric", "geometric_star", "lt_lidar", "depth_raw", "neo", "neo_all")
            if any(CSV_METHODS[k] in r.estimates for r in res)]
    md = ["## KITTI: Neo on a real depth network", "",
          f"Frames: {', '.join(kev.frames)}. Objects: every labelled Pedestrian, Cyclist and Car with label z ≤ "
          f"{kev.max_distance:.0f} m (truth: the label's camera z, the 3D box centre). Detector: "
          f"{kev.detector or 'none'}; depth network: {kev.depth or 'none'}.",
          "Methods: geometric (class-height table; Cyclist height "
          f"{KITTI_CYCLIST_HEIGHT_M} m, the mean 3D height of KITTI's Cyclist training labels), geometric_star "
          "(label 3D height), lt_lidar (LT on projected LiDAR, m = 1, s = 0), depth_raw (the network's own stereo "
          "scale 0.54·fx/(W·disp), LT over the box, uncalibrated), neo (1/disp through Neo's (m, s), calibrated "
          "leave-one-frame-out on the clean same-class label boxes of the other frames, the paper's best pair), "
          "neo_all (the same calibrated on every class). Clean = KITTI moderate: occlusion ≤ 1, truncation ≤ 0.3, "
          "box ≥ 25 px.", "",
          "Cells: median |error| in % of the label z (median signed error, estimate − label; count).", ""]
    for source in ("label", "detector"):
        rows = [r for r in res if r.box_source == source and r.estimates]
        if not rows:
            continue
        md += [f"### {'Label' if source == 'label' else 'Detector'} boxes", ""]
        md += _group_table(rows, keys, "all", {"all": lambda r: True})
        md += _group_table(rows, keys, "class", {t: (lambda r, t=t: r.type == t) for t in ("Pedestrian", "Cyclist",
                                                                                          "Car")})
        md += _group_table(rows, keys, "occlusion", {str(o): (lambda r, o=o: r.occluded == o) for o in range(4)})
        md += _group_table(rows, keys, "truncation", {b: (lambda r, b=b: _trunc_bin(r.truncated) == b)
                                                      for b in ("0", "(0, 0.3]", "> 0.3")})
    md += _neo_vs_raw([r for r in res if r.box_source == "label"])
    md += _recall(res)
    notes = sorted({f"{r.frame_id} {r.type}#{r.object_index} ({r.box_source}): {n}" for r in res for n in r.notes
                    if n.startswith(("neo:", "not detected"))})
    if notes:
        md += ["### Not estimated", ""] + [f"- {n}" for n in notes] + [""]
    return md
