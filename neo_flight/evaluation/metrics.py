"""Error statistics the paper reports, over per-object estimate records.

Sign convention (paper §6): error = true - predicted. Positive = under-estimate (object said to be
nearer than it is: the conservative side), negative = over-estimate.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

__all__ = [
    "EstimateRecord",
    "ErrorStats",
    "error_stats",
    "distance_bin",
    "group_stats",
    "QuadrantCell",
    "quadrant_matrix",
    "QUADRANTS",
]


@dataclass(frozen=True)
class EstimateRecord:
    """One method's distance for one labelled object in one frame."""

    method: str
    class_name: str
    scene: str
    kind: str
    true_distance: float
    predicted: float
    frame_index: int
    t: float = 0.0
    sequence: str = "default"
    is_vip: bool = False
    object_id: str | None = None
    adversarial: tuple[str, ...] = ()
    #: The frame's scene tags followed by the object's own tags.
    tags: tuple[str, ...] = ()

    @property
    def error(self) -> float:
        """Signed error, paper sign: true - predicted (m)."""
        return self.true_distance - self.predicted

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["error"] = self.error
        d["adversarial"] = list(self.adversarial)
        d["tags"] = list(self.tags)
        return d


@dataclass(frozen=True)
class ErrorStats:
    """Summary of signed errors (m) for one group; MAPE in percent."""

    count: int
    median_signed: float
    median_abs: float
    q1: float
    q3: float
    min: float
    max: float
    mape: float
    mean_signed: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def error_stats(true: Sequence[float] | np.ndarray, predicted: Sequence[float] | np.ndarray) -> ErrorStats:
    """Stats of true - predicted; an empty group gives count 0 and NaNs."""
    t = np.asarray(true, dtype=np.float64)
    p = np.asarray(predicted, dtype=np.float64)
    if t.shape != p.shape:
        raise ValueError(f"true and predicted differ in shape: {t.shape} vs {p.shape}")
    if t.size == 0:
        nan = math.nan
        return ErrorStats(0, nan, nan, nan, nan, nan, nan, nan, nan)
    e = t - p
    q1, med, q3 = np.percentile(e, [25, 50, 75])
    return ErrorStats(
        count=int(e.size),
        median_signed=float(med),
        median_abs=float(np.median(np.abs(e))),
        q1=float(q1),
        q3=float(q3),
        min=float(e.min()),
        max=float(e.max()),
        mape=float(100.0 * np.mean(np.abs(e) / t)),
        mean_signed=float(e.mean()),
    )


def distance_bin(d: float, step: float = 0.5) -> float:
    """The true distance rounded to the protocol's step (2.0, 2.5, ... m)."""
    return round(round(d / step) * step, 3)


KEYS: dict[str, Callable[[EstimateRecord], Any]] = {
    "method": lambda r: r.method,
    "class": lambda r: r.class_name,
    "scene": lambda r: r.scene,
    "kind": lambda r: r.kind,
    "distance": lambda r: distance_bin(r.true_distance),
    "vip": lambda r: r.is_vip,
    "sequence": lambda r: r.sequence,
}


@dataclass(frozen=True)
class GroupRow:
    key: dict[str, Any]
    stats: ErrorStats

    def to_json(self) -> dict[str, Any]:
        return {**self.key, **self.stats.to_json()}


def group_stats(records: Iterable[EstimateRecord], keys: Sequence[str] = ("method", "class", "scene", "distance"),
                where: Callable[[EstimateRecord], bool] | None = None) -> list[GroupRow]:
    """Error stats per distinct combination of `keys` (names from `KEYS`), sorted by key."""
    for k in keys:
        if k not in KEYS:
            raise ValueError(f"unknown grouping key {k!r}; choose from {sorted(KEYS)}")
    groups: dict[tuple, list[EstimateRecord]] = {}
    for r in records:
        if where is not None and not where(r):
            continue
        groups.setdefault(tuple(KEYS[k](r) for k in keys), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda x: tuple(str(v) if not isinstance(v, float) else f"{v:08.3f}" for v in x)):
        rs = groups[key]
        rows.append(GroupRow(dict(zip(keys, key)), error_stats([r.true_distance for r in rs], [r.predicted for r in rs])))
    return rows


#: Quadrants of the paper's matrix (Fig. heatmap): (name, true <= thr, predicted <= thr).
QUADRANTS = (
    ("Q2", True, True),    # top left: near and predicted near
    ("Q1", False, True),   # far but predicted near (under-estimate of far objects)
    ("Q3", True, False),   # near but predicted far (the dangerous miss)
    ("Q4", False, False),  # far and predicted far
)


@dataclass(frozen=True)
class QuadrantCell:
    """ASE (average signed error, m) of under- and over-predictions in one quadrant, with frame counts."""

    quadrant: str
    true_near: bool
    pred_near: bool
    count: int
    ase_u: float | None
    count_u: int
    ase_o: float | None
    count_o: int

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def quadrant_matrix(records: Iterable[EstimateRecord], threshold: float = 4.0, max_distance: float = 8.0
                    ) -> dict[tuple[str, str], list[QuadrantCell]]:
    """Per (method, class): the four quadrants of true/predicted <= `threshold` (paper limits to <= 8 m)."""
    groups: dict[tuple[str, str], list[EstimateRecord]] = {}
    for r in records:
        if r.true_distance > max_distance:
            continue
        groups.setdefault((r.method, r.class_name), []).append(r)
    out: dict[tuple[str, str], list[QuadrantCell]] = {}
    for key in sorted(groups):
        cells = []
        for name, tn, pn in QUADRANTS:
            rs = [r for r in groups[key] if (r.true_distance <= threshold) == tn and (r.predicted <= threshold) == pn]
            under = [r.error for r in rs if r.error > 0]
            over = [r.error for r in rs if r.error < 0]
            cells.append(QuadrantCell(
                name, tn, pn, len(rs),
                float(np.mean(under)) if under else None, len(under),
                float(np.mean(over)) if over else None, len(over),
            ))
        out[key] = cells
    return out


@dataclass
class TimeSeries:
    """Signed error over time for one object and method (the paper's error-over-time figure)."""

    method: str
    object_id: str
    class_name: str
    t: list[float] = field(default_factory=list)
    true_distance: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)


def time_series(records: Iterable[EstimateRecord]) -> list[TimeSeries]:
    """Group dynamic records into per (sequence/object, method) series sorted by time."""
    series: dict[tuple[str, str], TimeSeries] = {}
    for r in sorted(records, key=lambda r: r.t):
        oid = f"{r.sequence}/{r.object_id or r.class_name}"
        s = series.setdefault((oid, r.method), TimeSeries(r.method, oid, r.class_name))
        s.t.append(r.t)
        s.true_distance.append(r.true_distance)
        s.error.append(r.error)
    return [series[k] for k in sorted(series)]
