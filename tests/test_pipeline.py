"""Perception pipeline on synthetic frames: every method, identity, bend/blur flags, recalibration, worker."""
from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from neo_flight.calibration_file import Calibration, NeoCalibration, RegressionCalibration
from neo_flight.config import EstimationConfig, FlightConfig
from neo_flight.perception import tiny_graphs as tg
from neo_flight.perception.depth import OnnxDepthModel
from neo_flight.perception.vest import VestDetector
from neo_flight.perception.yolo import OnnxYoloDetector
from neo_flight.pipeline import Perception
from neo_flight.types import Box, CameraIntrinsics, DepthMap, Detection, Frame

W, H, F = 1280, 720, 1000.0
INTR = CameraIntrinsics(W, H, F, F, W / 2, H / 2)
VEST_H = 0.63
YELLOW = (40, 255, 220)


def person_boxes(d: float, u: float, bend: bool = False) -> tuple[Box, Box]:
    """(person, vest) boxes of a 1.7 m person at forward depth d, centred on column u."""
    ph, pw = F * 1.7 / d, F * 0.55 / d
    if bend:  # bending: shorter and wider box
        ph, pw = ph * 0.6, pw * 1.5
    top = H / 2 - F * 0.3 / d
    person = Box(u - pw / 2, top, u + pw / 2, top + ph)
    vh = F * VEST_H / d
    vw = min(pw * 0.9, vh * 0.8)
    if bend:  # the torso leans towards the camera: the vest looks shorter
        vh *= 0.65
    vtop = top + F * 0.3 / d
    return person, Box(u - vw / 2, vtop, u + vw / 2, vtop + vh)


