"""KITTI evaluation on a real depth network: matching, label checks, leave-one-frame-out Neo, objects.csv, report."""
from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from neo_flight.evaluation.kitti import KittiError, read_kitti_labels
from neo_flight.evaluation.matching import match_objects
from neo_flight.types import Box, Detection

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "kitti"
PYDNET = SHARED / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"
YOLOX = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"
needs_all = pytest.mark.skipif(not ((KITTI / "label_2").is_dir() and PYDNET.is_file() and YOLOX.is_file()),
                               reason=f"KITTI frames ({KITTI}), PyDNet or YOLOX-nano not found under {SHARED}")

LABEL = "Pedestrian 0.00 0 -0.20 {x1} {y1} {x2} {y2} 1.89 0.48 1.20 1.84 1.47 {z} 0.01\n"


def _det(x1, y1, x2, y2, cls="person", score=0.9):
    return Detection(Box(x1, y1, x2, y2), cls, score)


def test_a_poor_match_cannot_take_a_good_detection_from_a_later_object():
    # object A overlaps detection X poorly (IoU ~0.35) and nothing else; B fits X well (IoU ~0.82)
    a, b = Box(0, 0, 100, 200), Box(60, 0, 160, 200)
    x = _det(65, 10, 170, 205)
    ms = match_objects([a, b], ["Pedestrian", "Pedestrian"], [x])
    assert ms[0].detection is None and ms[0].best_iou < 0.5
    assert ms[1].detection is x and ms[1].iou == pytest.approx(b.iou(x.box))
    assert b.iou(x.box) > 0.8


def test_optimal_one_to_one_beats_greedy_and_the_gate_holds():
    # greedy in label order would give o1 the detection o2 needs; the optimum serves both
    o1, o2 = Box(0, 0, 100, 100), Box(10, 0, 110, 100)
    d1, d2 = _det(5, 0, 105, 100), _det(-25, 0, 75, 100)
    ms = match_objects([o1, o2], ["Car", "Car"], [_det(*d1.box.as_tuple(), "car"), _det(*d2.box.as_tuple(), "car")])
    assert {m.parts for m in ms} == {(0,), (1,)}  # one-to-one
    assert all(m.iou >= 0.5 for m in ms)
    low = match_objects([o1], ["Car"], [_det(60, 0, 160, 100, "car")])  # IoU 0.25
    assert low[0].detection is None


def test_classes_are_compatible_or_nothing():
    box = Box(0, 0, 100, 200)
    same = _det(0, 0, 100, 200, "car")
    assert match_objects([box], ["Pedestrian"], [same])[0].detection is None  # car is no pedestrian
    for unlisted in ("Misc", "Tram", "DontCare"):
        assert match_objects([box], [unlisted], [same, _det(0, 0, 100, 200, "person")])[0].detection is None


def test_cyclist_matches_person_plus_bicycle_and_uses_both():
    cyclist = Box(100, 50, 160, 200)  # KITTI boxes rider and bicycle together
    rider, bike = _det(110, 50, 150, 160, "person"), _det(100, 120, 160, 200, "bicycle", 0.8)
    ped = Box(300, 50, 340, 160)
    walker = _det(300, 50, 340, 160, "person")
    ms = match_objects([cyclist, ped], ["Cyclist", "Pedestrian"], [rider, bike, walker])
    assert ms[0].detection.class_name == "cyclist" and set(ms[0].parts) == {0, 1}
    assert ms[0].iou == pytest.approx(1.0)
    assert ms[1].parts == (2,)
    # a pedestrian never takes the composite, and a rider used by the composite is not reused
    ms = match_objects([Box(110, 50, 150, 160), cyclist], ["Pedestrian", "Cyclist"], [rider, bike])
    used = [p for m in ms for p in m.parts]
    assert len(used) == len(set(used))


def test_detector_output_and_minus_one_tags_are_refused(tmp_path):
    f16 = tmp_path / "det16.txt"
    f16.write_text("Pedestrian -1 -1 -0.2 712 143 810 307 1.89 0.48 1.2 1.84 1.47 8.41 0.01 0.93\n")
    with pytest.raises(KittiError, match=r"det16\.txt.*16 columns"):
        read_kitti_labels(f16)
    fm1 = tmp_path / "minus1.txt"
    fm1.write_text("Pedestrian -1 -1 -0.2 712 143 810 307 1.89 0.48 1.2 1.84 1.47 8.41 0.01\n")
    with pytest.raises(KittiError, match=r"minus1\.txt.*-1 tags"):
        read_kitti_labels(fm1)
    ok = tmp_path / "dc.txt"  # DontCare rows carry -1 in real KITTI labels: still fine
    ok.write_text("DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n")
    assert read_kitti_labels(ok) == []


@pytest.fixture(scope="module")
def kitti_eval():
    if not ((KITTI / "label_2").is_dir() and PYDNET.is_file() and YOLOX.is_file()):
        pytest.skip(f"KITTI frames, PyDNet or YOLOX-nano not found under {SHARED}")
    from neo_flight.evaluation.kitti_eval import evaluate_kitti_neo
    from neo_flight.perception.depth import OnnxDepthModel
    from neo_flight.perception.yolo import OnnxYoloDetector

    depth = OnnxDepthModel(PYDNET, kind="pydnet")
    return evaluate_kitti_neo(KITTI, detector=OnnxYoloDetector(YOLOX), depth_model=depth), depth


