"""The calibration YAML written by `neo-flight calibrate` and read by the flight pipeline.

Layout (SI units; boxes in frame pixels of the calibration camera)::

    version: 1
    source: calib.jsonl              # where the frames came from
    vest_height_m: 0.63
    regression:                      # d = a*w + b*h + c*A + intercept
      a: ..  b: ..  c: ..  intercept: ..
      features: [w, h, area]
      fit_range: {w_px: [lo, hi], h_px: [lo, hi], distance_m: [lo, hi], aspect: h/w}
      monotonic: true
    focal: {focal_px: .., q1: .., q3: .., n: ..}
    neo:                             # d = m*score + s
      m: ..  s: ..
      method: lt
      percentile: 10.0
      stride: 1
      pair_m: [2.5, 4.0]             # the chosen calibration pair
      samples: {scores: [..], distances_m: [..]}   # the n_o samples the recalibrator refits on
      pairs: [{pair_m: [..], m: .., s: .., sum_abs_median_error_m: .., sum_signed_median_error_m: ..}]

Every section is optional; a loader problem raises `CalibrationError` naming the file
and listing every problem found.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from neo_flight.errors import CalibrationError
from neo_flight.estimation import (
    NORMALIZATIONS,
    REGRESSION_FEATURES,
    FitRange,
    GeometricEstimator,
    NeoEstimator,
    Recalibrator,
    RegressionEstimator,
)

__all__ = [
    "Calibration",
    "RegressionCalibration",
    "FocalCalibration",
    "NeoCalibration",
    "read_calibration",
    "write_calibration",
    "calibration_to_mapping",
    "calibration_from_mapping",
    "format_calibration",
    "calibration_warnings",
]

FORMAT_VERSION = 1

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RegressionCalibration:
    a: float
    b: float
    c: float
    intercept: float
    features: tuple[str, ...] = REGRESSION_FEATURES
    fit_range: FitRange | None = None
    monotonic: bool | None = None

    def estimator(self) -> RegressionEstimator:
        return RegressionEstimator(self.a, self.b, self.c, self.intercept, features=self.features,
                                   fit_range=self.fit_range)


@dataclass(frozen=True)
class FocalCalibration:
    focal_px: float
    q1: float | None = None
    q3: float | None = None
    n: int = 0


@dataclass(frozen=True)
class NeoCalibration:
    m: float
    s: float
    method: str = "lt"
    percentile: float = 10.0
    stride: int = 1
    pair: tuple[float, float] | None = None
    #: The n_o calibration samples (scores, distances in m) from the chosen pair.
    scores: tuple[float, ...] = ()
    distances: tuple[float, ...] = ()
    #: Per-pair results: dicts with pair_m, m, s, sum_abs_median_error_m, sum_signed_median_error_m.
    pairs: tuple[dict, ...] = ()

    def estimator(self) -> NeoEstimator:
        kw: dict[str, Any] = {"stride": self.stride}
        if self.method == "lt":
            kw["percentile"] = self.percentile
        return NeoEstimator(self.m, self.s, self.method, **kw)

    def recalibrator(self, cfg: Any | None = None) -> Recalibrator:
        """A `Recalibrator` seeded with these samples; `cfg` is a RecalibrationConfig (None: defaults)."""
        if cfg is None:
            return Recalibrator(self.m, self.s, self.scores, self.distances)
        return Recalibrator.from_config(self.m, self.s, self.scores, self.distances, cfg)


@dataclass(frozen=True)
class Calibration:
    regression: RegressionCalibration | None = None
    focal: FocalCalibration | None = None
    neo: NeoCalibration | None = None
    vest_height_m: float = 0.63
    source: str = ""
    version: int = FORMAT_VERSION
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def focal_px(self) -> float | None:
        return self.focal.focal_px if self.focal else None

    def geometric_estimator(self, class_heights: Mapping[str, float] | None = None) -> GeometricEstimator:
        if self.focal is None:
            raise CalibrationError("this calibration holds no focal length: run `neo-flight calibrate` with box data")
        return GeometricEstimator(self.focal.focal_px, class_heights)


# -- mapping <-> dataclasses ------------------------------------------------------------

def _pair_list(p: tuple[float, float]) -> list[float]:
    return [float(p[0]), float(p[1])]


def calibration_to_mapping(cal: Calibration) -> dict[str, Any]:
    out: dict[str, Any] = {"version": cal.version, "source": cal.source, "vest_height_m": float(cal.vest_height_m)}
    if cal.notes:
        out["notes"] = list(cal.notes)
    if cal.regression is not None:
        r = cal.regression
        reg: dict[str, Any] = {"a": float(r.a), "b": float(r.b), "c": float(r.c), "intercept": float(r.intercept),
                               "features": list(r.features)}
        if r.fit_range is not None:
            fr = r.fit_range
            reg["fit_range"] = {"w_px": [fr.w_min, fr.w_max], "h_px": [fr.h_min, fr.h_max],
                                "distance_m": [fr.d_min, fr.d_max], "aspect": fr.aspect}
        reg["monotonic"] = r.monotonic
        out["regression"] = reg
    if cal.focal is not None:
        f = cal.focal
        out["focal"] = {"focal_px": float(f.focal_px), "q1": f.q1, "q3": f.q3, "n": int(f.n)}
    if cal.neo is not None:
        n = cal.neo
        out["neo"] = {
            "m": float(n.m), "s": float(n.s), "method": n.method, "percentile": float(n.percentile),
            "stride": int(n.stride), "pair_m": _pair_list(n.pair) if n.pair else None,
            "samples": {"scores": [float(v) for v in n.scores], "distances_m": [float(v) for v in n.distances]},
            "pairs": [dict(p) for p in n.pairs],
        }
    return out


class _Reader:
    """Pulls typed values out of a mapping, collecting every problem with its key path."""

    def __init__(self) -> None:
        self.problems: list[str] = []

    def num(self, data: Mapping, key: str, path: str, *, required: bool = True, positive: bool = False,
            default: Any = None) -> Any:
        if key not in data or data[key] is None:
            if required:
                self.problems.append(f"{path}.{key}: missing, expected a number")
            return default
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            self.problems.append(f"{path}.{key}: got {v!r}, expected a finite number")
            return default
        if positive and v <= 0:
            self.problems.append(f"{path}.{key}: got {v!r}, expected > 0")
            return default
        return float(v)

    def nums(self, data: Mapping, key: str, path: str, length: int | None = None) -> list[float] | None:
        v = data.get(key)
        if v is None:
            return None
        if not isinstance(v, list) or (length is not None and len(v) != length) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x)) for x in v):
            want = f"a list of {length} numbers" if length else "a list of numbers"
            self.problems.append(f"{path}.{key}: got {v!r}, expected {want}")
            return None
        return [float(x) for x in v]

    def section(self, data: Mapping, key: str) -> Mapping | None:
        v = data.get(key)
        if v is None:
            return None
        if not isinstance(v, Mapping):
            self.problems.append(f"{key}: got {type(v).__name__}, expected a mapping")
            return None
        return v

    def unknown(self, data: Mapping, known: set[str], path: str) -> None:
        for k in data:
            if k not in known:
                self.problems.append(f"{path}{'.' if path else ''}{k}: unknown key (known: {', '.join(sorted(known))})")


def calibration_from_mapping(data: Any, source: str = "<mapping>") -> Calibration:
    """Build a `Calibration` from parsed YAML; `CalibrationError` lists every problem."""
    if not isinstance(data, Mapping):
        raise CalibrationError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    rd = _Reader()
    rd.unknown(data, {"version", "source", "vest_height_m", "notes", "regression", "focal", "neo"}, "")
    version = data.get("version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        rd.problems.append(f"version: got {version!r}, this NeoFlight reads version {FORMAT_VERSION}")
    vest = rd.num(data, "vest_height_m", "", required=False, positive=True, default=0.63)
    reg = focal = neo = None
    r = rd.section(data, "regression")
    if r is not None:
        rd.unknown(r, {"a", "b", "c", "intercept", "features", "fit_range", "monotonic"}, "regression")
        a, b = rd.num(r, "a", "regression"), rd.num(r, "b", "regression")
        c = rd.num(r, "c", "regression", required=False, default=0.0)
        icpt = rd.num(r, "intercept", "regression", required=False, default=0.0)
        feats = r.get("features", list(REGRESSION_FEATURES))
        if not isinstance(feats, list) or not feats or any(f not in REGRESSION_FEATURES for f in feats):
            rd.problems.append(f"regression.features: got {feats!r}, expected a list from {list(REGRESSION_FEATURES)}")
            feats = list(REGRESSION_FEATURES)
        fr = None
        frm = r.get("fit_range")
        if frm is not None:
            if not isinstance(frm, Mapping):
                rd.problems.append("regression.fit_range: expected a mapping")
            else:
                w = rd.nums(frm, "w_px", "regression.fit_range", 2)
                h = rd.nums(frm, "h_px", "regression.fit_range", 2)
                dd = rd.nums(frm, "distance_m", "regression.fit_range", 2)
                asp = rd.num(frm, "aspect", "regression.fit_range", required=False, positive=True)
                if w and h and dd:
                    fr = FitRange(w[0], w[1], h[0], h[1], dd[0], dd[1], asp)
                else:
                    rd.problems.append("regression.fit_range: needs w_px, h_px and distance_m as [lo, hi]")
        mono = r.get("monotonic")
        if a is not None and b is not None and a == 0 and b == 0 and not c:
            rd.problems.append("regression: a, b and c are all 0, so every box gives the same distance; "
                               "recalibrate with `neo-flight calibrate` on frames at several distances")
        if a is not None and b is not None:
            reg = RegressionCalibration(a, b, c, icpt, tuple(feats), fr, mono if isinstance(mono, bool) else None)
    f = rd.section(data, "focal")
    if f is not None:
        rd.unknown(f, {"focal_px", "q1", "q3", "n"}, "focal")
        fpx = rd.num(f, "focal_px", "focal", positive=True)
        q1 = rd.num(f, "q1", "focal", required=False, positive=True)
        q3 = rd.num(f, "q3", "focal", required=False, positive=True)
        nn = f.get("n", 0)
        if fpx is not None:
            focal = FocalCalibration(fpx, q1, q3, int(nn) if isinstance(nn, int) else 0)
    n = rd.section(data, "neo")
    if n is not None:
        rd.unknown(n, {"m", "s", "method", "percentile", "stride", "pair_m", "samples", "pairs"}, "neo")
        m, s = rd.num(n, "m", "neo"), rd.num(n, "s", "neo")
        if m is not None and m <= 0:
            rd.problems.append(f"neo.m: got {m!r}, expected > 0 (larger depth scores mean farther; 0 makes every "
                               f"distance the constant s); recalibrate with `neo-flight calibrate`")
            m = None
        method = n.get("method", "lt")
        if method not in NORMALIZATIONS:
            rd.problems.append(f"neo.method: got {method!r}, expected one of {', '.join(NORMALIZATIONS)}")
        pct = rd.num(n, "percentile", "neo", required=False, positive=True, default=10.0)
        stride = n.get("stride", 1)
        if not isinstance(stride, int) or isinstance(stride, bool) or stride < 1:
            rd.problems.append(f"neo.stride: got {stride!r}, expected an integer >= 1")
            stride = 1
        pair = rd.nums(n, "pair_m", "neo", 2)
        smp = n.get("samples") or {}
        scores: list[float] = []
        dists: list[float] = []
        if not isinstance(smp, Mapping):
            rd.problems.append("neo.samples: expected a mapping with scores and distances_m")
        else:
            scores = rd.nums(smp, "scores", "neo.samples") or []
            dists = rd.nums(smp, "distances_m", "neo.samples") or []
            if len(scores) != len(dists):
                rd.problems.append(f"neo.samples: {len(scores)} scores but {len(dists)} distances_m")
        pairs = n.get("pairs") or []
        if not isinstance(pairs, list) or not all(isinstance(p, Mapping) for p in pairs):
            rd.problems.append("neo.pairs: expected a list of mappings")
            pairs = []
        if m is not None and s is not None and method in NORMALIZATIONS:
            neo = NeoCalibration(m, s, method, pct, stride, tuple(pair) if pair else None, tuple(scores),
                                 tuple(dists), tuple(dict(p) for p in pairs))
    notes = data.get("notes") or []
    if rd.problems:
        raise CalibrationError(f"invalid calibration file {source}:\n  - " + "\n  - ".join(rd.problems))
    return Calibration(reg, focal, neo, vest, str(data.get("source", "")), FORMAT_VERSION,
                       tuple(str(x) for x in notes) if isinstance(notes, list) else ())


def read_calibration(path: str | Path) -> Calibration:
    """Load a calibration YAML; errors name the file and every problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration file {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"calibration file {p} is not a text file (byte {exc.start} is not UTF-8); "
                               f"give the YAML that `neo-flight calibrate --out` wrote") from exc
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        raise CalibrationError(f"calibration file {p} is not valid YAML: {exc}") from exc
    cal = calibration_from_mapping(data, str(p))
    for w in calibration_warnings(cal):
        log.warning("calibration file %s: %s", p, w)
    return cal


