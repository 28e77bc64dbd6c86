"""Numbers of a campaign: Wilson intervals on rates, per-run headline values, summaries per profile."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["Rate", "wilson", "headline", "summarize", "quantiles", "Z95"]

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Rate:
    """k of n, with its Wilson score interval (Wilson 1927; the usual choice for small n and rates near 0/1)."""

    k: int
    n: int
    lo: float | None
    hi: float | None

    @property
    def p(self) -> float | None:
        return self.k / self.n if self.n else None

    def to_json(self) -> dict:
        return {"k": self.k, "n": self.n, "rate": self.p, "ci95": [self.lo, self.hi]}

    def text(self) -> str:
        if not self.n:
            return "n/a"
        return f"{100 * self.p:.0f} % ({self.k}/{self.n}; 95 % CI {100 * self.lo:.0f}–{100 * self.hi:.0f} %)"


def wilson(k: int, n: int, z: float = Z95) -> Rate:
    """Wilson score interval for k successes in n trials."""
    if n <= 0:
        return Rate(k, 0, None, None)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return Rate(k, n, max(0.0, centre - half), min(1.0, centre + half))


def _get(m: Mapping[str, Any] | None, *path: str) -> Any:
    cur: Any = m
    for p in path:
        if not isinstance(cur, Mapping):
            return None
        cur = cur.get(p)
    return cur


def headline(metrics: Mapping[str, Any] | None) -> dict[str, Any]:
    """The per-run values the report ranks and plots. Cue numbers come from `cues.strict` when the metrics
    have it (by object and level), else from the plain `cues` block (all levels: `cue_source` says which)."""
    strict = _get(metrics, "cues", "strict")
    out = {"min_distance_m": _get(metrics, "follow", "min_vip_distance_m"),
           "time_in_band": _get(metrics, "follow", "time_in_band_frac"),
           "collisions": _get(metrics, "collisions")}
    if isinstance(strict, Mapping):
        imm = _get(strict, "by_level", "imminent") or {}
        eps, cued = imm.get("episodes"), imm.get("cued")
        out.update(recall=strict.get("recall"), false_alarms_per_min=strict.get("false_alarms_per_min"),
                   missed_imminent=(eps - cued) if eps is not None and cued is not None else None,
                   hazards=strict.get("episodes"), hazards_cued=strict.get("cued"), cue_source="cues.strict")
    else:
        true, cued = _get(metrics, "cues", "hazards_true"), _get(metrics, "cues", "hazards_cued")
        out.update(recall=_get(metrics, "cues", "recall"),
                   false_alarms_per_min=_get(metrics, "cues", "false_alarms_per_min"),
                   missed_imminent=(true - cued) if true is not None and cued is not None else None,
                   hazards=true, hazards_cued=cued, cue_source="cues (all levels)")
    return out


def quantiles(values: Iterable[float | None], qs: Sequence[float] = (0.0, 0.05, 0.5, 0.95, 1.0)) -> dict | None:
    import numpy as np

    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return None
    return {f"p{int(round(100 * q))}": float(np.quantile(v, q)) for q in qs} | {"n": int(v.size)}


def _pass_rate(outs: Sequence[Mapping[str, Any]]) -> Rate | None:
    verdicts = [o.get("expect") for o in outs]
    if any(v is None and o["status"] == "ok" for v, o in zip(verdicts, outs)):
        return None  # no checker: no verdict
    return wilson(sum(1 for v in verdicts if v and v.get("passed")), len(outs))


def summarize(outcomes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The `summary` of campaign.json: counts, pass rates per scenario x profile, distributions per profile."""
    n_fail = sum(1 for o in outcomes if o["status"] != "ok")
    cells: dict = {}
    for o in outcomes:
        cells.setdefault((o["scenario"], o["profile"]), []).append(o)
    pass_rates = []
    for (sc, prof), outs in sorted(cells.items()):
        r = _pass_rate(outs)
        pass_rates.append({"scenario": sc, "profile": prof, "runs": len(outs),
                           "failed_runs": sum(1 for o in outs if o["status"] != "ok"),
                           "pass": r.to_json() if r else None})
    profiles: dict = {}
    for o in outcomes:
        profiles.setdefault(o["profile"], []).append(headline(o.get("metrics")) if o["status"] == "ok" else None)
    dist = {}
    for prof, heads in profiles.items():
        ok = [h for h in heads if h]
        dist[prof] = {k: quantiles(h[k] for h in ok)
                      for k in ("min_distance_m", "time_in_band", "recall", "false_alarms_per_min", "missed_imminent")}
        below = sum(1 for h in ok if h["min_distance_m"] is not None and h["min_distance_m"] < 2.0)
        dist[prof]["closer_than_2m"] = wilson(below, len(ok)).to_json()
        dist[prof]["run_failures"] = wilson(sum(1 for h in heads if h is None), len(heads)).to_json()
        # every true hazard episode of every run pooled: the share that was cued
        dist[prof]["cue_recall_pooled"] = wilson(sum(h["hazards_cued"] or 0 for h in ok),
                                                 sum(h["hazards"] or 0 for h in ok)).to_json()
    sources = {headline(o.get("metrics"))["cue_source"] for o in outcomes if o["status"] == "ok"}
    return {"runs": len(outcomes), "ok": len(outcomes) - n_fail, "failed": n_fail,
            "run_failure_rate": wilson(n_fail, len(outcomes)).to_json(),
            "pass_rates": pass_rates, "per_profile": dist, "cue_source": sorted(sources)}
