"""Write `results.json`, `results.csv`, `report.md` and PNG figures for an evaluation.

Every table that has a counterpart in the paper prints the paper's value in a column of its own,
headed "paper (its data)": the paper's numbers come from its Tello campus videos, ours from the
dataset evaluated, so the columns are a reference, not a pass mark.
"""
from __future__ import annotations

import csv
import json
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from neo_flight.evaluation.metrics import EstimateRecord, group_stats, quadrant_matrix, time_series, error_stats
from neo_flight.evaluation.paper_values import PAPER_VALUES, paper_value

__all__ = ["ReportFiles", "write_report", "summarize", "kitti_tables"]

log = logging.getLogger(__name__)

PAPER_HEAD = "paper (its data)"
METHOD_LABELS = {
    "regression": "Regression", "geometric": "Geometric", "geometric_star": "Geometric*",
    "neo": "Neo (noRC)", "neo_rc": "Neo-RC", "neo_rc_oracle": "Neo-RC (truth-gated)", "depth_fixed_scale": "Depth, fixed scale",
}


@dataclass
class ReportFiles:
    out_dir: Path
    files: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _cm(v: float | None) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:+.0f}"


def _pct(v: float | None) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"


def _table(head: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out + [""]


def _label(m: str) -> str:
    return METHOD_LABELS.get(m, m)


def _paper(key: str) -> str:
    try:
        return paper_value(key).text
    except KeyError:
        return ""


# ------------------------------------------------------------------------------------- summaries
def summarize(records: Sequence[EstimateRecord]) -> dict[str, Any]:
    """The tables of the report as plain data (also what results.json holds)."""
    vip = [r for r in records if r.kind == "static_vip" and r.is_vip]
    obs = [r for r in records if r.kind == "static_obstacle" and not r.is_vip]
    dyn = [r for r in records if r.kind == "dynamic" and not r.is_vip]
    adv = [r for r in records if r.kind == "adversarial"]
    base = [r for r in records if not r.method.startswith("neo[")]
    return {
        "by_group": [g.to_json() for g in group_stats(base, ("kind", "method", "class", "scene", "distance"))],
        "vip_by_scene": [g.to_json() for g in group_stats([r for r in vip if not r.method.startswith("neo[")],
                                                          ("method", "scene"))],
        "obstacles_by_class": [g.to_json() for g in group_stats([r for r in obs if not r.method.startswith("neo[")],
                                                                ("method", "class"))],
        "obstacles_by_distance": [g.to_json() for g in group_stats([r for r in obs if not r.method.startswith("neo[")],
                                                                   ("method", "class", "distance"))],
        "quadrants": {f"{m}|{c}": [q.to_json() for q in cells] for (m, c), cells in
                      quadrant_matrix([r for r in dyn if r.method in ("geometric", "geometric_star", "neo", "neo_rc")]).items()},
        "adversarial": [{"tag": tag, **g.to_json()} for tag in sorted({t for r in adv for t in r.adversarial})
                        for g in group_stats([r for r in adv if tag in r.adversarial and not r.method.startswith("neo[")],
                                             ("method", "class"))],
        "normalizations": [g.to_json() for g in group_stats([r for r in records if r.method.startswith("neo[")
                                                             and r.kind in ("static_obstacle", "static_vip")],
                                                            ("method", "class"))],
        "recalibration": [g.to_json() for g in group_stats([r for r in records if r.method in ("neo", "neo_rc")
                                                            and r.kind in ("dynamic", "adversarial")],
                                                           ("method", "sequence"))],
        "fixed_scale": [g.to_json() for g in group_stats([r for r in records if r.method in ("neo", "depth_fixed_scale")],
                                                         ("method", "kind"))],
    }


def kitti_tables(kitti: Sequence[Any]) -> list[str]:
    """Markdown for the KITTI section (objects x methods, errors in percent of the label z)."""
    if not kitti:
        return []
    md = ["## KITTI (real camera, real objects, LiDAR ground truth)", "",
          "Ground truth: label z (centre of the 3D box), so a nearest-surface estimate may sit below it by up to "
          "half the object's length. Depth methods use the projected Velodyne depth in metres as the depth-like "
          "score with m = 1, s = 0 (no calibration); NaN pixels inside a box are filled from the nearest LiDAR "
          "point inside the same box. Cells: estimate (m) and error (estimate − label) / label in %.", ""]
    norms = sorted({k for r in kitti for k in r.estimates if k.startswith("depth[")},
                   key=lambda k: ("lt" not in k, k))
    for source in ("label", "detector"):
        rows = [r for r in kitti if r.box_source == source]
        if not rows:
            continue
        md.append(f"### Boxes from the {'labels' if source == 'label' else 'detector'}")
        md.append("")
        head = ["frame", "object", "occl.", "label z (m)", "3D h (m)"] + (["IoU", "detected as"] if source == "detector" else []) + \
            ["Geometric (table h)", "Geometric* (3D h)"] + [n.replace("depth[", "").rstrip("]") for n in norms]
        body = []
        for r in rows:
            cells = [r.frame_id, r.type, r.occluded, f"{r.label_distance:.2f}", f"{r.height:.2f}"]
            if source == "detector":
                cells.append("–" if r.iou is None else f"{r.iou:.2f}")
                cells.append(r.class_name if r.estimates else "–")
            for k in ["geometric", "geometric_star"] + norms:
                cells.append(f"{r.estimates[k]:.2f} ({r.error_pct(k):+.0f} %)" if k in r.estimates else "–")
            body.append(cells)
        md += _table(head, body)
        notes = [f"{r.frame_id} {r.type}: {'; '.join(r.notes)}" for r in rows if r.notes]
        md += [f"- {n}" for n in notes] + ([""] if notes else [])
    lt = [r for r in kitti if r.box_source == "label" and "depth[lt]" in r.estimates]
    fails = [r for r in lt if r.error_pct("depth[lt]") < -20]
    if fails:
        md += ["**Limitation (LT).** LT takes the nearest 10 % of the box, which is right when the box holds the "
               "object and what is behind it, and wrong when something nearer than the object falls inside the box: "
               + "; ".join(f"{r.frame_id} {r.type} (occlusion state {r.occluded}) LT {r.estimates['depth[lt]']:.1f} m vs "
                           f"label {r.label_distance:.1f} m ({r.error_pct('depth[lt]'):+.0f} %)" for r in fails)
               + ". The median is the better statistic there; LT is kept as the default because it errs short "
                 "(the conservative side for obstacle warnings).", ""]
    return md


# ------------------------------------------------------------------------------------ markdown
def _stats_rows(rows: list[dict], keys: Sequence[str], paper: dict[tuple, str] | None = None) -> list[list[Any]]:
    out = []
    for g in rows:
        k = tuple(g[x] for x in keys)
        cells = [(_label(v) if x == "method" else v) for x, v in zip(keys, k)]
        cells += [g["count"], _cm(g["median_signed"]), f"{_cm(g['q1'])} / {_cm(g['q3'])}", _cm(g["median_abs"]),
                  f"{_cm(g['min'])} / {_cm(g['max'])}", _pct(g["mape"])]
        if paper is not None:
            cells.append(paper.get(k, "") or paper.get(k[:1], ""))
        out.append(cells)
    return out


STATS_HEAD = ["n", "median err (cm)", "Q1 / Q3 (cm)", "median |err| (cm)", "min / max (cm)", "MAPE %"]


def _markdown(results: Any, summary: dict[str, Any], kitti: Sequence[Any] | None) -> list[str]:
    md = ["# NeoFlight evaluation report", "",
          "Errors follow the paper's sign: true − predicted (positive = under-estimate, the object said nearer "
          "than it is). Columns headed **paper (its data)** quote the NeoARCADE paper's numbers on its own Tello "
          "campus videos, for reference; they were not measured here.", ""]
    if results is not None:
        cal = results.calibration
        md += ["## Calibration (calibration subset only; none of these frames is scored)", ""]
        cj = cal.to_json()
        md += _table(["item", "ours", PAPER_HEAD], [
            ["calibration frames", cj["frames"], "10 per distance, one VIP, AM_Simple (§5.4)"],
            ["Regression coefficients", json.dumps({k: round(v, 6) for k, v in (cj["regression"] or {}).items()}),
             "(-2.42, -1.29, 0.0043) for VIP1, in the paper's units (§5.4)"],
            ["Neo best pair (m)", cj["neo"]["pair"] if cj["neo"] else "–", _paper("calib.best_pair")],
            ["Neo (m, s)", f"({cal.neo_m:.4g}, {cal.neo_s:.4g})" if cal.neo_m is not None else "–",
             "(1169, 124.2) for VIP1, Monodepth2 scores (§5.4)"],
            ["fixed-scale baseline", f"{cal.fixed_scale:.4g} from scene {cal.fixed_scale_scene}"
             if cal.fixed_scale is not None else "–", "Monodepth2 KITTI median scale 33.26 (§1)"],
        ])
        md += [f"- {n}" for n in cal.notes] + ([""] if cal.notes else [])
        if summary["vip_by_scene"]:
            md += ["## Static VIP (paper Fig. 'comparison-over-vip')", ""]
            paper = {("regression",): _paper("vip.regression.median_signed"),
                     ("geometric",): _paper("vip.geometric.median_signed"),
                     ("neo",): _paper("vip.neo.median_signed"), ("neo_rc",): _paper("vip.neo.median_signed"),
                     ("depth_fixed_scale",): "Monodepth2 median |err| " + _paper("vip.monodepth2.median_abs")}
            md += _table(["method", "scene"] + STATS_HEAD + [PAPER_HEAD],
                         _stats_rows(summary["vip_by_scene"], ("method", "scene"), paper))
        if summary["obstacles_by_class"]:
            md += ["## Static obstacles (paper Fig. 'static-comparison-over-objects')", ""]
            paper = {("neo", "car"): _paper("static.neo.median_abs.car"),
                     ("neo", "bystander"): _paper("static.neo.median_abs.bystander"),
                     ("neo", "person"): _paper("static.neo.median_abs.bystander"),
                     ("geometric", "bicycle"): _paper("static.geometric.bicycle_pct"),
                     ("geometric", "bystander"): _paper("static.geometric.bystander_pct"),
                     ("geometric_star", "scooter"): _paper("static.geostar_vs_geo.scooter"),
                     ("geometric_star", "car"): _paper("static.geostar_vs_geo.car")}
            md += _table(["method", "class"] + STATS_HEAD + [PAPER_HEAD],
                         _stats_rows(summary["obstacles_by_class"], ("method", "class"), paper))
            md += ["Per distance:", ""]
            md += _table(["method", "class", "distance (m)"] + STATS_HEAD,
                         _stats_rows(summary["obstacles_by_distance"], ("method", "class", "distance")))
        if summary["quadrants"]:
            md += ["## Dynamic obstacles: quadrant matrix (paper Fig. 'heatmap-confusion-matrix', <= 8 m)", "",
                   "Q2: true and predicted <= 4 m; Q3: true <= 4 m, predicted > 4 m (the dangerous miss); "
                   "Q1: true > 4 m, predicted <= 4 m; Q4: both > 4 m. ASE-u / ASE-o: average signed error (cm) of "
                   "under- / over-predictions, frame counts in parentheses.", ""]
            rows = []
            for key, cells in summary["quadrants"].items():
                m, c = key.split("|")
                row = [_label(m), c]
                for q in cells:
                    row.append(f"{_cm(q['ase_u'])} ({q['count_u']}) / {_cm(q['ase_o'])} ({q['count_o']})")
                n = sum(q["count"] for q in cells)
                over = sum(q["count_o"] for q in cells)
                row.append(f"{over}/{n}")
                rows.append(row)
            md += _table(["method", "class", "Q2 u / o", "Q1 u / o", "Q3 u / o", "Q4 u / o", "over-estimated"], rows)
            md += ["Paper (its data): " + "; ".join(_paper(k) for k in ("quad.car.overestimated", "quad.car.neo_near",
                                                                         "quad.scooter.overestimated",
                                                                         "quad.cycle_bystander.overestimated")), ""]
        if summary["recalibration"]:
            md += ["## Neo with vs without recalibration (paper Fig. 'delta-error', §6.4)", ""]
            md += _table(["method", "sequence"] + STATS_HEAD,
                         _stats_rows(summary["recalibration"], ("method", "sequence")))
            if results.recalibrations:
                md += ["Refits (sequence: times in s): " + "; ".join(
                    f"{k}: {', '.join(f'{t:.1f}' for t in v)}" for k, v in sorted(results.recalibrations.items())), ""]
            md += [f"Paper (its data): {_paper('time.car')}", ""]
        if summary["adversarial"]:
            md += ["## Adversarial scenes (paper Fig. 'adversarial')", ""]
            rows = []
            for g, r in zip(summary["adversarial"], _stats_rows(summary["adversarial"], ("method", "class"))):
                box_key = "adv.bystander.box_methods" if g["tag"] == "truncated" else "adv.vip.box_methods"
                key = {"regression": box_key, "geometric": box_key, "neo": "adv.neo", "neo_rc": "adv.neo"}.get(g["method"])
                rows.append([g["tag"]] + r + [_paper(key) if key else ""])
            md += _table(["tag", "method", "class"] + STATS_HEAD + [PAPER_HEAD], rows)
            md += ["The paper calls the box methods' errors here under-predictions; a box that shrinks (bending, "
                   "sitting, truncation) makes them estimate farther, which is negative by the paper's own sign.", ""]
        if summary["normalizations"]:
            md += ["## Normalisation study (paper §4.2: every strategy calibrated on its own scores)", ""]
            paper = {(f"neo[{n}]",): _paper(f"norm.bicycle3m.{n}") for n in
                     ("center", "five_point_center_weighted", "five_point_uniform", "disc", "ring", "lt")}
            rows = _stats_rows(summary["normalizations"], ("method", "class"), paper)
            md += _table(["strategy", "class"] + STATS_HEAD + [PAPER_HEAD + ": bicycle at 3 m"], rows)
        if summary["fixed_scale"]:
            md += ["## What calibration buys: Neo vs one fixed global depth scale", ""]
            md += _table(["method", "kind"] + STATS_HEAD + [PAPER_HEAD],
                         _stats_rows(summary["fixed_scale"], ("method", "kind"),
                                     {("depth_fixed_scale",): "Monodepth2 (KITTI median scale): "
                                      + _paper("static.monodepth2.median_abs")}))
        if results.skipped:
            md += ["## Estimates not made", ""] + [f"- {k}: {v}" for k, v in sorted(results.skipped.items())] + [""]
    if kitti:
        md += kitti_tables(kitti)
    return md


# ------------------------------------------------------------------------------------- figures
def _figures(records: Sequence[EstimateRecord], out: Path, rep: ReportFiles) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        rep.notes.append("matplotlib is not installed: no figures written (pip install 'neo-flight[report]')")
        return
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    # Box plots of signed error per method and distance.
    for kind, title in (("static_vip", "Static VIP"), ("static_obstacle", "Static obstacles")):
        rs = [r for r in records if r.kind == kind and not r.method.startswith("neo[") and (r.is_vip == (kind == "static_vip"))]
        if not rs:
            continue
        methods = sorted({r.method for r in rs})
        dists = sorted({round(r.true_distance * 2) / 2 for r in rs})
        fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(dists) * len(methods) / 2), 4))
        data, pos, colors = [], [], []
        cmap = plt.get_cmap("tab10")
        for i, d in enumerate(dists):
            for j, m in enumerate(methods):
                e = [100 * r.error for r in rs if r.method == m and round(r.true_distance * 2) / 2 == d]
                if e:
                    data.append(e)
                    pos.append(i * (len(methods) + 1) + j)
                    colors.append(cmap(j))
        bp = ax.boxplot(data, positions=pos, widths=0.8, whis=(0, 100), patch_artist=True)
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
        ax.set_xticks([i * (len(methods) + 1) + (len(methods) - 1) / 2 for i in range(len(dists))])
        ax.set_xticklabels([f"{d:g} m" for d in dists])
        ax.axhspan(-30, 30, color="green", alpha=0.08)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("error, true − predicted (cm)")
        ax.set_title(f"{title}: error per method and distance")
        ax.legend([plt.Rectangle((0, 0), 1, 1, color=cmap(j)) for j in range(len(methods))],
                  [_label(m) for m in methods], fontsize=7)
        p = fig_dir / f"box_{kind}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=100)
        plt.close(fig)
        rep.figures.append(p)
    # Quadrant heat maps.
    dyn = [r for r in records if r.kind == "dynamic" and not r.is_vip and r.method in ("geometric", "neo", "neo_rc")]
    qm = quadrant_matrix(dyn)
    classes = sorted({c for _, c in qm})
    if classes:
        methods = sorted({m for m, _ in qm})
        fig, axes = plt.subplots(len(methods), len(classes), figsize=(2.6 * len(classes), 2.4 * len(methods)),
                                 squeeze=False)
        for i, m in enumerate(methods):
            for j, c in enumerate(classes):
                ax = axes[i][j]
                cells = {q.quadrant: q for q in qm.get((m, c), [])}
                grid = np.full((2, 2), np.nan)
                text = [["", ""], ["", ""]]
                for q in cells.values():
                    r, col = (1 if not q.pred_near else 0), (0 if q.true_near else 1)
                    vals = [v for v in (q.ase_u, q.ase_o) if v is not None]
                    if vals:
                        grid[r, col] = 100 * max(vals, key=abs)
                    text[r][col] = f"u {_cm(q.ase_u)} ({q.count_u})\no {_cm(q.ase_o)} ({q.count_o})"
                ax.imshow(np.abs(grid), cmap="RdYlGn_r", vmin=0, vmax=150)
                for r in range(2):
                    for col in range(2):
                        ax.text(col, r, text[r][col], ha="center", va="center", fontsize=7)
                ax.set_xticks([0, 1], ["true ≤4", "true >4"], fontsize=7)
                ax.set_yticks([0, 1], ["pred ≤4", "pred >4"], fontsize=7)
                ax.set_title(f"{_label(m)}: {c}", fontsize=8)
        fig.tight_layout()
        p = fig_dir / "quadrants.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        rep.figures.append(p)
    # Error over time, <= 4 m shaded red, > 4 m grey.
    ts = [s for s in time_series([r for r in records if r.kind == "dynamic" and not r.is_vip
                                  and r.method in ("geometric", "geometric_star", "neo", "neo_rc")])]
    objs = sorted({s.object_id for s in ts})
    if objs:
        fig, axes = plt.subplots(len(objs), 1, figsize=(8, 2.2 * len(objs)), squeeze=False)
        for ax, oid in zip(axes[:, 0], objs):
            ss = [s for s in ts if s.object_id == oid]
            ref = ss[0]
            t = np.asarray(ref.t)
            near = np.asarray(ref.true_distance) <= 4.0
            for k in range(len(t)):
                t0 = t[k] - 0.5
                ax.axvspan(t0, t0 + 1.0, color="red" if near[k] else "grey", alpha=0.12, lw=0)
            for s in ss:
                ax.plot(s.t, s.error, marker=".", label=_label(s.method))
            ax2 = ax.twinx()
            ax2.plot(ref.t, ref.true_distance, color="purple", lw=0.8)
            ax2.set_ylabel("true d (m)", color="purple", fontsize=7)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_ylabel("error (m)")
            ax.set_title(oid, fontsize=8)
            ax.legend(fontsize=6)
        axes[-1, 0].set_xlabel("t (s)")
        fig.tight_layout()
        p = fig_dir / "error_over_time.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        rep.figures.append(p)


