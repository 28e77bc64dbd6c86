"""`neo-flight campaign --compare DIR_A DIR_B`: two campaigns side by side (A = before, B = after).

Flagged as regressions:
- a scenario × profile whose pass rate fell with non-overlapping 95 % Wilson intervals (a drop inside
  overlapping intervals is listed as `worse (not significant)`);
- a run (same scenario, profile and seed in both) that passed its `expect` in A and does not in B, came
  closer to the VIP than the 2 m rule in B but not in A, collided in B but not in A, or crashed in B only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from sim_sitl.campaign.stats import headline, wilson

__all__ = ["Comparison", "compare_campaigns", "format_comparison"]

D_MIN_RULE_M = 2.0


@dataclass
class Comparison:
    rows: list[dict] = field(default_factory=list)  # per scenario x profile
    medians: list[dict] = field(default_factory=list)  # per profile x metric
    regressions: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _cells(body: Mapping[str, Any]) -> dict:
    return {(c["scenario"], c["profile"]): c for c in body["summary"]["pass_rates"]}


def _runs(body: Mapping[str, Any]) -> dict:
    return {(r["scenario"], r["profile"], r["seed"]): r for r in body["runs"]}


def _passed(r: Mapping[str, Any]) -> bool | None:
    e = r.get("expect")
    return None if e is None else bool(e.get("passed"))


def _run_regressions(a: Mapping[str, Any], b: Mapping[str, Any], name: str) -> list[str]:
    if a["status"] == "ok" and b["status"] != "ok":
        return [f"{name}: crashed in B ({b['error']})"]
    if b["status"] != "ok" or a["status"] != "ok":
        return []
    out = []
    if _passed(a) is True and _passed(b) is False:
        out.append(f"{name}: passed its expect in A, fails in B ({'; '.join(b['expect']['failures'])})")
    ha, hb = headline(a.get("metrics")), headline(b.get("metrics"))
    da, db = ha["min_distance_m"], hb["min_distance_m"]
    if db is not None and db < D_MIN_RULE_M and (da is None or da >= D_MIN_RULE_M):
        out.append(f"{name}: closest approach {db:.2f} m in B (< {D_MIN_RULE_M:g} m), {da if da is None else round(da, 2)} m in A")
    if (hb["collisions"] or 0) > (ha["collisions"] or 0):
        out.append(f"{name}: {hb['collisions']} collision(s) in B, {ha['collisions']} in A")
    return out


def compare_campaigns(a: Mapping[str, Any], b: Mapping[str, Any]) -> Comparison:
    """Compare two campaign.json bodies."""
    cmp = Comparison()
    ca, cb = _cells(a), _cells(b)
    for key in sorted(set(ca) | set(cb)):
        pa, pb = (ca.get(key) or {}).get("pass"), (cb.get(key) or {}).get("pass")
        ra = wilson(pa["k"], pa["n"]) if pa else None
        rb = wilson(pb["k"], pb["n"]) if pb else None
        flag = ""
        if ra and rb and ra.n and rb.n:
            if rb.hi < ra.lo:
                flag = "REGRESSION"
                cmp.regressions.append(f"{key[0]} × {key[1]}: pass rate {ra.text()} -> {rb.text()}")
            elif rb.p < ra.p:
                flag = "worse (not significant)"
            elif rb.lo > ra.hi:
                flag = "better"
        cmp.rows.append({"scenario": key[0], "profile": key[1], "a": ra, "b": rb, "flag": flag})
    for prof in sorted(set(a["summary"]["per_profile"]) & set(b["summary"]["per_profile"])):
        da, db = a["summary"]["per_profile"][prof], b["summary"]["per_profile"][prof]
        for metric in ("min_distance_m", "time_in_band", "recall", "false_alarms_per_min", "missed_imminent"):
            qa, qb = da.get(metric), db.get(metric)
            cmp.medians.append({"profile": prof, "metric": metric, "a": qa["p50"] if qa else None,
                                "b": qb["p50"] if qb else None})
    ra_, rb_ = _runs(a), _runs(b)
    common = sorted(set(ra_) & set(rb_), key=str)
    for key in common:
        cmp.regressions += _run_regressions(ra_[key], rb_[key], f"{key[0]}-{key[1]}-{key[2]}")
    only = len(set(ra_) ^ set(rb_))
    if only:
        cmp.notes.append(f"{only} run(s) are in only one of the campaigns (compared: {len(common)})")
    return cmp


def _f(v: Any) -> str:
    return "n/a" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))


def format_comparison(cmp: Comparison, name_a: str, name_b: str) -> str:
    lines = [f"A = {name_a}", f"B = {name_b}", "", "pass rate per scenario × profile (95 % Wilson CI):"]
    for r in cmp.rows:
        a = r["a"].text() if r["a"] else "n/a"
        b = r["b"].text() if r["b"] else "n/a"
        lines.append(f"  {r['scenario']:12s} {r['profile']:10s} A {a:34s} B {b:34s} {r['flag']}")
    lines += ["", "medians per profile:"]
    for m in cmp.medians:
        lines.append(f"  {m['profile']:10s} {m['metric']:22s} A {_f(m['a']):>8s}  B {_f(m['b']):>8s}")
    lines += ["", f"regressions: {len(cmp.regressions)}"] + [f"  REGRESSION {x}" for x in cmp.regressions]
    lines += [f"note: {n}" for n in cmp.notes]
    return "\n".join(lines)
