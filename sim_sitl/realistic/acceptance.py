"""Issue 14's acceptance grid: scenarios x seeds x error profiles, against the stated targets.

`python -m sim_sitl.realistic.acceptance --seeds 0-9 --errors realistic ideal --workers 2` prints the
per-scenario table (band, true minimum, collisions, strict timely imminent recall, strict precision,
false alarms per minute) and writes every run's row as JSON (`--out`).
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["SCENARIOS", "TARGETS", "run_one", "run_grid", "summarize", "misses", "format_table"]

SCENARIOS = ("default", "obstacles", "adversarial", "turns", "second_vest")
#: The issue's targets; `imminent_timely_recall` 0.95 is the goal, 0.9 what the check accepts.
TARGETS = {"band": 0.95, "true_min_m": 2.0, "collisions": 0, "imminent_timely_recall": 0.9,
           "precision": 0.9, "false_alarms_per_min": 1.0}


def run_one(scenario: str, seed: int, errors: str, duration: float | None = None) -> dict[str, Any]:
    """One lockstep run (no plots) -> its acceptance row."""
    from sim_sitl.runner import RunOptions, SimRunner

    with tempfile.TemporaryDirectory(prefix="nf-accept-") as tmp:
        m = SimRunner(RunOptions(scenario=scenario, seed=seed, errors=errors, duration=duration,
                                 out_dir=Path(tmp), plots=False)).run()
    s = m["cues"]["strict"]
    imm = s["by_level"]["imminent"]
    return {
        "scenario": scenario, "seed": seed, "errors": errors,
        "band": m["follow"]["time_in_band_frac"], "true_min_m": m["follow"]["min_vip_distance_m"],
        "collisions": m["collisions"], "imminent_episodes": imm["episodes"],
        "imminent_in_time": imm["cued_in_time"], "cues": s["cues"], "wrong_cues": s["wrong_cues"],
        "follow_minutes": s["follow_minutes"], "realtime_factor": m.get("realtime_factor"),
    }


def _one(args: tuple) -> dict[str, Any]:
    return run_one(*args)


def run_grid(scenarios: Iterable[str], seeds: Iterable[int], profiles: Iterable[str],
             duration: float | None = None, workers: int = 1) -> list[dict[str, Any]]:
    jobs = [(sc, int(sd), pr, duration) for pr in profiles for sc in scenarios for sd in seeds]
    if workers <= 1:
        return [_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_one, jobs))


def summarize(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (errors, scenario): pooled strict rates (episodes and cues summed over seeds), worst band
    and true minimum, total collisions."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["errors"], r["scenario"]), []).append(r)
    out = []
    for (errors, scenario), rs in groups.items():
        eps = sum(r["imminent_episodes"] for r in rs)
        cues = sum(r["cues"] for r in rs)
        wrong = sum(r["wrong_cues"] for r in rs)
        minutes = sum(r["follow_minutes"] for r in rs)
        bands = [r["band"] for r in rs if r["band"] is not None]
        mins = [r["true_min_m"] for r in rs if r["true_min_m"] is not None]
        out.append({
            "errors": errors, "scenario": scenario, "runs": len(rs),
            "band": min(bands) if bands else None, "band_mean": sum(bands) / len(bands) if bands else None,
            "true_min_m": min(mins) if mins else None, "collisions": sum(r["collisions"] for r in rs),
            "imminent_timely_recall": sum(r["imminent_in_time"] for r in rs) / eps if eps else None,
            "imminent_episodes": eps,
            "precision": (cues - wrong) / cues if cues else None, "cues": cues,
            "false_alarms_per_min": wrong / minutes if minutes > 0 else None,
        })
    return sorted(out, key=lambda r: (r["errors"], r["scenario"]))


def misses(row: Mapping[str, Any]) -> list[str]:
    """Which targets a summary (or run) row misses, with by how much."""
    out = []
    for key, target in TARGETS.items():
        v = row.get(key)
        if v is None:
            continue
        bad = v > target if key in ("collisions", "false_alarms_per_min") else v < target
        if bad:
            out.append(f"{key} {v:.3g} (target {'<=' if key in ('collisions', 'false_alarms_per_min') else '>='} "
                       f"{target})")
    return out


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def format_table(summary: Sequence[Mapping[str, Any]]) -> str:
    lines = ["| profile | scenario | runs | band (min / mean) | true min m | coll | imminent timely | precision "
             "| FA/min |", "|---|---|---|---|---|---|---|---|---|"]
    for r in summary:
        lines.append(f"| {r['errors']} | {r['scenario']} | {r['runs']} | {_fmt(r['band'], 3)} / "
                     f"{_fmt(r['band_mean'], 3)} | {_fmt(r['true_min_m'])} | {r['collisions']} | "
                     f"{_fmt(r['imminent_timely_recall'])} ({r['imminent_episodes']} ep) | "
                     f"{_fmt(r['precision'])} ({r['cues']} cues) | {_fmt(r['false_alarms_per_min'])} |")
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--errors", nargs="+", default=["realistic", "ideal"])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    rows = run_grid(a.scenarios, _seeds(a.seeds), a.errors, a.duration, a.workers)
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))
    summary = summarize(rows)
    print(format_table(summary))
    for r in summary:
        for m in misses(r):
            print(f"MISS {r['errors']} {r['scenario']}: {m}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
