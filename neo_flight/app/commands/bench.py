"""`neo-flight bench`: per-stage timings (median, p99) of the flight stack's hot paths.

Stages come from `neo_flight.benchmarks.<module>.stages(args) -> list[StageResult]`
for each module in BENCH_MODULES, imported lazily; a missing module is reported as
"stage not available". `--stage NAME` (repeatable) keeps stages whose name is NAME or
starts with "NAME." (a module name selects all of its stages).
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from dataclasses import asdict

BENCH_MODULES = ("estimation", "perception", "controllers", "safety")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="per-stage timings (median, p99) of the hot paths")
    p.add_argument("--n", type=int, default=300, help="timed runs per stage (default 300)")
    p.add_argument("--stage", action="append", default=[], metavar="NAME",
                   help="run only this stage or module (repeatable), e.g. estimation or estimation.scene")
    p.add_argument("--detector", metavar="FILE", help="ONNX detector for the perception stages")
    p.add_argument("--depth", metavar="FILE", help="ONNX depth model for the perception stages")
    p.add_argument("--depth-kind", default=None, help="depth model kind: monodepth2 (default), midas, pydnet")
    p.add_argument("--depth-input-width", type=int, default=None, metavar="PX",
                   help="pydnet kind: input width, multiple of 64 (default 640; height from the frame's aspect)")
    p.add_argument("--detector-tile-px", type=int, default=0, metavar="PX",
                   help="tiled detection: tile side in frame px (0 = whole frame only)")
    p.add_argument("--detector-tile-interval", type=float, default=0.0, metavar="S",
                   help="run the tiles at most every S seconds of frame time (default: every frame)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help="length of the real-time pipeline run (perception.realtime; default 10 s)")
    p.add_argument("--repeat", type=int, default=3, help="repetitions of the real-time run (default 3)")
    p.add_argument("--image", metavar="FILE", help="a real image (resized to 1280x720, a vest painted on) instead "
                                                 "of the synthetic frame, so the detector has obstacles to find")
    p.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    p.set_defaults(func=run)


def _selected(name: str, wanted: list[str]) -> bool:
    return not wanted or any(name == w or name.startswith(w + ".") for w in wanted)


def _modules_for(wanted: list[str]) -> tuple[str, ...]:
    """Only the modules a --stage names (by its first dotted part); all when none match."""
    heads = {w.split(".", 1)[0] for w in wanted}
    chosen = tuple(m for m in BENCH_MODULES if m in heads)
    return chosen if wanted and len(heads - set(BENCH_MODULES)) == 0 else BENCH_MODULES


def collect(args: argparse.Namespace) -> tuple[list, list[str], list[str]]:
    """(results, unavailable module notes, failures) for the requested stages."""
    wanted = list(args.stage or [])
    results, unavailable, failures = [], [], []
    for mod_name in _modules_for(wanted):
        full = f"neo_flight.benchmarks.{mod_name}"
        try:
            mod = importlib.import_module(full)
        except ModuleNotFoundError as exc:
            if exc.name != full:
                failures.append(f"{mod_name}: cannot import ({exc})")
            else:
                unavailable.append(mod_name)
            continue
        try:
            stage_results = mod.stages(args)
        except Exception as exc:  # one broken stage module must not hide the others' numbers
            failures.append(f"{mod_name}: {type(exc).__name__}: {exc}")
            continue
        results.extend(r for r in stage_results if _selected(r.name, wanted) or mod_name in wanted)
    return results, unavailable, failures


def run(args: argparse.Namespace) -> int:
    if args.n < 1:
        print("neo-flight bench: --n must be >= 1", file=sys.stderr)
        return 2
    results, unavailable, failures = collect(args)
    for r in results:
        print(r.line())
    for m in unavailable:
        print(f"{m:<40s} stage not available (neo_flight.benchmarks.{m} is not installed)")
    for f in failures:
        print(f"stage failed: {f}", file=sys.stderr)
    missing = [w for w in args.stage if not any(r.name == w or r.name.startswith(w + ".") for r in results)
               and w.split(".", 1)[0] not in unavailable]
    for w in missing:
        print(f"{w:<40s} stage not available")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"stages": [asdict(r) for r in results], "unavailable": unavailable + missing,
                       "failures": failures}, fh, indent=2)
    if failures:
        return 1
    return 0 if results or not args.stage else 1
