"""`neo-flight perceive` on the shared KITTI frames: real detector, real PyDNet, JSON lines and an annotated MP4."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from neo_flight.cli import main

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "kitti"
PYDNET = SHARED / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"
FASTEST = SHARED / "models" / "fastestdet" / "FastestDet.onnx"

pytestmark = pytest.mark.skipif(not ((KITTI / "image_2").is_dir() and PYDNET.is_file() and FASTEST.is_file()),
                                reason=f"KITTI frames, PyDNet or FastestDet not found under {SHARED}")

FX = 721.5377  # KITTI P2[0, 0] of frames 000001-000008 (000000: 707.05)


def _config(tmp_path: Path) -> Path:
    # KITTI's camera, and Neo's (m, s) set to PyDNet's own stereo scale: d = 0.54 * fx / W * (1 / disp)
    cfg = tmp_path / "kitti.yaml"
    cfg.write_text(f"camera:\n  width: 1242\n  height: 375\n  fx: {FX}\n  fy: {FX}\n  cx: 609.6\n  cy: 172.9\n"
                   f"models:\n  depth_kind: pydnet\n"
                   f"estimation:\n  neo_m: {0.54 * FX / 1242}\n  neo_s: 0.0\n"
                   # KITTI's 29 deg vertical FoV leaves no follow band for a 1.7 m VIP at 2 m; perceive never flies
                   f"follow:\n  visible_fraction: 0.0\n")
    return cfg


def test_perceive_writes_estimates_and_an_annotated_video(tmp_path, capsys):
    from video_frames import read_video_frames

    out = tmp_path / "out"
    rc = main(["perceive", str(KITTI / "image_2"), "--detector", str(FASTEST), "--depth", str(PYDNET),
               "--config", str(_config(tmp_path)), "--out", str(out), "--max-frames", "3"])
    assert rc == 0, capsys.readouterr().err
    lines = [json.loads(ln) for ln in (out / "perception.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in lines] == [0, 1, 2]
    for r in lines:
        assert r["zones_around"] == "camera"  # no hazard vest in KITTI: zones are measured around the drone
        assert "hazards" in r and r["depth_age_s"] == 0.0
        assert r["timings"]["detector.inference"] > 0 and r["timings"]["depth.inference"] > 0
    from neo_flight.types import Box

    label = Box(712.40, 143.00, 810.73, 307.92)  # 000000's pedestrian
    peds = [e for e in lines[0]["estimates"]["obstacles"] if e["class"] == "person" and Box(*e["box"]).iou(label) > 0.5]
    methods = {e["method"]: e["distance"] for e in peds}
    assert {"neo", "geometric"} <= set(methods)
    # the pedestrian of 000000 is at 8.41 m: Geometric (1.65 m table height) and PyDNet's own scale
    assert 6.0 < methods["geometric"] < 10.0 and 6.0 < methods["neo"] < 12.0
    frames = read_video_frames(out / "perception.mp4")
    assert len(frames) == 3
    # the annotation is drawn: the video frame differs from the raw image around the pedestrian's box
    import cv2
    import numpy as np

    raw = cv2.imread(str(KITTI / "image_2" / "000000.png"))
    vid = cv2.resize(frames[0], (raw.shape[1], raw.shape[0]))
    x1, y1, x2, y2 = (int(v) for v in peds[0]["box"])
    edge = np.abs(vid[y1:y1 + 3, x1:x2].astype(int) - raw[y1:y1 + 3, x1:x2].astype(int)).mean()
    assert edge > 20


def test_perceive_refuses_a_missing_source(tmp_path, capsys):
    rc = main(["perceive", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "camera.source" in capsys.readouterr().err