def calibration_warnings(cal: Calibration) -> list[str]:
    """What a loaded calibration will not do (shown by `calibrate`, `calibrate --show` and logged on load)."""
    out = []
    if cal.neo is not None and len(cal.neo.scores) < 2:
        out.append(f"neo holds {len(cal.neo.scores)} calibration sample(s): dynamic recalibration needs at least 2, "
                   f"so it is disabled; calibrate on more frames of the pair to enable it")
    if cal.regression is not None and cal.regression.monotonic is False:
        out.append("regression is not monotonic (larger boxes do not always mean nearer), so its distances can "
                   "run the wrong way; it was kept with --allow-nonmonotonic")
    return out


def write_calibration(cal: Calibration, path: str | Path) -> Path:
    """Write `cal` as YAML (parent folders are created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8") as fh:
        fh.write("# NeoFlight calibration (neo-flight calibrate). SI units; boxes in frame pixels.\n")
        yaml.safe_dump(calibration_to_mapping(cal), fh, sort_keys=False, default_flow_style=None)
    return p


def format_calibration(cal: Calibration) -> str:
    """Human-readable summary for `neo-flight calibrate --show`."""
    lines = [f"calibration from {cal.source or '?'} (vest height {cal.vest_height_m:.3f} m)"]
    if cal.regression:
        r = cal.regression
        lines.append(f"regression  d = {r.a:.6g}*w + {r.b:.6g}*h + {r.c:.6g}*A + {r.intercept:.6g}  "
                     f"features={list(r.features)}")
        if r.fit_range:
            fr = r.fit_range
            lines.append(f"  fitted on w {fr.w_min:.0f}-{fr.w_max:.0f} px, h {fr.h_min:.0f}-{fr.h_max:.0f} px, "
                         f"{fr.d_min:.2f}-{fr.d_max:.2f} m; monotonic: {r.monotonic}")
    else:
        lines.append("regression  (none)")
    if cal.focal:
        f = cal.focal
        q = f"  Q1 {f.q1:.1f}  Q3 {f.q3:.1f}" if f.q1 is not None and f.q3 is not None else ""
        lines.append(f"focal       {f.focal_px:.1f} px{q}  ({f.n} frames)")
    else:
        lines.append("focal       (none)")
    if cal.neo:
        n = cal.neo
        pair = f"{n.pair[0]:g}-{n.pair[1]:g} m" if n.pair else "?"
        lines.append(f"neo         d = {n.m:.6g}*score + {n.s:.6g}  method={n.method} percentile={n.percentile:g} "
                     f"stride={n.stride}  pair {pair}  n_o={len(n.scores)}")
        for p in n.pairs:
            pm = p.get("pair_m", ["?", "?"])
            lines.append(f"  pair {pm[0]:g}-{pm[1]:g} m: m={p.get('m', float('nan')):.5g} s={p.get('s', float('nan')):.5g}"
                         f"  sum|median err| {p.get('sum_abs_median_error_m', float('nan')):.3f} m"
                         f"  sum median err {p.get('sum_signed_median_error_m', float('nan')):+.3f} m")
    else:
        lines.append("neo         (none)")
    lines.extend(f"note: {t}" for t in cal.notes)
    lines.extend(f"warning: {t}" for t in calibration_warnings(cal))
    return "\n".join(lines)
