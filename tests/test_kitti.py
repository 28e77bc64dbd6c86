"""KITTI reader and the issue-7 acceptance numbers on the three real frames."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from neo_flight.estimation import NORMALIZATIONS
from neo_flight.evaluation.kitti import (
    KittiCalib,
    KittiError,
    densify_nearest,
    evaluate_kitti,
    project_velodyne,
    read_kitti,
    read_kitti_calib,
    read_kitti_labels,
)
from neo_flight.evaluation.report import write_report

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "kitti"
YOLOX = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"

needs_kitti = pytest.mark.skipif(not (KITTI / "label_2").is_dir(), reason=f"KITTI frames not found at {KITTI}")


@pytest.fixture(scope="module")
def label_results():
    if not (KITTI / "label_2").is_dir():
        pytest.skip(f"KITTI frames not found at {KITTI}")
    return [r for r in evaluate_kitti(KITTI, frame_ids=["000000", "000001", "000002"]) if r.box_source == "label"]


def _by(results, frame, typ):
    (r,) = [x for x in results if x.frame_id == frame and x.type == typ]
    return r


@needs_kitti
def test_reader_labels_calib_and_depth():
    frames = read_kitti(KITTI, ["000000", "000001", "000002"])
    assert [f.frame_id for f in frames] == ["000000", "000001", "000002"]
    assert len(read_kitti(KITTI)) >= 3  # every frame of the folder, in id order
    assert sum(len(f.objects) for f in frames) == 6  # DontCare rows dropped
    calib_text = (KITTI / "calib" / "000000.txt").read_text().splitlines()
    p2 = np.array([float(x) for x in next(l for l in calib_text if l.startswith("P2:")).split()[1:]]).reshape(3, 4)
    k = frames[0].intrinsics
    assert (k.fx, k.fy, k.cx, k.cy) == (p2[0, 0], p2[1, 1], p2[0, 2], p2[1, 2])
    assert (k.width, k.height) == (frames[0].width, frames[0].height)
    d = frames[0].depth_map()
    assert d.shape == (frames[0].height, frames[0].width)
    finite = d[np.isfinite(d)]
    assert 0.01 < finite.size / d.size < 0.2  # sparse: a few percent of pixels hold a LiDAR point
    assert finite.min() > 0
    ped = frames[0].objects[0]
    assert ped.type == "Pedestrian" and ped.distance == 8.41 and ped.height == 1.89


def test_projection_matches_the_matrices():
    # A velodyne frame with x forward, y left, z up, mapped to camera x right, y down, z forward.
    tr = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]], float)
    p2 = np.array([[500.0, 0, 320, 0], [0, 500.0, 240, 0], [0, 0, 1, 0]])
    calib = KittiCalib(p2, np.eye(3), tr)
    pts = np.array([[10.0, -1.0, 0.5], [10.0, -1.0, 0.5], [5.0, -0.5, 0.25], [-3.0, 0, 0]])
    d = project_velodyne(pts, calib, 640, 480)
    cam = (tr @ np.c_[pts, np.ones(len(pts))].T)
    u = np.floor(p2[0, 0] * cam[0] / cam[2] + p2[0, 2]).astype(int)
    v = np.floor(p2[1, 1] * cam[1] / cam[2] + p2[1, 2]).astype(int)
    # The two far points and the near one project to the same pixel: the nearest surface wins.
    assert (u[0], v[0]) == (u[2], v[2])
    assert d[v[0], u[0]] == pytest.approx(cam[2, 2])
    assert np.count_nonzero(np.isfinite(d)) == 1  # the point behind the camera is dropped


def test_densify_fills_from_nearest_point():
    a = np.full((5, 5), np.nan, np.float32)
    a[0, 0], a[4, 4] = 1.0, 9.0
    f = densify_nearest(a)
    assert f[1, 0] == 1.0 and f[3, 4] == 9.0 and np.isfinite(f).all()
    with pytest.raises(KittiError):
        densify_nearest(np.full((3, 3), np.nan))


def test_bad_files_raise(tmp_path):
    (tmp_path / "l.txt").write_text("Car 0 0 1.0 10 20 5\n")
    with pytest.raises(KittiError, match="15 columns"):
        read_kitti_labels(tmp_path / "l.txt")
    (tmp_path / "c.txt").write_text("P2: 1 2 3\n")
    with pytest.raises(KittiError, match="P2"):
        read_kitti_calib(tmp_path / "c.txt")
    with pytest.raises(KittiError, match="label_2"):
        read_kitti(tmp_path)


def test_geometric_star_within_15_percent_and_table_height_reported(label_results):
    assert len(label_results) == 6
    for r in label_results:
        assert abs(r.error_pct("geometric_star")) <= 15.0, (r.frame_id, r.type, r.error_pct("geometric_star"))
    ped = _by(label_results, "000000", "Pedestrian")
    # A 1.89 m pedestrian against the 1.65 m table height: Geometric sits short by the height ratio.
    assert ped.estimates["geometric"] == pytest.approx(ped.estimates["geometric_star"] * 1.65 / 1.89, rel=1e-9)


def test_every_normalisation_on_lidar_and_lt_behaviour(label_results):
    for r in label_results:
        assert {f"depth[{n}]" for n in NORMALIZATIONS} <= set(r.estimates)
        # LT takes the nearest points: never farther than the label's box centre.
        assert r.estimates["depth[lt]"] <= r.label_distance
    ped = _by(label_results, "000000", "Pedestrian")
    assert abs(ped.error_pct("depth[lt]")) <= 5.0
    assert abs(ped.error_pct("depth[median]")) > 20.0  # background through the box dominates the median
    cyc = _by(label_results, "000001", "Cyclist")
    assert cyc.occluded == 3
    assert -40.0 <= cyc.error_pct("depth[lt]") <= -20.0  # the documented LT failure case


def test_report_states_the_lt_limitation(label_results, tmp_path):
    rep = write_report(tmp_path, None, label_results, figures=False)
    md = (tmp_path / "report.md").read_text()
    assert "Limitation (LT)" in md and "000001 Cyclist" in md
    assert (tmp_path / "results.json").is_file() and (tmp_path / "results.csv").is_file()
    assert rep.files


@needs_kitti
@pytest.mark.skipif(not YOLOX.is_file(), reason=f"YOLOX-nano model not found at {YOLOX}")
def test_yolox_boxes_find_and_estimate_the_pedestrian():
    from neo_flight.perception.yolo import OnnxYoloDetector

    det = OnnxYoloDetector(YOLOX, layout="yolox")
    res = evaluate_kitti(KITTI, detector=det, frame_ids=["000000"])
    (ped,) = [r for r in res if r.box_source == "detector" and r.type == "Pedestrian"]
    assert ped.iou is not None and ped.iou >= 0.7
    assert ped.class_name == "person"
    assert abs(ped.error_pct("geometric_star")) <= 15.0
    assert abs(ped.error_pct("depth[lt]")) <= 5.0
