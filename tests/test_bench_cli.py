"""`neo-flight bench`: stage collection, filtering, JSON output (timings are reported, not asserted)."""
from __future__ import annotations

import json

import pytest

from neo_flight.benchmarks.estimation import lt_full_sort, make_scene
from neo_flight.cli import main
from neo_flight.app.commands import bench
from neo_flight.estimation import normalize_score


def test_estimation_stages_print_and_write_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--stage", "estimation", "--n", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("estimation.scene", "estimation.lt_partition", "estimation.lt_fullsort"):
        assert name in text
    data = json.loads(out.read_text())
    names = {s["name"] for s in data["stages"]}
    assert {"estimation.scene", "estimation.scene_stride2", "estimation.lt_partition",
            "estimation.lt_fullsort"} <= names
    part = next(s for s in data["stages"] if s["name"] == "estimation.lt_partition")
    assert part["notes"]["speedup_vs_fullsort"] > 0 and part["notes"]["max_abs_diff"] == 0
    assert all(s["n"] == 3 and s["median"] > 0 for s in data["stages"])


def test_single_stage_filter(capsys):
    assert main(["bench", "--stage", "estimation.lt_fullsort", "--n", "2"]) == 0
    lines = [l for l in capsys.readouterr().out.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("estimation.lt_fullsort")


def test_missing_modules_are_reported_not_fatal(monkeypatch, capsys):
    monkeypatch.setattr(bench, "BENCH_MODULES", ("estimation", "no_such_bench_module"))
    assert main(["bench", "--n", "2"]) == 0
    out = capsys.readouterr().out
    assert "no_such_bench_module" in out and "stage not available" in out
    assert main(["bench", "--stage", "nonexistent.stage", "--n", "2"]) == 1
    assert "nonexistent.stage" in capsys.readouterr().out


def test_full_sort_reference_agrees_with_partition_lt():
    depth, dets = make_scene(seed=4)
    for det in dets:
        b = depth.to_map(det.box)
        assert normalize_score(depth.scores, b, "lt") == pytest.approx(lt_full_sort(depth.scores, b), rel=1e-6)
