"""The depth network at its own rate: map reuse, its age on every estimate, the filter's weighting of stale Neo."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from controllers.kalman import VipFilter
from neo_flight.calibration_file import Calibration, RegressionCalibration
from neo_flight.config import EstimationConfig, FilterConfig, FlightConfig
from neo_flight.perception import tiny_graphs as tg
from neo_flight.perception.depth import OnnxDepthModel
from neo_flight.perception.vest import VestDetector
from neo_flight.perception.yolo import OnnxYoloDetector
from neo_flight.pipeline import Perception
from neo_flight.types import CameraIntrinsics, Frame, VipMeasurement

W, H, F = 1280, 720, 1000.0
INTR = CameraIntrinsics(W, H, F, F, W / 2, H / 2)
PYDNET = Path(__file__).resolve().parents[1].parent / "shared" / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"


def _image() -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[200:400, 900:1100] = 255  # a "car" for the bright-box graph
    img[300:510, 500:668] = (40, 255, 220)  # the VIP's vest
    return img


def _perception(tmp_path, **models) -> Perception:
    det = OnnxYoloDetector(tg.save(tg.bright_box_yolov8(names=["person", "car"], cls=1), tmp_path / "d.onnx"))
    depth = OnnxDepthModel(tg.save(tg.channel_mean_depth("monodepth2", size=(256, 80)), tmp_path / "m.onnx"))
    cfg = FlightConfig(estimation=EstimationConfig(neo_m=1.0, neo_s=0.0))
    cfg = dataclasses.replace(cfg, models=dataclasses.replace(cfg.models, **models))
    return Perception(cfg, detector=det, vip_detector=VestDetector(cfg.vest), depth_model=depth, intrinsics=INTR,
                      calibration=Calibration(regression=RegressionCalibration(0.0, -0.02, 0.0, 7.2)))


def test_depth_every_interval_and_its_age_on_every_neo_estimate(tmp_path):
    p = _perception(tmp_path, depth_interval_s=0.2)
    img = _image()
    ages, runs = [], []
    for i in range(10):
        t = i / 30.0
        before = p.depth_schedule.runs
        s = p.process(Frame(img, t, i))
        runs.append(p.depth_schedule.runs - before)
        ages.append(s.depth_age_s)
        neo = [e for e in s.vip_estimates + s.obstacles if e.method == "neo"]
        assert neo and all(e.depth_age_s == pytest.approx(s.depth_age_s) for e in neo)
        assert all(e.depth_age_s is None for e in s.vip_estimates + s.obstacles if e.method != "neo")
        (m,) = [m for m in s.vip_measurements if m.source == "neo"]
        assert m.depth_age_s == pytest.approx(s.depth_age_s)
        assert ("depth.inference" in s.timings) == bool(runs[-1])
    # runs at t = 0 and t = 0.2 (frame 6), reused in between
    assert runs == [1, 0, 0, 0, 0, 0, 1, 0, 0, 0]
    np.testing.assert_allclose(ages, [0, 1 / 30, 2 / 30, 3 / 30, 4 / 30, 5 / 30, 0, 1 / 30, 2 / 30, 3 / 30], atol=1e-9)


def test_every_frame_by_default(tmp_path):
    p = _perception(tmp_path)
    img = _image()
    for i in range(3):
        s = p.process(Frame(img, i / 30.0, i))
        assert s.depth_age_s == 0.0
    assert p.depth_schedule.runs == 3


@pytest.mark.skipif(not PYDNET.is_file(), reason=f"PyDNet not found at {PYDNET}")
def test_threaded_depth_never_blocks_and_maps_age(tmp_path):
    from neo_flight.perception.depth_rate import DepthSchedule

    model = OnnxDepthModel(PYDNET, kind="pydnet")
    sched = DepthSchedule(model, threaded=True)
    img = _image()
    try:
        t0 = time.perf_counter()
        dm, t_map = sched.get(Frame(img, 0.0, 0))
        assert dm is None and t_map is None  # nothing finished yet: the caller goes on without depth
        assert time.perf_counter() - t0 < 0.05  # and did not wait for the network
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            dm, t_map = sched.get(Frame(img, 1.0, 1))
            if dm is not None:
                break
            time.sleep(0.01)
        assert dm is not None and t_map in (0.0, 1.0)
        assert dm.scores.shape == (256, 448)  # 1280x720 at its aspect, 640x192's pixel count, sides of 64
    finally:
        sched.close()


def test_the_filter_weighs_stale_neo_readings_less():
    def posterior_variance(age: float) -> float:
        f = VipFilter(FilterConfig())
        f.update_measurements(0.0, [VipMeasurement(0.0, 3.0, "regression", 0.0)])
        tr = f.update_measurements(0.1, [VipMeasurement(0.1, 3.0, "neo", 0.0, depth_age_s=age)])
        return tr.variance

    fresh, stale = posterior_variance(0.0), posterior_variance(0.5)
    assert stale > fresh
    # the Kalman update with R = var_neo + (sigma * age)^2, from the prior the fresh case shows
    cfg = FilterConfig()
    r0, r1 = cfg.variance_neo, cfg.variance_neo + (cfg.depth_age_sigma_mps * 0.5) ** 2
    prior = 1.0 / (1.0 / fresh - 1.0 / r0)
    assert stale == pytest.approx(1.0 / (1.0 / prior + 1.0 / r1), rel=1e-6)
