"""Simulated detector and depth network: contract, determinism, error model, paper calibration."""
import dataclasses

import numpy as np
import pytest

from neo_flight.errors import PerceptionError
from neo_flight.types import CameraIntrinsics, Frame
from sim_sitl.render import DronePose, Renderer
from sim_sitl.sim_perception import (
    DepthParams, DetectorParams, SceneDepthParams, SimDepthModel, SimDetector, disp_to_depth,
)
from sim_sitl.world import LightingKey, ObstacleSpec, PathLeg, VipSpec, World, WorldSpec

K = CameraIntrinsics.from_fov(960, 720, 82.6)
R = Renderer(K, (640, 192))
EXACT = DetectorParams(jitter_frac=0.0, jitter_px=0.0, size_bias={}, posture_shrink={}, p_miss_vip=0.0,
                       p_miss=0.0, fp_rate=0.0)


def _frame(d=3.0, scene="AM_Simple", vip_height=1.70, obstacles=(), path=(), t=0.0, index=0):
    w = World(WorldSpec(vip=VipSpec(height_m=vip_height), path=list(path), obstacles=list(obstacles),
                        lighting=[LightingKey(0.0, scene)]))
    ws = w.at(t)
    pose = DronePose((ws.vip.position[0] - d - 0.14, 0.0, -1.5), 0.0)
    return R.render(t, pose, ws).to_frame(index)


def test_needs_simulator_truth():
    with pytest.raises(PerceptionError, match="meta"):
        SimDetector().detect(Frame(None, 0.0, 0, K))
    with pytest.raises(PerceptionError):
        SimDepthModel().infer(Frame(None, 0.0, 0, K))


def test_exact_detector_returns_truth_boxes_for_vip_person_and_vest():
    f = _frame()
    vip = f.meta["truth"].vip()
    dets = SimDetector(EXACT).detect(f)
    by = {d.class_name: d for d in dets}
    assert set(by) == {"person", "vip_vest"}
    assert by["vip_vest"].is_vip and not by["person"].is_vip
    assert by["vip_vest"].box == vip.vest_box and by["person"].box == vip.box


def test_detector_is_deterministic_and_hidden_objects_vanish():
    frames = [_frame(index=i) for i in range(5)]
    a = [SimDetector(seed=7).detect(f) for f in frames]
    b = [SimDetector(seed=7).detect(f) for f in frames]
    assert [[d.box for d in x] for x in a] == [[d.box for d in x] for x in b]
    f = frames[0]
    hidden = Frame(f.image, f.t, f.index, f.intrinsics, {**f.meta, "hidden": frozenset({"vip"})})
    assert SimDetector(EXACT).detect(hidden) == []


def test_jitter_and_bias_statistics():
    f = _frame()
    vest = f.meta["truth"].vip().vest_box
    det = SimDetector(DetectorParams(fp_rate=0.0, p_miss_vip=0.0, jitter_corr=0.0), seed=1)
    hs = [d.box.height for _ in range(400) for d in det.detect(f) if d.class_name == "vip_vest"]
    assert np.mean(hs) == pytest.approx(0.965 * vest.height, rel=0.01)
    assert 0.02 * vest.height < np.std(hs) < 0.08 * vest.height


def test_occluded_objects_are_missed_and_false_positives_appear():
    behind = ObstacleSpec(id="b", kind="bystander", position=[2.0, 0.0], height_m=1.6)
    f = _frame(obstacles=[behind])
    pairs = SimDetector(EXACT).detect_with_truth(f)
    assert all(o is None or o.object_id != "b" for _, o in pairs)
    fp = SimDetector(dataclasses.replace(EXACT, fp_rate=2.0), seed=3).detect_with_truth(f)
    assert sum(o is None for _, o in fp) > 0


def test_bend_shrinks_the_vest_box_beyond_geometry():
    path = [PathLeg("bend", 5.0)]
    f = _frame(path=path, t=3.0)
    vip = f.meta["truth"].vip()
    assert vip.posture == "bend"
    plain = SimDetector(EXACT).detect(f)
    shrunk = SimDetector(dataclasses.replace(EXACT, posture_shrink={"bend": 0.9})).detect(f)
    hv = {d.class_name: d.box.height for d in plain}["vip_vest"]
    hs = {d.class_name: d.box.height for d in shrunk}["vip_vest"]
    assert hs == pytest.approx(0.9 * hv)