class Scene:
    """Renders a frame and serves ground-truth detections and depth like the simulator does."""

    def __init__(self, people: list[tuple[float, float, bool, bool]], car: tuple[float, float] | None = (8.0, 1000.0),
                 depth_scale: float = 1.0, seed: int = 0):
        self.people = people  # (depth, u, has_vest, bend)
        self.car, self.depth_scale, self.seed = car, depth_scale, seed

    def frame(self, t: float, index: int, blur: bool = False) -> Frame:
        rng = np.random.default_rng(self.seed + index)
        img = np.clip(rng.normal(110, 12, (H, W, 3)), 0, 255).astype(np.uint8)
        meta_dets, depth = [], np.full((H // 4, W // 4), 30.0, np.float32)
        if self.car is not None:
            d, u = self.car
            hb = F * 1.7 / d
            box = Box(u - F * 2.0 / d, H / 2 - hb / 2, u + F * 2.0 / d, H / 2 + hb / 2)
            meta_dets.append(Detection(box, "car", 0.9))
            self._paint(img, depth, box, (60, 60, 160), d)
        for d, u, vest, bend in sorted(self.people, key=lambda p: -p[0]):
            pbox, vbox = person_boxes(d, u, bend)
            meta_dets.append(Detection(pbox, "person", 0.85))
            self._paint(img, depth, pbox, (80, 50, 40), d)
            if vest:
                x1, y1, x2, y2 = (max(0, int(round(v))) for v in vbox.as_tuple())
                img[y1:y2, x1:x2] = YELLOW
        if blur:
            img = cv2.GaussianBlur(img, (31, 31), 12)
        return Frame(img, t, index, INTR, meta={"dets": meta_dets, "depth": depth * self.depth_scale})

    @staticmethod
    def _paint(img, depth, box, colour, d):
        x1, y1, x2, y2 = (int(round(v)) for v in box.as_tuple())
        img[max(0, y1):y2, max(0, x1):x2] = np.clip(np.array(colour) + img[max(0, y1):y2, max(0, x1):x2] * 0.2 - 20, 0, 255)
        depth[max(0, y1) // 4:y2 // 4, max(0, x1) // 4:x2 // 4] = d


class TruthDetector:
    def detect(self, frame):
        return list(frame.meta["dets"])


class TruthDepth:
    def infer(self, frame):
        m = frame.meta["depth"]
        return DepthMap(scores=m, raw=1.0 / m, frame_width=frame.width, frame_height=frame.height)


def regression_cal() -> RegressionCalibration:
    # d = k / h is the truth; a line in h through two points of it (2.5 m and 3.5 m) is the paper's model.
    h1, h2 = F * VEST_H / 2.5, F * VEST_H / 3.5
    b = (2.5 - 3.5) / (h1 - h2)
    return RegressionCalibration(a=0.0, b=b, c=0.0, intercept=2.5 - b * h1, features=("w", "h", "area"))


def calibration(with_samples: bool = True) -> Calibration:
    scores = (2.0, 2.0, 4.0, 4.0) if with_samples else ()
    return Calibration(regression=regression_cal(),
                       neo=NeoCalibration(m=1.0, s=0.0, method="lt", percentile=10.0, scores=scores, distances=scores))


def make(cal=None, **kw) -> Perception:
    return Perception(FlightConfig(), detector=TruthDetector(), vip_detector=VestDetector(FlightConfig().vest),
                      depth_model=TruthDepth(), intrinsics=INTR,
                      calibration=cal if cal is not None else calibration(), **kw)


def test_all_methods_for_vip_and_obstacles():
    scene = Scene([(3.0, 640.0, True, False), (5.0, 300.0, False, False)])
    p = make()
    s = p.process(scene.frame(0.0, 0))
    assert s.vip is not None and s.vip.class_name == "person" and s.vip.is_vip
    by = {e.method: e for e in s.vip_estimates}
    assert set(by) == {"regression", "neo", "geometric"}
    for e in by.values():
        assert e.distance == pytest.approx(3.0, rel=0.05), e.method
        assert e.bearing == pytest.approx(0.0, abs=0.01)
        assert e.position[2] == pytest.approx(e.distance)
    assert by["regression"].detection.class_name == "vip_vest"  # the vest box feeds regression and geometric
    assert {m.source for m in s.vip_measurements} == {"regression", "neo", "geometric"}
    assert all(m.reliable for m in s.vip_measurements)
    # Obstacles: the stranger and the car, never the VIP.
    classes = sorted({(e.detection.class_name, e.method) for e in s.obstacles})
    assert classes == [("car", "geometric"), ("car", "neo"), ("person", "geometric"), ("person", "neo")]
    for e in s.obstacles:
        if e.detection.class_name == "person":
            assert e.distance == pytest.approx(5.0, rel=0.08)
            # Bearing from the box centre: column 300 is left of the centre.
            assert e.bearing == pytest.approx(np.arctan2(300 - 640, F), abs=0.01)
            assert e.position[0] == pytest.approx(5.0 * (300 - 640) / F, rel=0.1)
        assert not e.detection.is_vip
    assert s.neo_coefficients == (1.0, 0.0)
    assert set(s.timings) >= {"detector", "vip_detector", "depth", "estimation"}
    assert not s.identity_ambiguous and not s.blurred


def test_bend_marks_reference_unreliable_and_skips_recalibration():
    p = make()
    stand = Scene([(3.0, 640.0, True, False)])
    for i in range(5):
        assert p.process(stand.frame(i * 0.1, i)).reference_reliable
    skipped = p.recalibrator.skipped
    s = p.process(Scene([(3.0, 640.0, True, True)]).frame(0.5, 5))
    assert not s.reference_reliable
    assert p.recalibrator.skipped == skipped + 1
    assert not next(m for m in s.vip_measurements if m.source == "regression").reliable
    # Standing again: the frame of the change back is a jump too, the next one is reliable.
    p.process(stand.frame(0.6, 6))
    assert p.process(stand.frame(0.7, 7)).reference_reliable


def test_truncated_vip_is_unreliable():
    p = make()
    s = p.process(Scene([(2.2, 40.0, True, False)]).frame(0.0, 0))
    assert s.vip is not None and not s.reference_reliable


def test_blurred_vip_region_flagged_and_skipped():
    p = make()
    scene = Scene([(3.0, 640.0, True, False)])
    assert not p.process(scene.frame(0.0, 0)).blurred
    s = p.process(scene.frame(0.1, 1, blur=True))
    assert s.blurred and not any(m.reliable for m in s.vip_measurements)


def test_recalibration_follows_depth_drift():
    # The depth network's scale drifts by 1.4x; regression (the reference) stays right.
    p = make()
    drift = Scene([(3.0, 640.0, True, False)], depth_scale=1.4)
    recal_seen = False
    for i in range(40):  # 10 s at 4 fps: the 1 FPS window of 5 fills
        s = p.process(drift.frame(i * 0.25, i))
        recal_seen |= s.recalibrated
    assert recal_seen
    neo = next(e for e in s.vip_estimates if e.method == "neo")
    # Algorithm 1 keeps the n_o original samples (alpha = 0.75), so Neo moves towards the
    # reference without reaching it: the error must shrink from the drifted 1.4 x 3 m.
    assert abs(neo.distance - 3.0) < 0.8 * abs(1.4 * 3.0 - 3.0)
    assert s.neo_coefficients != (1.0, 0.0)


def test_identity_by_track_and_ambiguity():
    vip_only = Scene([(3.0, 640.0, True, False)], car=None)
    both = Scene([(3.0, 660.0, True, False), (3.3, 250.0, True, False)], car=None)
    p = make()
    p.process(vip_only.frame(0.0, 0))
    s = p.process(both.frame(0.1, 1))
    assert not s.identity_ambiguous
    assert s.vip.box.center[0] == pytest.approx(660.0, abs=5)
    # The stranger in a vest is an obstacle; the VIP is not.
    assert {round(e.detection.box.center[0]) for e in s.obstacles} == {250}
    fresh = make()
    s2 = fresh.process(both.frame(0.0, 0))
    assert s2.identity_ambiguous and "vest candidates" in s2.identity_reason
    assert s2.obstacles == ()  # no vest holder is called an obstacle while unsure


def test_hidden_vest_person_not_an_obstacle():
    p = make()
    p.process(Scene([(3.0, 640.0, True, False)], car=None).frame(0.0, 0))
    s = p.process(Scene([(3.0, 642.0, False, False)], car=None).frame(0.1, 1))
    assert s.vip is None and s.obstacles == ()


def test_pipeline_through_real_onnx_graphs(tmp_path):
    det = OnnxYoloDetector(tg.save(tg.bright_box_yolov8(names=["person", "car"], cls=1), tmp_path / "d.onnx"))
    depth = OnnxDepthModel(tg.save(tg.channel_mean_depth("monodepth2", size=(256, 80)), tmp_path / "m.onnx"))
    img = np.zeros((H, W, 3), np.uint8)
    img[200:400, 900:1100] = 255  # "car" for the bright-box graph
    img[300:510, 500:668] = YELLOW  # vest: 210 px tall -> 3 m through the pinhole
    cfg = FlightConfig(estimation=EstimationConfig(neo_m=1.0, neo_s=0.0))
    p = Perception(cfg, detector=det, vip_detector=VestDetector(cfg.vest), depth_model=depth, intrinsics=INTR,
                   calibration=Calibration(regression=regression_cal()))
    s = p.process(Frame(img, 0.0, 0))
    geo = next(e for e in s.vip_estimates if e.method == "geometric")
    assert geo.distance == pytest.approx(3.0, rel=0.03)
    assert {e.method for e in s.vip_estimates} == {"regression", "neo", "geometric"}
    car = [e for e in s.obstacles if e.detection.class_name == "car"]
    assert {e.method for e in car} == {"neo", "geometric"}
    np.testing.assert_allclose(car[0].detection.box.as_tuple(), (900, 200, 1100, 400), atol=3)


class SlowDetector(TruthDetector):
    def __init__(self, delay: float):
        self.delay = delay

    def detect(self, frame):
        time.sleep(self.delay)
        return super().detect(frame)


class FixedLatencyClock:
    """now() = the newest frame's capture time + 0.25 s: latency accounting is exact."""

    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t + 0.25

    def sleep(self, s):
        pass


def test_worker_newest_first_drops_counted_latency():
    clock = FixedLatencyClock()
    scene = Scene([(3.0, 640.0, True, False)], car=None)
    frames = [scene.frame(i / 30.0, i) for i in range(30)]
    p = Perception(FlightConfig(), detector=SlowDetector(0.01), vip_detector=VestDetector(FlightConfig().vest),
                   depth_model=TruthDepth(), intrinsics=INTR,
                   calibration=calibration(), clock=clock)
    seen = []
    try:
        for f in frames:
            clock.t = f.t
            p.submit(f)
            s = p.latest()
            if s is not None:
                seen.append(s.frame_index)
        deadline = time.monotonic() + 10
        while (p.latest() is None or p.latest().frame_index != 29) and time.monotonic() < deadline:
            time.sleep(0.01)
        last = p.latest()
    finally:
        p.close()
    assert last is not None and last.frame_index == 29
    assert seen == sorted(seen)  # never an older estimate after a newer one
    assert p.dropped_frames > 0 and last.dropped_frames <= p.dropped_frames
    assert last.latency == pytest.approx(0.25)  # clock.t was left at frame 29's capture time
    assert last.timings["detector"] >= 0.01
