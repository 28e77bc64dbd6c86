"""`campaign.json` and `report.md` (+ PNG figures when matplotlib is installed) of a campaign folder."""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from sim_sitl.campaign.stats import headline, summarize, wilson

__all__ = ["write_campaign_json", "write_report", "load_campaign"]

log = logging.getLogger(__name__)
WORST_N = 10


def write_campaign_json(out: Path, spec_json: Mapping[str, Any], outcomes: Sequence[Mapping[str, Any]]) -> dict:
    """DIR/campaign.json: {spec, runs: [{scenario, seed, profile, status, error, dir, metrics, ...}], summary}."""
    keep = ("scenario", "seed", "profile", "status", "error", "dir", "metrics", "expect", "scenario_file",
            "file_hash", "worker")
    body = {"spec": dict(spec_json), "runs": [{k: o.get(k) for k in keep} for o in outcomes],
            "summary": summarize(outcomes)}
    tmp = out / "campaign.json.tmp"
    tmp.write_text(json.dumps(body, indent=1, default=str), encoding="utf-8")
    os.replace(tmp, out / "campaign.json")
    return body


def load_campaign(path: str | Path) -> dict:
    """campaign.json of a campaign folder (or the file itself)."""
    p = Path(path)
    p = p / "campaign.json" if p.is_dir() else p
    return json.loads(p.read_text(encoding="utf-8"))


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "n/a"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def _pass_table(summary: Mapping[str, Any]) -> list[str]:
    lines = ["| scenario | profile | runs | crashed / timed out | pass rate against `expect` (95 % Wilson CI) |",
             "|---|---|---|---|---|"]
    for c in summary["pass_rates"]:
        p = c["pass"]
        txt = "n/a (no expect checker)" if p is None else wilson(p["k"], p["n"]).text()
        lines.append(f"| {c['scenario']} | {c['profile']} | {c['runs']} | {c['failed_runs']} | {txt} |")
    return lines


def _dist_table(summary: Mapping[str, Any]) -> list[str]:
    lines = ["| profile | metric | n | min | p5 | median | p95 | max |", "|---|---|---|---|---|---|---|---|"]
    names = {"min_distance_m": "true min VIP distance, m", "time_in_band": "time in [2, 4] m",
             "recall": "cue recall", "false_alarms_per_min": "false alarms / min",
             "missed_imminent": "missed imminent hazards"}
    for prof, d in summary["per_profile"].items():
        for key, label in names.items():
            q = d.get(key)
            if q is None:
                lines.append(f"| {prof} | {label} | 0 | | | | | |")
                continue
            lines.append(f"| {prof} | {label} | {q['n']} | {_fmt(q['p0'])} | {_fmt(q['p5'])} | {_fmt(q['p50'])} | "
                         f"{_fmt(q['p95'])} | {_fmt(q['p100'])} |")
    lines += ["", "| profile | runs closer than 2 m (95 % Wilson CI) | hazard episodes cued, all runs pooled (95 % CI) "
              "| runs that crashed or timed out (95 % CI) |", "|---|---|---|---|"]
    for prof, d in summary["per_profile"].items():
        a, c, b = d["closer_than_2m"], d["cue_recall_pooled"], d["run_failures"]
        lines.append(f"| {prof} | {wilson(a['k'], a['n']).text()} | {wilson(c['k'], c['n']).text()} | "
                     f"{wilson(b['k'], b['n']).text()} |")
    return lines


def _worst(runs: Sequence[Mapping[str, Any]], out: Path, key: str, reverse: bool) -> list[str]:
    """The WORST_N worst runs by `key` (largest first when reverse), ties broken by the closest approach."""
    rows = [(headline(r.get("metrics")), r) for r in runs if r["status"] == "ok"]
    rows = [(h, r) for h, r in rows if h[key] is not None]
    sign = -1.0 if reverse else 1.0
    rows.sort(key=lambda hr: (sign * hr[0][key], hr[0]["min_distance_m"] if hr[0]["min_distance_m"] is not None
                              else float("inf"), hr[1]["dir"]))
    lines = ["| run | min distance, m | missed imminent | time in band | outcome | replay |", "|---|---|---|---|---|---|"]
    for h, r in rows[:WORST_N]:
        outcome = ((r.get("metrics") or {}).get("failsafe") or {}).get("outcome")
        lines.append(f"| [{Path(r['dir']).name}]({r['dir']}/report.md) | {_fmt(h['min_distance_m'])} | "
                     f"{_fmt(h['missed_imminent'])} | {_fmt(h['time_in_band'])} | {outcome} | "
                     f"`neo-flight replay {out / r['dir'] / 'flight.jsonl'}` |")
    return lines


def write_report(out: Path, body: Mapping[str, Any]) -> Path:
    """DIR/report.md from campaign.json's body; figures beside it when matplotlib is installed."""
    s, runs = body["summary"], body["runs"]
    figs = _figures(out, body)
    src = ", ".join(s.get("cue_source") or []) or "n/a"
    lines = [f"# Campaign report: {body['spec'].get('source') or out.name}", "",
             f"- {s['runs']} runs: {s['ok']} flew to the end, {s['failed']} crashed or timed out "
             f"({wilson(s['failed'], s['runs']).text()})",
             f"- scenarios {', '.join(body['spec']['scenarios'])}; seeds {body['spec']['seeds']}; profiles "
             f"{', '.join(p['name'] for p in body['spec']['profiles'])}; duration "
             f"{body['spec'].get('duration_s') or 'each scenario’s own'} s",
             f"- cue numbers (recall, false alarms, missed imminent hazards) from: **{src}**"
             + ("" if "cues.strict" in src else " — `cues.strict` (per object and level) is not in these metrics; "
                "the plain block counts hazards of every level, so 'missed imminent' is the missed hazards of any level"),
             "", "## Pass rate per scenario × profile", "",
             "Each run is checked against its own scenario's `expect` block (`sim_sitl.expect.check_expect`); "
             "a run that crashed or timed out counts as not passed.", ""]
    lines += _pass_table(s) + [""] + [f"![pass rates]({f})" for f in figs if "pass" in f]
    lines += ["", "## Distributions per profile", ""] + _dist_table(s) + [""]
    lines += [f"![distributions]({f})" for f in figs if "dist" in f]
    lines += ["", f"## Worst {WORST_N} runs by true minimum distance to the VIP", ""] + _worst(runs, out, "min_distance_m", False)
    lines += ["", f"## Worst {WORST_N} runs by missed imminent hazards", ""] + _worst(runs, out, "missed_imminent", True)
    bad = [r for r in runs if r["status"] != "ok"]
    lines += ["", "## Runs that crashed or timed out", ""]
    lines += [f"- [{Path(r['dir']).name}]({r['dir']}) **{r['status']}**: {r['error']}" for r in bad] or ["none"]
    if not figs:
        lines += ["", "No figures: matplotlib is not installed (`pip install 'neo-flight[report]'`)."]
    p = out / "report.md"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def _figures(out: Path, body: Mapping[str, Any]) -> list[str]:
    try:
        from sim_sitl.campaign.figures import distribution_figure, pass_rate_figure
    except ImportError:  # matplotlib is optional
        return []
    names = []
    for fn, name in ((pass_rate_figure, "pass_rates.png"), (distribution_figure, "distributions.png")):
        try:
            if fn(body, out / name):
                names.append(name)
        except Exception:  # noqa: BLE001 - a figure never costs the report
            log.warning("could not draw %s", name, exc_info=True)
    return names