def test_depth_is_monodepth2_like_and_affine_in_inverse_depth():
    f = _frame()
    p = DepthParams(size=[640, 192], scenes={"AM_Simple": SceneDepthParams(scale=5.0, shift=0.0, vest_bias=0.0,
                                                                          vest_spread=0.0, noise=0.0)},
                    drift_frac=0.0, flicker_frac=0.0, car_bias=0.0, car_spread=0.0, blur_px=1)
    dm = SimDepthModel(p).infer(f)
    truth = f.meta["truth"].depth
    assert dm.raw.shape == (192, 640) and (dm.raw > 0).all() and (dm.raw <= 1).all()
    assert np.array_equal(dm.scores, disp_to_depth(dm.raw, 0.1, 100.0).astype(np.float32))
    ok = truth < 40  # clipped region aside, score = depth / scale
    assert np.allclose(dm.scores[ok], truth[ok] / 5.0, rtol=1e-3)


def test_depth_scale_differs_by_scene_and_is_deterministic():
    p = DepthParams(size=[640, 192])
    fa = _frame(scene="AM_Simple")
    a = SimDepthModel(p, seed=2).infer(fa)
    b = SimDepthModel(p, seed=2).infer(_frame(scene="AM_Simple"))
    c = SimDepthModel(p, seed=2).infer(_frame(scene="PM_Complex"))
    assert np.array_equal(a.raw, b.raw)
    ground = fa.meta["truth"].ids == -1
    ground[:150] = False  # near ground only: the backgrounds differ between the scenes
    ratio = np.median(c.scores[ground] / a.scores[ground])
    # The evening scale is 5.15 against 5.4: the same ground reads ~5 % farther.
    assert ratio == pytest.approx(5.4 / 5.15, rel=0.02)


def _lt(dmap, box):
    b = dmap.to_map(box)
    v = dmap.scores[int(b.y1):int(np.ceil(b.y2)), int(b.x1):int(np.ceil(b.x2))].ravel()
    k = max(1, v.size // 10)
    return float(np.partition(v, k - 1)[:k].mean())


def test_defaults_reproduce_the_papers_vip_error_magnitudes():
    """Fig. comparison-over-vip: Regression median within +-8 cm, Geometric -18..-2 cm, Neo +-25 cm."""
    det, dm = SimDetector(seed=0), SimDepthModel(DepthParams(size=[640, 192]), seed=0)
    rows = []
    for scene in ("AM_Simple", "AM_Complex", "PM_Complex"):
        for d in (2.0, 2.5, 3.0, 3.5, 4.0):
            for i in range(6):
                f = _frame(d, scene, index=i, t=i / 30)
                dmap = dm.infer(f)
                for det_ in det.detect(f):
                    if det_.class_name == "vip_vest":
                        b = det_.box
                        rows.append((scene, d, b.width, b.height, b.area, _lt(dmap, b)))
    a = np.array([r[1:] for r in rows])
    scene = np.array([r[0] for r in rows])
    cal = (scene == "AM_Simple") & np.isin(a[:, 0], (2.0, 3.0, 4.0))
    X = np.c_[a[:, 1:4], np.ones(len(a))]
    coef = np.linalg.lstsq(X[cal], a[cal, 0], rcond=None)[0]
    pair = (scene == "AM_Simple") & np.isin(a[:, 0], (2.5, 4.0))
    m, s = np.polyfit(a[pair, 4], a[pair, 0], 1)
    preds = {"regression": X @ coef, "geometric": K.fy * 0.63 / a[:, 2], "neo": m * a[:, 4] + s}
    for name, lo, hi in (("regression", -0.08, 0.08), ("geometric", -0.18, -0.02), ("neo", -0.25, 0.25)):
        for sc in ("AM_Simple", "AM_Complex", "PM_Complex"):
            err = np.median(a[scene == sc, 0] - preds[name][scene == sc])
            assert lo <= err <= hi, f"{name} in {sc}: median error {err:+.3f} m outside [{lo}, {hi}]"


def test_geometric_overestimates_a_truncated_bystander_neo_does_not():
    by = ObstacleSpec(id="b", kind="bystander", position=[0.0, 0.0], height_m=1.75)
    w = World(WorldSpec(vip=VipSpec(start=[-30.0, 0.0]), obstacles=[by])).at(0.0)
    dm = SimDepthModel(DepthParams(size=[640, 192]))
    errs = {}
    for d in (2.0, 4.0):  # 2 m: feet cut by the frame's bottom edge; 4 m: whole
        f = R.render(0.0, DronePose((-d - 0.14, 0.0, -1.5), 0.0), w).to_frame(0)
        o = f.meta["truth"].get("b")
        box = SimDetector(EXACT).detect(f)[0].box
        errs[d] = (o.distance - K.fy * 1.75 / box.height, _lt(dm.infer(f), box))
        assert o.truncated == (d == 2.0)
    # Neo's line through the two frames' scores is exact; the point is Geometric* at 2 m.
    assert errs[2.0][0] < -0.3   # Geometric* (true height) overestimates the truncated one
    assert abs(errs[4.0][0]) < 0.1
    assert errs[2.0][1] < errs[4.0][1]  # the depth score still orders them correctly
