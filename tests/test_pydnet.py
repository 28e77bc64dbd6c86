"""PyDNet as a depth model (kind "pydnet"): NHWC input, disparity channel 0, 1/disp scores, stereo metric depth."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from neo_flight.errors import ModelError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PYDNET = SHARED / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"
KITTI = SHARED / "data" / "kitti"

pytestmark = pytest.mark.skipif(not PYDNET.is_file() or not (KITTI / "image_2").is_dir(),
                                reason=f"PyDNet ({PYDNET}) or the KITTI frames ({KITTI}) not found")


@pytest.fixture(scope="module")
def model():
    from neo_flight.perception.depth import OnnxDepthModel

    return OnnxDepthModel(PYDNET, kind="pydnet")


@pytest.fixture(scope="module")
def frame0():
    return cv2.imread(str(KITTI / "image_2" / "000000.png"), cv2.IMREAD_COLOR)


def test_input_size_keeps_aspect_in_multiples_of_64(model, frame0):
    from neo_flight.perception.depth import OnnxDepthModel

    h, w = frame0.shape[:2]
    assert model.input_size_for(w, h) == (640, 192)  # 1224x370 -> 3.3:1
    assert model.input_size_for(1280, 720) == (448, 256)  # the 640x192 pixel count at 16:9
    assert OnnxDepthModel(PYDNET, kind="pydnet", input_width=640).input_size_for(1280, 720) == (640, 384)
    for fw, fh in [(1242, 375), (1280, 720), (640, 480), (960, 240)]:
        iw, ih = model.input_size_for(fw, fh)
        assert iw % 64 == 0 and ih % 64 == 0
        assert abs(iw / ih - fw / fh) / (fw / fh) <= 0.5 * 64 / ih  # within half a 64-px step of the aspect


def test_raw_is_channel_0_and_scores_its_inverse(model, frame0):
    import onnxruntime as ort

    dm = model.infer(frame0)
    # The network run by hand on the documented input: RGB / 255, NHWC, resized to 640x192.
    x = cv2.cvtColor(cv2.resize(frame0, (640, 192)), cv2.COLOR_BGR2RGB).astype(np.float32)[None] / 255.0
    so = ort.SessionOptions()
    so.log_severity_level = 3
    out = ort.InferenceSession(str(PYDNET), so, providers=["CPUExecutionProvider"]).run(None, {"im0": x})[0]
    assert out.shape == (1, 192, 640, 2)
    np.testing.assert_allclose(dm.raw, out[0, :, :, 0], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(dm.scores, 1.0 / np.maximum(dm.raw, 1e-6), rtol=1e-6)
    assert (dm.frame_width, dm.frame_height) == (frame0.shape[1], frame0.shape[0])


def test_scores_rank_like_the_lidar(model, frame0):
    from scipy.stats import spearmanr

    from neo_flight.evaluation.kitti import read_kitti_frame

    fr = read_kitti_frame(KITTI, "000000")
    lidar = fr.depth_map()
    dm = model.infer(frame0)
    up = cv2.resize(dm.scores, (fr.width, fr.height), interpolation=cv2.INTER_NEAREST)
    ok = np.isfinite(lidar)
    rho = spearmanr(up[ok], lidar[ok]).statistic
    assert rho >= 0.8, rho  # the model README: 0.83-0.88 on frames 000000-000002


def test_metric_depth_is_the_stereo_formula(model, frame0):
    from neo_flight.perception.depth import OnnxDepthModel

    fx = 707.05
    dm = model.infer(frame0)
    metric = model.metric_depth(dm, fx)
    np.testing.assert_allclose(metric, 0.54 * fx / (frame0.shape[1] * dm.raw), rtol=1e-5)
    other = OnnxDepthModel(PYDNET, kind="pydnet", stereo_constant=0.27)
    np.testing.assert_allclose(other.metric_depth(dm, fx), metric / 2, rtol=1e-5)
    # the pedestrian of 000000 (label z 8.41 m): its nearest 10 % of the network's metric depth
    x1, y1, x2, y2 = 712.40, 143.00, 810.73, 307.92
    sx, sy = dm.width / dm.frame_width, dm.height / dm.frame_height
    crop = metric[int(y1 * sy):int(y2 * sy) + 1, int(x1 * sx):int(x2 * sx) + 1].ravel()
    lt = float(np.mean(np.sort(crop)[: max(1, crop.size // 10)]))
    assert 4.0 < lt < 17.0  # the right order of magnitude, uncalibrated


def test_bad_sizes_and_kinds_are_refused(model):
    from neo_flight.perception.depth import OnnxDepthModel

    with pytest.raises(ModelError, match="multiples of 64"):
        OnnxDepthModel(PYDNET, kind="pydnet", input_size=(630, 192))
    with pytest.raises(ModelError, match="NCHW"):
        OnnxDepthModel(PYDNET, kind="monodepth2")


def test_models_check_recognises_pydnet(capsys):
    from neo_flight.cli import main

    assert main(["models", "check", str(PYDNET)]) == 0
    out = capsys.readouterr().out
    assert "usable as pydnet" in out and "NHWC" in out