# ------------------------------------------------------------------------------------- entry point
def write_report(out_dir: str | Path, results: Any = None, kitti: Sequence[Any] | None = None,
                 figures: bool = True, kitti_eval: Any = None) -> ReportFiles:
    """Write the report files for an `EvalResults` and/or KITTI results into `out_dir`.

    With `kitti_eval` (a `kitti_eval.KittiEval`), its results are the KITTI results, objects.csv
    is written and report.md gets its section (Neo on a real network) instead of the LiDAR tables.
    """
    if kitti_eval is not None and kitti is None:
        kitti = kitti_eval.results
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = ReportFiles(out)
    records = list(results.records) if results is not None else []
    summary = summarize(records)
    doc: dict[str, Any] = {"summary": summary, "paper_values": [asdict(v) for v in PAPER_VALUES]}
    if results is not None:
        doc.update({
            "calibration": results.calibration.to_json(),
            "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(results.options).items()},
            "skipped": results.skipped,
            "recalibrations": results.recalibrations,
            "dataset": results.dataset_meta,
            "records": [r.to_json() for r in records],
        })
    if kitti:
        doc["kitti"] = [r.to_json() for r in kitti]
    if kitti_eval is not None:
        from dataclasses import asdict as _asdict

        from neo_flight.evaluation.kitti_report import write_objects_csv

        doc["kitti_neo_fits"] = {f"{fr}/{typ}": {n: _asdict(f) for n, f in d.items()}
                                 for (fr, typ), d in kitti_eval.fits.items()}
        rep.files.append(write_objects_csv(out / "objects.csv", kitti_eval.results))
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=float))
    rep.files.append(out / "results.json")
    with (out / "results.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        cols = ["section", "kind", "method", "class", "scene", "distance", "count", "median_signed", "median_abs",
                "q1", "q3", "min", "max", "mape"]
        w.writerow(cols)
        for g in summary["by_group"]:
            w.writerow(["estimates"] + [g.get(c) for c in cols[1:]])
        for g in summary["normalizations"]:
            w.writerow(["normalizations", "static", g["method"], g["class"], ""] + [g.get(c) for c in cols[5:]])
        for r in kitti or []:
            for m, v in r.estimates.items():
                e = error_stats([r.label_distance], [v])
                w.writerow(["kitti", r.box_source, m, r.type, r.frame_id, r.label_distance, 1, e.median_signed,
                            e.median_abs, e.q1, e.q3, e.min, e.max, e.mape])
    rep.files.append(out / "results.csv")
    if figures:
        _figures(records, out, rep)
    md = _markdown(results, summary, None if kitti_eval is not None else kitti)
    if kitti_eval is not None:
        from neo_flight.evaluation.kitti_report import kitti_eval_markdown

        md += kitti_eval_markdown(kitti_eval)
    if rep.figures:
        md += ["## Figures", ""] + [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in rep.figures] + [""]
    md += [f"> {n}" for n in rep.notes]
    (out / "report.md").write_text("\n".join(md) + "\n")
    rep.files.append(out / "report.md")
    return rep
