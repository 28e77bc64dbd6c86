"""The realistic perception error profile: its fits reproduce from the real models on real KITTI frames,
and the simulated maps and detections show the fitted statistics."""
from pathlib import Path

import numpy as np
import pytest

from neo_flight.types import CameraIntrinsics
from sim_sitl.realistic import depth_errors as de
from sim_sitl.realistic import detector_errors as dx
from sim_sitl.realistic.depth_stats import depth_error_stats
from sim_sitl.realistic.profile import make_sim_perception
from sim_sitl.render import DronePose, Renderer
from sim_sitl.sim_perception import DepthParams, PerceptionParams, SimDepthModel, SimDetector
from sim_sitl.world import LightingKey, ObstacleSpec, World, WorldSpec

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "kitti"
PYDNET = SHARED / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"
YOLOX = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"
K = CameraIntrinsics.from_fov(960, 720, 82.6)
R = Renderer(K, (640, 192))
KINDS = ["bystander", "car", "bicycle", "scooter", "bystander", "car", "bystander"]


def _need(*paths):
    pytest.importorskip("onnxruntime")
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} is absent (the shared test material)")


def _scene_frames(n=6, kinds=KINDS):
    obs = [ObstacleSpec(id=f"o{i}", kind=k, position=[4 + 3 * i, (-1) ** i * (1 + i % 3)]) for i, k in enumerate(kinds)]
    w = World(WorldSpec(obstacles=obs, lighting=[LightingKey(0.0, "AM_Simple")]))
    return [R.render(i / 30, DronePose((-3.0 + 0.5 * i, 0.0, -1.5), 0.0), w.at(0.0)).to_frame(i) for i in range(n)]


def test_fit_script_reproduces_the_stored_pydnet_fit():
    _need(KITTI, PYDNET)
    from sim_sitl.realistic.fit_pydnet import fit_pydnet

    pooled = fit_pydnet(KITTI, PYDNET)["pooled"]
    for k, v in de.PYDNET_FIT.items():
        assert pooled[k] == pytest.approx(v, abs=0.01), k
    assert 0.8 < pooled["spearman"] < 0.95  # the 0.83-0.88 on 000000-02


def test_fit_script_reproduces_the_stored_yolox_fit():
    _need(KITTI, YOLOX)
    from sim_sitl.realistic.fit_yolox import fit_yolox

    fit = fit_yolox(KITTI, YOLOX)
    scale = 416 / 1242 * 375  # fraction of a KITTI frame's height -> network-input px
    assert fit["h50"] * scale == pytest.approx(dx.YOLOX_FIT["h50_px"], abs=0.2)
    assert fit["width"] * scale == pytest.approx(dx.YOLOX_FIT["width_px"], abs=0.2)
    assert fit["fp_per_frame"] == pytest.approx(dx.YOLOX_FIT["fp_per_frame"], abs=0.01)


def test_simulated_depth_errors_have_pydnets_statistics():
    """Sim map vs truth against PyDNet vs LiDAR. Tolerances: 0.08 on the slope and abs_rel, 25 % on the
    error spreads, 0.04 on the low-row bias (and its sign), 0.3 on the edge ratio. Spearman is not
    compared: it depends on the scene's depth range (KITTI 3-80 m, this street 1-25 m)."""
    m = de.RealisticDepthModel(DepthParams(size=[640, 192]), seed=1)
    stats = [depth_error_stats(m.infer(f).scores, f.meta["truth"].depth, edge_px=3).as_dict() for f in _scene_frames()]
    sim = {k: float(np.mean([s[k] for s in stats])) for k in de.PYDNET_FIT}
    fit = de.PYDNET_FIT
    assert sim["compress_b"] == pytest.approx(fit["compress_b"], abs=0.08)
    assert sim["abs_rel"] == pytest.approx(fit["abs_rel"], abs=0.08)
    assert sim["sigma_smooth"] == pytest.approx(fit["sigma_smooth"], rel=0.25)
    assert sim["sigma_iid"] == pytest.approx(fit["sigma_iid"], rel=0.25)
    assert sim["low_bias"] < 0 and sim["low_bias"] == pytest.approx(fit["low_bias"], abs=0.04)
    assert sim["edge_ratio"] == pytest.approx(fit["edge_ratio"], abs=0.3)
    # the ideal model is nearly affine in inverse depth: far smaller errors on the same frames
    ideal = SimDepthModel(DepthParams(size=[640, 192]), seed=1)
    f = _scene_frames(1)[0]
    assert depth_error_stats(ideal.infer(f).scores, f.meta["truth"].depth).abs_rel < 0.5 * sim["abs_rel"]


def test_misses_come_in_bursts_at_the_fitted_rate():
    frames = _scene_frames(1, kinds=["bystander"] * 7)
    f = frames[0]
    det = dx.RealisticDetector(seed=3)
    clear = [o for o in f.meta["truth"].objects if not o.is_vip and o.box is not None
             and o.occluded_fraction < 0.05 and not o.truncated]
    far = min(clear, key=lambda o: abs(o.box.height - 50))  # a small bystander, recall ~0.6-0.8
    seen = []
    for i in range(3000):
        pairs = det.detect_with_truth(f)
        seen.append(any(o is not None and o.object_id == far.object_id and d.class_name == "person" for d, o in pairs))
    miss = 1.0 - np.mean(seen)
    expect = 1.0 - dx.size_recall(far.box.height, 960)
    assert miss == pytest.approx(expect, abs=0.05 + 0.2 * expect)
    runs, n = [], 0
    for s in seen:
        if not s:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    assert np.mean(runs) > 3.0  # bursts (independent misses at this rate would average ~1-1.5 frames)


def test_ghosts_persist_and_bicycles_are_sometimes_motorcycles():
    f = _scene_frames(1, kinds=["bicycle"])[0]
    det = dx.RealisticDetector(seed=5)
    ghosts, classes = {}, set()
    for _ in range(3000):
        for d, o in det.detect_with_truth(f):
            if o is None:
                ghosts[d.box.as_tuple()] = ghosts.get(d.box.as_tuple(), 0) + 1
            elif o.class_name == "bicycle":
                classes.add(d.class_name)
    assert ghosts and np.mean(list(ghosts.values())) > 15  # the same box for half a second and more
    assert sum(ghosts.values()) / 3000 == pytest.approx(dx.YOLOX_FIT["fp_per_frame"], rel=0.5)
    assert classes == {"bicycle", "motorcycle"}


def test_ideal_profile_is_the_plain_model_and_realistic_wraps_it():
    det, depth = make_sim_perception(PerceptionParams(errors="ideal"), seed=0)
    assert type(det) is SimDetector and type(depth) is SimDepthModel
    det, depth = make_sim_perception(PerceptionParams(), seed=0, errors="realistic")
    assert isinstance(det, dx.RealisticDetector) and isinstance(depth, de.RealisticDepthModel)
