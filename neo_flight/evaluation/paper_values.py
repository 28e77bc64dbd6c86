"""Numbers the NeoARCADE paper reports on its own (Tello, campus) data, with where each comes from.

These are printed beside our results, always marked as the paper's: they are not targets our
simulated or KITTI runs must hit, but the reference a reader compares against. Errors in metres,
paper sign (true - predicted; positive = under-estimate).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperValue", "PAPER_VALUES", "paper_value", "paper_values_for"]


@dataclass(frozen=True)
class PaperValue:
    key: str
    text: str  # the value as the paper states it
    source: str  # table / figure / section
    low: float | None = None  # numeric range when it is one (m, %, or count as `unit` says)
    high: float | None = None
    unit: str = "m"


PAPER_VALUES: tuple[PaperValue, ...] = (
    # §6.1, Fig. comparison-over-vip (static VIP, 3 VIPs x 3 scenes x 2-4 m)
    PaperValue("vip.regression.median_signed", "-8 to 7 cm median error; Q1-Q3 within ±20 cm", "Fig. 'comparison-over-vip', §6.1", -0.08, 0.07),
    PaperValue("vip.geometric.median_signed", "-18 to -2 cm median, peak -39 cm", "Fig. 'comparison-over-vip', §6.1", -0.18, -0.02),
    PaperValue("vip.neo.median_signed", "max median ±25 cm, higher spread in AM_Complex", "Fig. 'comparison-over-vip', §6.1", -0.25, 0.25),
    PaperValue("vip.monodepth2.median_abs", "141 / 174 / 162 cm (AM_Complex / AM_Simple / PM_Complex)", "§6.1 (SOTA)", 1.41, 1.74),
    PaperValue("vip.midas_zoe.median_abs", "154 / 174 / 196 cm", "§6.1 (SOTA)", 1.54, 1.96),
    # §6.2, Fig. static-comparison-over-objects, and §1 Fig. baselines-comparison
    PaperValue("static.neo.median_abs.car", "60 cm (peak median error for cars 56 cm in §6.2)", "Fig. 'baselines-comparison' §1; Fig. 'static-comparison-over-objects' §6.2", 0.56, 0.60),
    PaperValue("static.neo.median_abs.bystander", "16 cm", "Fig. 'baselines-comparison', §1", 0.16, 0.16),
    PaperValue("static.neo.median_abs.other", "within 35 cm median for non-car obstacles", "§6.2", None, 0.35),
    PaperValue("static.geometric.bicycle_pct", "bicycles at 3-2 m: 26-124 % error (truncation)", "§6.2", 26.0, 124.0, "%"),
    PaperValue("static.geometric.bystander_pct", "bystanders cropped from 3 m: 85 % error", "§6.2", 85.0, 85.0, "%"),
    PaperValue("static.geostar_vs_geo.scooter", "Geo* median error 39 cm larger than Geo (scooter)", "§6.2", 0.39, 0.39),
    PaperValue("static.geostar_vs_geo.car", "Geo* median error 72 cm smaller than Geo (car)", "§6.2", -0.72, -0.72),
    PaperValue("static.neo_vs_sota", "Neo up to 5.3x lower error than Geo*, 14.3x than MiDaS, 14.6x than Monodepth2", "§1, Fig. 'baselines-comparison'", 5.3, 14.6, "x"),
    PaperValue("static.monodepth2.median_abs", "98-264 cm (obstacles)", "§6.3 (SOTA)", 0.98, 2.64),
    # §4.2 normalisation (bicycle at 3 m)
    PaperValue("norm.bicycle3m.center", "3.23 m", "§4.2", 3.23, 3.23),
    PaperValue("norm.bicycle3m.five_point_center_weighted", "5.19 m", "§4.2", 5.19, 5.19),
    PaperValue("norm.bicycle3m.five_point_uniform", "6.37 m", "§4.2", 6.37, 6.37),
    PaperValue("norm.bicycle3m.disc", "3.85 m", "§4.2", 3.85, 3.85),
    PaperValue("norm.bicycle3m.ring", "4.62 m", "§4.2", 4.62, 4.62),
    PaperValue("norm.bicycle3m.lt", "3.16 m (best)", "§4.2", 3.16, 3.16),
    # §5.4 calibration
    PaperValue("calib.best_pair", "(2.5 m, 4 m)", "§5.4 Neo model", 2.5, 4.0),
    PaperValue("calib.focal_px", "Q1 1538, Q2 1592, Q3 1610 px (Tello)", "§3.2", 1538.0, 1610.0, "px"),
    # §6.3, Fig. heatmap-confusion-matrix (dynamic, <= 8 m)
    PaperValue("quad.car.overestimated", "Geometric over-estimates 39/39 frames, Neo 7/39", "Fig. 'heatmap-confusion-matrix', §6.3"),
    PaperValue("quad.car.neo_near", "Neo <= 4 m: ASE-u 68 cm, ASE-o 81 cm (65 cm better than Geometric)", "Fig. 'heatmap-confusion-matrix', §6.3"),
    PaperValue("quad.car.geo_over", "Geometric over-estimates by 251 cm", "Fig. 'heatmap-confusion-matrix', §6.3", -2.51, -2.51),
    PaperValue("quad.scooter.overestimated", "Geometric 15/15, Neo 7/15; Neo ASE-o <= 4 m: 1 cm", "Fig. 'heatmap-confusion-matrix', §6.3"),
    PaperValue("quad.cycle_bystander.overestimated", "Geometric all frames, Neo 52 %", "Fig. 'heatmap-confusion-matrix', §6.3", 52.0, 52.0, "%"),
    PaperValue("quad.bystander.q2", "Neo-o ~70 % below Geo-o in Q2", "Fig. 'quadrant-analysis', §6.3"),
    # §6.4, Fig. delta-error (error over time)
    PaperValue("time.car", "Neo-noRC and Neo-RC ±1.1 m within 4 m; Geometric to -3.0 m, Geo* -2.0 m", "Fig. 'delta-error', §6.4"),
    # §6.5, Fig. adversarial
    PaperValue("adv.vip.box_methods", "Regression / Geometric under-predict 60-90 cm (VIP bends/sits)", "Fig. 'adversarial', §6.5", 0.60, 0.90),
    PaperValue("adv.bystander.box_methods", "> 120 cm under-prediction (truncated bystander)", "Fig. 'adversarial', §6.5", 1.20, None),
    PaperValue("adv.neo", "Neo median error <= 30 cm in all adversarial cases", "Fig. 'adversarial', §6.5", None, 0.30),
    PaperValue("adv.monodepth2", "Monodepth2 >= 201 cm; MiDaS+ZoeDepth 119-245 cm", "§6.5 (SOTA)", 1.19, 2.45),
)

_BY_KEY = {v.key: v for v in PAPER_VALUES}


def paper_value(key: str) -> PaperValue:
    """The paper value with this key (KeyError names the known keys' prefix)."""
    try:
        return _BY_KEY[key]
    except KeyError:
        raise KeyError(f"no paper value {key!r}; known: {sorted(_BY_KEY)}") from None


def paper_values_for(prefix: str) -> list[PaperValue]:
    return [v for v in PAPER_VALUES if v.key.startswith(prefix)]
