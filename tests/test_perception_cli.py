"""`neo-flight models check` and `neo-flight tune-vest` end to end."""
from __future__ import annotations

import cv2
import numpy as np
import yaml

from neo_flight.cli import main
from neo_flight.config import load_config
from neo_flight.perception import tiny_graphs as tg
from neo_flight.perception.vest import VestDetector


def test_models_check_reports_layouts(tmp_path, capsys):
    det = tg.save(tg.bright_box_yolov8(), tmp_path / "det.onnx")
    assert main(["models", "check", str(det)]) == 0
    out = capsys.readouterr().out
    assert "detector layout yolov8 (2 classes, input 640x640)" in out and "names" in out
    depth = tg.save(tg.channel_mean_depth("monodepth2", size=(640, 192)), tmp_path / "md.onnx")
    assert main(["models", "check", str(depth), "--kind", "monodepth2"]) == 0
    assert "usable as monodepth2 (input 640x192)" in capsys.readouterr().out
    assert main(["models", "check", str(tmp_path / "missing.onnx")]) == 2
    assert "missing.onnx does not exist" in capsys.readouterr().err


def test_tune_vest_writes_working_thresholds(tmp_path, capsys):
    img = np.full((480, 640, 3), 100, np.uint8)
    img[100:300, 200:360] = (200, 80, 255)  # a pink vest the defaults do not see
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), img)
    out = tmp_path / "tuned.yaml"
    assert main(["tune-vest", str(path), "--out", str(out)]) == 2  # nothing found without --box
    assert main(["tune-vest", str(path), "--box", "200,100,360,300", "--out", str(out)]) == 0
    cfg = load_config(out)
    dets = VestDetector(cfg.vest).detect(img)
    assert dets and dets[0].box.iou(dets[0].box.__class__(200, 100, 360, 300)) > 0.9
    assert yaml.safe_load(out.read_text())["vest"]["hsv_ranges"] == cfg.vest.hsv_ranges
