"""OnnxYoloDetector and OnnxDepthModel on onnx.helper graphs and the real small networks, through onnxruntime."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from neo_flight.errors import InvalidInputError, ModelError
from neo_flight.perception import tiny_graphs as tg
from neo_flight.perception.depth import OnnxDepthModel
from neo_flight.perception.yolo import OnnxYoloDetector
from neo_flight.types import Box, Frame

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def _rect_frame(w: int, h: int, box: tuple[int, int, int, int]) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = 255
    return img


@pytest.fixture(scope="module")
def bright_static(tmp_path_factory) -> Path:
    return tg.save(tg.bright_box_yolov8(size=(640, 640)), tmp_path_factory.mktemp("m") / "bb.onnx")


@pytest.fixture(scope="module")
def bright_dynamic(tmp_path_factory) -> Path:
    return tg.save(tg.bright_box_yolov8(size=None, dynamic_batch=True), tmp_path_factory.mktemp("m") / "bbd.onnx")


# Wide frames pad top/bottom, tall frames pad left/right; odd sizes exercise the rounding.
@pytest.mark.parametrize("w,h,box", [
    (1280, 720, (300, 120, 520, 600)),
    (1000, 480, (200, 100, 450, 300)),
    (480, 1001, (37, 503, 411, 880)),
    (333, 777, (0, 0, 120, 200)),
    (640, 640, (10, 20, 630, 40)),
])
def test_yolov8_letterbox_maps_boxes_back(bright_static, w, h, box):
    det = OnnxYoloDetector(bright_static)
    assert det.layout == "yolov8" and det.names == ["person", "bicycle"]
    dets = det.detect(_rect_frame(w, h, box))
    assert len(dets) == 1
    d = dets[0]
    assert d.class_name == "bicycle" and d.score == pytest.approx(0.9, abs=1e-6)
    # One input pixel of the network is 1/r frame pixels: bilinear resizing blurs edges by that much.
    tol = max(w, h) / 640.0 + 1.0
    np.testing.assert_allclose(d.box.as_tuple(), box, atol=tol)


def test_dynamic_input_uses_input_size_and_frame_object(bright_dynamic):
    det = OnnxYoloDetector(bright_dynamic, input_size=320)
    assert (det.input_w, det.input_h) == (320, 320)
    img = _rect_frame(1280, 720, (640, 360, 900, 700))
    dets = det.detect(Frame(img, t=0.0, index=0))
    assert len(dets) == 1
    np.testing.assert_allclose(dets[0].box.as_tuple(), (640, 360, 900, 700), atol=1280 / 320 + 1)


def test_class_aware_nms_and_class_filter(tmp_path):
    # Two overlapping boxes of class 0, one of class 1 on the same spot: NMS keeps one per class.
    boxes = [(100, 100, 50, 80), (102, 101, 50, 80), (100, 100, 50, 80), (400, 300, 20, 20)]
    scores = [(0.9, 0.0), (0.8, 0.0), (0.0, 0.7), (0.1, 0.05)]
    pred = np.zeros((1, 6, len(boxes)), np.float32)
    for i, (b, s) in enumerate(zip(boxes, scores)):
        pred[0, :4, i] = b
        pred[0, 4:, i] = s
    path = tg.save(tg.constant_yolov8(pred, names=["person", "car"]), tmp_path / "c.onnx")
    det = OnnxYoloDetector(path, conf=0.25, iou=0.45)
    dets = det.detect(np.zeros((640, 640, 3), np.uint8))
    assert [(d.class_name, round(d.score, 2)) for d in dets] == [("person", 0.9), ("car", 0.7)]
    np.testing.assert_allclose(dets[0].box.as_tuple(), (75, 60, 125, 140), atol=1e-4)
    only_cars = OnnxYoloDetector(path, classes=["car"]).detect(np.zeros((640, 640, 3), np.uint8))
    assert [d.class_name for d in only_cars] == ["car"]
    given = OnnxYoloDetector(path, names=["a", "b"]).detect(np.zeros((640, 640, 3), np.uint8))
    assert {d.class_name for d in given} == {"a", "b"}


def test_model_errors_name_the_file(tmp_path, bright_static):
    with pytest.raises(ModelError, match="nope.onnx"):
        OnnxYoloDetector(tmp_path / "nope.onnx")
    with pytest.raises(ModelError, match="layout 'yolox'"):
        OnnxYoloDetector(bright_static, layout="yolox")
    depth = tg.save(tg.channel_mean_depth("monodepth2", size=(64, 32)), tmp_path / "d.onnx")
    with pytest.raises(ModelError, match="d.onnx"):
        OnnxYoloDetector(depth)  # a depth map is no detector output
    pred = np.zeros((1, 6, 4), np.float32)
    with pytest.raises(ModelError, match="names"):
        OnnxYoloDetector(tg.save(tg.constant_yolov8(pred, names=["a", "b", "c"]), tmp_path / "n.onnx"))
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="garbage.onnx"):
        OnnxYoloDetector(garbage)
    det = OnnxYoloDetector(bright_static)
    with pytest.raises(InvalidInputError):
        det.detect(np.zeros((10, 10), np.uint8))


@pytest.mark.parametrize("static", [True, False])
def test_monodepth2_map_and_scores(tmp_path, static):
    size = (64, 32)
    path = tg.save(tg.channel_mean_depth("monodepth2", size=size if static else None), tmp_path / "md.onnx")
    model = OnnxDepthModel(path, kind="monodepth2", input_size=None if static else size, min_depth=0.1, max_depth=100.0)
    # Left half one colour, right half another, boundaries on whole map pixels (1280/64 = 20 px).
    img = np.zeros((720, 1280, 3), np.uint8)
    img[:, :640] = (10, 200, 90)
    img[:, 640:] = (250, 30, 160)
    dm = model.infer(Frame(img, t=1.0, index=3))
    assert (dm.width, dm.height, dm.frame_width, dm.frame_height) == (64, 32, 1280, 720)
    for (b, g, r), cols in (((10, 200, 90), slice(0, 31)), ((250, 30, 160), slice(33, 64))):
        disp = 1.0 / (1.0 + np.exp(-np.mean([r, g, b]) / 255.0))
        np.testing.assert_allclose(dm.raw[:, cols], disp, rtol=1e-5)
        depth = 1.0 / (1.0 / 100.0 + (1.0 / 0.1 - 1.0 / 100.0) * disp)
        np.testing.assert_allclose(dm.scores[:, cols], depth, rtol=1e-4)
    # A frame box over the right half lands on the right half of the map.
    mb = dm.to_map(Box(700, 100, 1200, 600))
    assert mb.x1 >= 32 and mb.x2 <= 64


def test_midas_reciprocal_scores(tmp_path):
    path = tg.save(tg.channel_mean_depth("midas", size=None, offset=3.0), tmp_path / "mi.onnx")
    model = OnnxDepthModel(path, kind="midas", input_size=(48, 40))
    img = np.full((500, 600, 3), (40, 120, 220), np.uint8)  # BGR
    dm = model.infer(img)
    assert dm.raw.shape == (40, 48) and (dm.frame_width, dm.frame_height) == (600, 500)
    rgb = np.array([220, 120, 40]) / 255.0
    norm = (rgb - np.array([0.485, 0.456, 0.406])) / np.array([0.229, 0.224, 0.225])
    np.testing.assert_allclose(dm.raw, norm.mean() + 3.0, rtol=1e-5)
    np.testing.assert_allclose(dm.scores, 1.0 / (norm.mean() + 3.0), rtol=1e-5)


def test_depth_model_errors(tmp_path, bright_static):
    with pytest.raises(ModelError, match="missing.onnx"):
        OnnxDepthModel(tmp_path / "missing.onnx")
    with pytest.raises(ModelError, match="depth output"):
        OnnxDepthModel(bright_static)
    path = tg.save(tg.channel_mean_depth("monodepth2", size=(64, 32)), tmp_path / "md.onnx")
    with pytest.raises(ModelError, match="static input"):
        OnnxDepthModel(path, input_size=(1024, 320))


# ----------------------------------------------------------------- real networks

def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared models/data folder is not on this machine)")
    return path


def test_yolox_nano_finds_kitti_pedestrian():
    model = _need(SHARED / "models/yolox_nano/yolox_nano.onnx")
    image = cv2.imread(str(_need(SHARED / "data/kitti/image_2/000000.png")))
    label = (SHARED / "data/kitti/label_2/000000.txt").read_text().split()
    assert label[0] == "Pedestrian"
    truth = Box(*map(float, label[4:8]))
    det = OnnxYoloDetector(model)
    assert det.layout == "yolox" and (det.input_w, det.input_h) == (416, 416)
    persons = [d for d in det.detect(image) if d.class_name == "person"]
    assert persons, "YOLOX-nano found no person"
    assert max(d.box.iou(truth) for d in persons) >= 0.7


def test_fastestdet_finds_four_persons():
    model = _need(SHARED / "models/fastestdet/FastestDet.onnx")
    image = cv2.imread(str(_need(SHARED / "data/images/street_persons.jpg")))
    det = OnnxYoloDetector(model, conf=0.65, classes=["person"])
    assert det.layout == "fastestdet"
    persons = det.detect(image)
    assert len(persons) == 4
    # Four distinct people: no two boxes are the same detection.
    for i, a in enumerate(persons):
        for b in persons[i + 1:]:
            assert a.box.iou(b.box) < 0.5