def test_every_method_on_the_objects_within_30_m(kitti_eval):
    kev, _ = kitti_eval
    labels = [r for r in kev.results if r.box_source == "label"]
    assert labels and all(r.type in ("Pedestrian", "Cyclist", "Car") and r.label_distance <= 30 for r in labels)
    for r in labels:
        assert {"geometric", "geometric_star", "depth_fixed_scale"} <= set(r.estimates)
    ped = next(r for r in labels if r.frame_id == "000000")
    assert abs(ped.error_pct("geometric_star")) <= 5 and abs(ped.error_pct("depth[lt]")) <= 6
    assert any(r.truncated > 0.3 for r in labels)  # 000008's truncated cars are kept, with their truncation
    det = [r for r in kev.results if r.box_source == "detector" and r.iou is not None]
    assert det and all(r.iou >= 0.5 for r in det)


def test_neo_is_calibrated_leave_one_frame_out(kitti_eval, tmp_path):
    kev, depth = kitti_eval
    from neo_flight.evaluation.kitti_eval import evaluate_kitti_neo

    # pedestrians: only one other frame holds one, so Neo says why it cannot calibrate
    peds = [r for r in kev.results if r.type == "Pedestrian" and r.box_source == "label"]
    assert peds and all("neo" not in r.estimates for r in peds)
    assert all(any(n.startswith("neo: not calibratable: 1 clean Pedestrian") for n in r.notes) for r in peds)
    cars = [r for r in kev.results if r.type == "Car" and r.box_source == "label" and "neo" in r.estimates]
    assert len(cars) >= 5
    # moving one frame's own label distance cannot change its own Neo estimate (it only calibrates others)
    root = tmp_path / "kitti"
    root.mkdir()
    for sub in ("image_2", "calib", "velodyne"):
        (root / sub).symlink_to(KITTI / sub, target_is_directory=True)
    shutil.copytree(KITTI / "label_2", root / "label_2")
    lines = (root / "label_2" / "000003.txt").read_text().splitlines()
    cols = lines[0].split()
    cols[13] = f"{float(cols[13]) + 3.0:.2f}"
    (root / "label_2" / "000003.txt").write_text("\n".join([" ".join(cols)] + lines[1:]) + "\n")
    moved = evaluate_kitti_neo(root, depth_model=depth, frame_ids=["000003", "000006", "000007", "000008"])
    base = evaluate_kitti_neo(KITTI, depth_model=depth, frame_ids=["000003", "000006", "000007", "000008"])
    own = lambda res: next(r.estimates["neo"] for r in res.results if r.frame_id == "000003")  # noqa: E731
    other = lambda res: next(r.estimates["neo"] for r in res.results if r.frame_id == "000006")  # noqa: E731
    assert own(moved) == pytest.approx(own(base), rel=1e-12)
    assert other(moved) != pytest.approx(other(base), rel=1e-6)


def test_objects_csv_results_csv_and_report(kitti_eval, tmp_path):
    kev, _ = kitti_eval
    from neo_flight.evaluation.report import write_report

    write_report(tmp_path, None, figures=False, kitti_eval=kev)
    with (tmp_path / "objects.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["frame", "object", "class", "true_distance_m", "truncated", "occluded", "box_source",
                             "method", "estimate_m", "error_m", "iou"]
    methods = {r["method"] for r in rows}
    assert {"geometric", "geometric_star", "lt_lidar", "depth_raw", "neo"} <= methods
    assert {r["box_source"] for r in rows} == {"label", "detector"}
    for r in rows:
        if r["estimate_m"]:
            assert float(r["error_m"]) == pytest.approx(float(r["estimate_m"]) - float(r["true_distance_m"]), abs=2e-3)
    keys = {(r["frame"], r["object"], r["box_source"], r["method"]) for r in rows}
    assert len(keys) == len(rows)  # one row per object x box source x method
    with (tmp_path / "results.csv").open() as fh:
        kitti_methods = {r["method"] for r in csv.DictReader(fh) if r["section"] == "kitti"}
    assert {"depth[lt]", "depth_fixed_scale", "neo"} <= kitti_methods
    md = (tmp_path / "report.md").read_text()
    for needle in ("| class |", "| occlusion |", "| truncation |", "5.3–14.6×", "paper's claim",
                   "neo: not calibratable", "Detector recall"):
        assert needle in md, needle


@needs_all
def test_cyclists_get_a_geometric_estimate():
    from neo_flight.evaluation.kitti_eval import KITTI_CYCLIST_HEIGHT_M, evaluate_kitti_neo

    kev = evaluate_kitti_neo(KITTI, frame_ids=["000007"], max_distance=40.0)
    (cyc,) = [r for r in kev.results if r.type == "Cyclist"]
    fy = 721.5377
    h_px = cyc.box[3] - cyc.box[1]
    assert cyc.estimates["geometric"] == pytest.approx(fy * KITTI_CYCLIST_HEIGHT_M / h_px, rel=1e-3)
    assert abs(cyc.error_pct("geometric")) < 15
