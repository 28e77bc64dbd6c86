"""The paper's qualitative findings on a small seeded paper-protocol dataset from the simulator.

The simulator renders the scenes and its perception adds the paper's failure modes; nothing here is
tuned to the findings: each follows from how the method works (LT takes the nearest pixels, Regression
is fitted on the VIP's own boxes, Geometric needs the whole object in the box, recalibration refits
against the Regression reference).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from neo_flight.cli import main
from neo_flight.evaluation.dataset import read_dataset
from neo_flight.evaluation.metrics import error_stats
from neo_flight.evaluation.runner import EvalOptions, evaluate
from sim_sitl.dataset import generate_paper_dataset

DYN_S = 18.0


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper")
    summary = generate_paper_dataset(root, seed=1, frames_per_setting=10, obstacle_frames_per_setting=3,
                                     dynamic_seconds=DYN_S, adversarial_frames=20)
    ds = read_dataset(root)
    return root, summary, ds, evaluate(ds, EvalOptions())


def _stats(records):
    return error_stats([r.true_distance for r in records], [r.predicted for r in records])


def test_protocol_shape(paper):
    _, summary, ds, _ = paper
    assert summary["by_kind"] == {"static_vip": 3 * 3 * 5 * 10, "static_obstacle": 4 * 2 * 5 * 3,
                                  "dynamic": 2 * int(DYN_S * 30), "adversarial": 3 * 20}
    assert {f.scene for f in ds.frames if f.kind == "static_vip"} == {"AM_Simple", "AM_Complex", "PM_Complex"}
    heights = {o.object_id: o.height for f in ds.frames if f.kind == "static_obstacle" for o in f.objects}
    assert heights == {"bystander1": 1.75, "bystander2": 1.76, "scooter1": 1.14, "scooter2": 1.25,
                       "bicycle1": 0.95, "bicycle2": 1.18, "car1": 1.56, "car2": 1.38}
    dyn = sorted((f for f in ds.frames if f.sequence == "dynamic_run1"), key=lambda f: f.t)
    assert all(f.vip is not None for f in dyn[:30])  # VIP at 30 FPS (barring a missed detection)
    with_obstacles = [f.t for f in dyn if any(not o.is_vip for o in f.objects)]
    assert with_obstacles and all(abs(t - round(t)) < 1e-6 for t in with_obstacles)  # obstacles at 1 FPS
    adv = {tag for f in ds.frames if f.kind == "adversarial" for o in f.objects for tag in o.adversarial}
    assert adv == {"bend", "sit", "truncated"}


def test_same_seed_same_dataset(tmp_path):
    kw = dict(frames_per_setting=1, obstacle_frames_per_setting=1, dynamic_seconds=0.5, adversarial_frames=1)
    generate_paper_dataset(tmp_path / "a", seed=5, **kw)
    generate_paper_dataset(tmp_path / "b", seed=5, **kw)
    assert (tmp_path / "a" / "labels.jsonl").read_text() == (tmp_path / "b" / "labels.jsonl").read_text()
    a, b = read_dataset(tmp_path / "a"), read_dataset(tmp_path / "b")
    np.testing.assert_array_equal(a.load_depth(a.frames[3]), b.load_depth(b.frames[3]))


def test_lt_beats_center_where_the_box_centre_is_background(paper):
    res = paper[3]
    # LT's premise: the box holds the object and what lies behind it. A nearer body inside the box
    # breaks it (the KITTI cyclist, reported as a limitation), so those boxes are left out here.
    bg = [r for r in res.records if "centre_on_background" in r.tags and "nearer_object_in_box" not in r.tags
          and not r.is_vip]
    classes = {r.class_name for r in bg}
    assert classes, "the seeded dataset should hold obstacles whose box centre sees the background"
    for cls in classes:
        lt = _stats([r for r in bg if r.class_name == cls and r.method == "neo[lt]"]).median_abs
        ce = _stats([r for r in bg if r.class_name == cls and r.method == "neo[center]"]).median_abs
        assert lt < ce, (cls, lt, ce)


def test_regression_lowest_vip_error_in_non_adversarial_scenes(paper):
    res = paper[3]
    # The static-VIP protocol of Fig. comparison-over-vip: 3 VIPs x 3 scenes x 2-4 m. (In the dynamic runs,
    # lit like the calibration scene and at 2.5 m, Neo can match Regression; the paper's "also when moving"
    # claim is not pinned here.)
    vip = [r for r in res.records if r.is_vip and r.kind == "static_vip" and not r.adversarial]
    err = {m: _stats([r for r in vip if r.method == m]).median_abs
           for m in ("regression", "geometric", "neo", "neo_rc", "depth_fixed_scale")}
    assert min(err, key=err.get) == "regression", err


def test_geometric_overestimates_truncated_obstacles_neo_does_not(paper):
    res = paper[3]
    trunc = [r for r in res.records if "truncated" in r.adversarial and not r.is_vip]
    geo = _stats([r for r in trunc if r.method == "geometric"])
    neo = _stats([r for r in trunc if r.method == "neo"])
    assert geo.count >= 10 and neo.count == geo.count
    assert geo.median_signed < -0.3  # negative = the obstacle said farther than it is
    assert neo.median_signed > -0.3 and neo.median_abs < geo.median_abs


def test_recalibration_reduces_neo_error_after_the_lighting_change(paper):
    res = paper[3]
    change = DYN_S / 2
    refits = res.recalibrations.get("dynamic_run2", [])
    assert refits and min(refits) >= change  # nothing to fix before the light changed
    assert "dynamic_run1" not in res.recalibrations  # and nothing in the run whose light stays
    after = [r for r in res.records if r.sequence == "dynamic_run2" and r.t >= min(refits)]
    no_rc = _stats([r for r in after if r.method == "neo"]).median_abs
    rc = _stats([r for r in after if r.method == "neo_rc"]).median_abs
    assert rc < no_rc, (rc, no_rc)


def test_cli_writes_the_report(paper, tmp_path, capsys):
    root = paper[0]
    out = tmp_path / "out"
    assert main(["eval", str(root), "--out", str(out), "--methods", "regression", "geometric", "neo",
                 "--no-figures"]) == 0
    printed = capsys.readouterr()
    assert "calibrated on 50 frames" in printed.out and "evaluating [" in printed.err
    doc = json.loads((out / "results.json").read_text())
    assert {r["method"] for r in doc["records"]} == {"regression", "geometric", "neo"}
    assert doc["calibration"]["neo"]["pair"] is not None
    md = (out / "report.md").read_text()
    assert "paper (its data)" in md and "Static VIP" in md


def test_cli_rejects_nothing_to_do(capsys):
    assert main(["eval"]) == 2
    assert "give a DATASET" in capsys.readouterr().err
