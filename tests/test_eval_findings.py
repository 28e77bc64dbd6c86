"""The paper's qualitative findings, on a small seeded synthetic dataset built here with numpy.

The dataset models the mechanisms, not the outcomes: a pinhole camera 1.5 m above the ground,
objects as upright silhouettes (a bicycle and a scooter are open frames, so the box centre can
see the background), detector boxes with a small margin and jitter and clipped at the frame edge,
and depth-like scores that are an affine function of true depth whose scale and shift depend on
the scene's lighting (the affine ambiguity of a monocular network), with per-pixel noise.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from neo_flight.evaluation.dataset import DatasetWriter, FrameLabel, ObjectLabel, read_dataset
from neo_flight.evaluation.metrics import error_stats
from neo_flight.evaluation.report import write_report
from neo_flight.evaluation.runner import EvalOptions, evaluate
from neo_flight.types import Box, CameraIntrinsics

W, H, F_PX, CAM_H = 640, 360, 460.0, 1.5
MAP_W, MAP_H = 128, 72
K = CameraIntrinsics(W, H, F_PX, F_PX, W / 2, H / 2)
#: Scene -> (m, s) of depth = m * score + s, and the backdrop distance.
SCENES = {"AM_Simple": (2.0, 0.3, 12.0), "AM_Complex": (2.15, 0.2, 7.0), "PM_Complex": (1.85, 0.45, 7.0),
          "Dusk": (1.7, 0.0, 12.0)}
MARGIN_PX = 3.0
HEIGHTS = {"bystander": (1.75, 1.76), "scooter": (1.14, 1.25), "bicycle": (0.95, 1.18), "car": (1.56, 1.38)}
CLASS = {"bystander": "person", "scooter": "scooter", "bicycle": "bicycle", "car": "car"}
WIDTH = {"bystander": 0.45, "scooter": 1.3, "bicycle": 1.75, "car": 4.2}


def _uv(x: float, y_down: float, z: float) -> tuple[float, float]:
    return K.cx + F_PX * x / z, K.cy + F_PX * y_down / z


class Scene:
    """Draws silhouettes into a true-depth map at map resolution (frame-pixel geometry)."""

    def __init__(self, backdrop: float) -> None:
        vs = (np.arange(MAP_H) + 0.5) * H / MAP_H
        us = (np.arange(MAP_W) + 0.5) * W / MAP_W
        self.U, self.V = np.meshgrid(us, vs)
        ground = np.where(self.V > K.cy, F_PX * CAM_H / np.maximum(self.V - K.cy, 1e-6), np.inf)
        self.depth = np.minimum(ground, backdrop)

    def rect(self, x0: float, x1: float, h0: float, h1: float, z: float) -> np.ndarray:
        """Plane rectangle at depth z, lateral x0..x1, heights h0..h1 above ground; returns its mask."""
        u0, v1 = _uv(x0, CAM_H - h0, z)
        u1, v0 = _uv(x1, CAM_H - h1, z)
        m = (self.U >= u0) & (self.U < u1) & (self.V >= v0) & (self.V < v1)
        self.depth[m] = np.minimum(self.depth[m], z)
        return m

    def ring(self, xc: float, hc: float, r: float, t: float, z: float) -> None:
        x = (self.U - K.cx) * z / F_PX - xc
        h = CAM_H - (self.V - K.cy) * z / F_PX - hc
        rr = np.hypot(x, h)
        m = (rr <= r) & (rr >= r - t)
        self.depth[m] = np.minimum(self.depth[m], z)


def _box(x0, x1, h0, h1, z, rng) -> Box | None:
    u0, v1 = _uv(x0, CAM_H - h0, z)
    u1, v0 = _uv(x1, CAM_H - h1, z)
    j = rng.normal(0, 1.0, 4)
    b = Box(u0 - MARGIN_PX + j[0], v0 - MARGIN_PX + j[1], u1 + MARGIN_PX + j[2], v1 + MARGIN_PX + j[3])
    return b.clipped(W, H)


def _draw_obstacle(sc: Scene, kind: str, x: float, z: float, height: float) -> None:
    w = WIDTH[kind]
    if kind in ("bystander", "car"):
        sc.rect(x - w / 2, x + w / 2, 0.0, height, z)
    elif kind == "bicycle":  # two wheels, a top bar and a seat post: the box centre sees through
        r = min(0.34, height / 2.6)
        sc.ring(x - w / 2 + r, r, r, 0.05, z)
        sc.ring(x + w / 2 - r, r, r, 0.05, z)
        sc.rect(x - w / 2 + r, x + w / 2 - r, height - 0.08, height, z)
        sc.rect(x - 0.05, x + 0.05, r, height, z)
    else:  # scooter: deck, stem at the front, handlebar
        sc.rect(x - w / 2, x + w / 2, 0.05, 0.2, z)
        sc.rect(x + w / 2 - 0.12, x + w / 2, 0.2, height, z)
        sc.rect(x + w / 2 - 0.3, x + w / 2 + 0.05, height - 0.06, height, z)


def _vip(sc: Scene, x: float, z: float, person_h: float, posture: str, rng) -> tuple[Box | None, float]:
    sc.rect(x - 0.225, x + 0.225, 0.0, person_h * {"stand": 1.0, "bend": 0.72, "sit": 0.62}[posture], z)
    top = person_h - 0.25 if posture == "stand" else person_h * (0.72 if posture == "bend" else 0.62) - 0.2
    vest = 0.63 * {"stand": 1.0, "bend": 0.85, "sit": 0.9}[posture]
    return _box(x - 0.21, x + 0.21, top - vest, top, z, rng), z


def _scores(sc: Scene, scene: str, rng) -> np.ndarray:
    m, s, _ = SCENES[scene]
    return ((sc.depth - s) / m * (1 + rng.normal(0, 0.015, sc.depth.shape))).astype(np.float32)


def build_dataset(root, seed: int = 0, frames_per_setting: int = 10) -> set[tuple[int, str]]:
    """Write the dataset; returns (frame, object id) pairs whose box centre sees the background."""
    rng = np.random.default_rng(seed)
    centre_bg: set[tuple[int, str]] = set()
    idx = 0
    with DatasetWriter(root, {"generator": "tests/test_eval_findings.py", "seed": seed}) as w:
        def add(objs, sc, scene, kind, seq, t, tags=()):
            nonlocal idx
            fr = FrameLabel(index=idx, t=t, intrinsics=K, objects=tuple(objs), sequence=seq, kind=kind,
                            scene=scene, tags=tuple(tags))
            w.add(fr, depth=_scores(sc, scene, rng))
            idx += 1

        for v, vh in enumerate((1.62, 1.72, 1.86)):  # static VIP: 3 VIPs x 3 scenes x 2-4 m
            for scene in ("AM_Simple", "AM_Complex", "PM_Complex"):
                for d in (2.0, 2.5, 3.0, 3.5, 4.0):
                    for k in range(frames_per_setting):
                        sc = Scene(SCENES[scene][2])
                        box, z = _vip(sc, 0.0, d, vh, "stand", rng)
                        add([ObjectLabel("vip", box, z, True, 0.63, f"vip{v + 1}")], sc, scene, "static_vip",
                            f"vip{v + 1}_{scene}_{d}", k / 30)
        for kind, hs in HEIGHTS.items():  # static obstacles: 2 instances x 2-4 m
            for i, h in enumerate(hs):
                scene = ("AM_Complex", "PM_Complex")[i]
                for d in (2.0, 2.5, 3.0, 3.5, 4.0):
                    for k in range(max(2, frames_per_setting // 3)):
                        sc = Scene(SCENES[scene][2])
                        _draw_obstacle(sc, kind, 0.0, d, h)
                        box = _box(-WIDTH[kind] / 2, WIDTH[kind] / 2, 0.0, h, d, rng)
                        oid = f"{kind}{i + 1}"
                        u, v = box.center
                        mi, mj = min(int(v * MAP_H / H), MAP_H - 1), min(int(u * MAP_W / W), MAP_W - 1)
                        if sc.depth[mi, mj] > d + 0.5:
                            centre_bg.add((idx, oid))
                        add([ObjectLabel(CLASS[kind], box, d, False, h, oid)], sc, scene, "static_obstacle",
                            f"{oid}_{d}", k / 30)
        # Dynamic run: drone follows the VIP at 2.5 m at 1 m/s past stationary obstacles; the light
        # drops to Dusk at t = 10 s. VIP labelled at 30 FPS, obstacles at 1 FPS.
        obstacles = [("bystander", 1.75, 6.0, 0.9), ("bicycle", 1.18, 9.0, -1.6), ("scooter", 1.14, 12.0, 1.4),
                     ("car", 1.56, 15.0, -3.4)]
        for n in range(int(20 * 30)):
            t = n / 30
            scene = "AM_Simple" if t < 10 else "Dusk"
            sc = Scene(SCENES[scene][2])
            objs = []
            for kind, h, pos, x in obstacles:
                z = pos - t * 1.0 + 1.0
                if z < 1.2:
                    continue
                _draw_obstacle(sc, kind, x, z, h)
                if n % 30 == 0:
                    box = _box(x - WIDTH[kind] / 2, x + WIDTH[kind] / 2, 0.0, h, z, rng)
                    if box is not None and z <= 9.0:
                        objs.append(ObjectLabel(CLASS[kind], box, z, False, h, kind))
            box, z = _vip(sc, 0.0, 2.5 + 0.1 * math.sin(t), 1.72, "stand", rng)
            objs.append(ObjectLabel("vip", box, z, True, 0.63, "vip2"))
            add(objs, sc, scene, "dynamic", "dyn1", t, ("lighting_change",) if t >= 10 else ())
        # Adversarial: the VIP bends, sits; a bystander truncated at the left frame edge.
        for posture in ("bend", "sit"):
            for n in range(30):
                sc = Scene(SCENES["AM_Complex"][2])
                box, z = _vip(sc, 0.0, 2.5, 1.72, posture, rng)
                add([ObjectLabel("vip", box, z, True, 0.63, "vip2", (posture,))], sc, "AM_Complex", "adversarial",
                    f"adv_{posture}", n / 30)
        for n in range(30):
            sc = Scene(SCENES["AM_Complex"][2])
            x = -K.cx * 2.5 / F_PX - 0.05  # half the body beyond the left edge
            _draw_obstacle(sc, "bystander", x, 2.5, 1.76)
            bbox = _box(x - 0.225, x + 0.225, 0.0, 1.76, 2.5, rng)
            vbox, z = _vip(sc, 0.6, 2.5, 1.72, "stand", rng)
            add([ObjectLabel("person", bbox, 2.5, False, 1.76, "bystander_trunc", ("truncated",)),
                 ObjectLabel("vip", vbox, z, True, 0.63, "vip2")], sc, "AM_Complex", "adversarial", "adv_trunc", n / 30)
    return centre_bg


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    centre_bg = build_dataset(root, seed=3)
    ds = read_dataset(root)
    res = evaluate(ds, EvalOptions())
    return ds, res, centre_bg, root


def _med_abs(records):
    return error_stats([r.true_distance for r in records], [r.predicted for r in records]).median_abs


def test_calibration_uses_only_its_subset(run):
    ds, res, _, _ = run
    cal = res.calibration
    assert len(cal.frame_indices) == 5 * 10  # 10 frames at each of 2-4 m of one VIP in AM_Simple
    cal_frames = [f for f in ds.frames if f.index in cal.frame_indices]
    assert {f.scene for f in cal_frames} == {"AM_Simple"} and {f.vip.object_id for f in cal_frames} == {"vip1"}
    assert not {r.frame_index for r in res.records} & cal.frame_indices
    assert cal.neo_pair is not None and cal.neo_pair[1] - cal.neo_pair[0] >= 1.0
    # The calibration scene's true affine is m = 2.0, s = 0.3 up to LT's noise bias.
    assert cal.neo_m == pytest.approx(2.0, rel=0.1)


def test_lt_beats_center_where_the_centre_is_background(run):
    _, res, centre_bg, _ = run
    assert centre_bg, "the open-frame silhouettes should put some box centres on the background"
    recs = {(r.frame_index, r.object_id, r.method): r for r in res.records}
    classes = {}
    for fi, oid in centre_bg:
        lt, ce = recs.get((fi, oid, "neo[lt]")), recs.get((fi, oid, "neo[center]"))
        if lt and ce:
            classes.setdefault(lt.class_name, []).append((abs(lt.error), abs(ce.error)))
    assert classes
    for cls, pairs in classes.items():
        lt_err, ce_err = np.median([p[0] for p in pairs]), np.median([p[1] for p in pairs])
        assert lt_err < ce_err, (cls, lt_err, ce_err)


def test_regression_has_the_lowest_vip_error_in_non_adversarial_scenes(run):
    _, res, _, _ = run
    vip = [r for r in res.records if r.kind == "static_vip" and r.is_vip]
    errs = {m: _med_abs([r for r in vip if r.method == m]) for m in ("regression", "geometric", "neo", "neo_rc")}
    assert min(errs, key=errs.get) == "regression", errs


def test_geometric_overestimates_truncated_obstacles_while_neo_does_not(run):
    _, res, _, _ = run
    trunc = [r for r in res.records if not r.is_vip and r.kind in ("static_obstacle", "adversarial")
             and ("truncated" in r.adversarial or r.class_name == "person" and r.true_distance <= 3.0)]
    geo = error_stats(*zip(*[(r.true_distance, r.predicted) for r in trunc if r.method == "geometric"]))
    neo = error_stats(*zip(*[(r.true_distance, r.predicted) for r in trunc if r.method == "neo"]))
    assert geo.median_signed < -0.3  # over-estimate: the obstacle said farther than it is
    assert neo.median_signed > -0.3 and abs(neo.median_signed) < abs(geo.median_signed)


def test_recalibration_reduces_neo_error_after_a_lighting_change(run):
    _, res, _, _ = run
    assert res.recalibrations.get("dyn1"), "the lighting change should trigger a refit"
    assert min(res.recalibrations["dyn1"]) >= 10.0  # no refit before the light changed
    after = [r for r in res.records if r.sequence == "dyn1" and r.t >= 16.0]
    no_rc, rc = _med_abs([r for r in after if r.method == "neo"]), _med_abs([r for r in after if r.method == "neo_rc"])
    assert rc < no_rc, (rc, no_rc)


def test_report_files_and_paper_column(run, tmp_path):
    _, res, _, _ = run
    rep = write_report(tmp_path, res)
    md = (tmp_path / "report.md").read_text()
    assert "paper (its data)" in md and "(2.5 m, 4 m)" in md
    for section in ("Static VIP", "Static obstacles", "quadrant matrix", "recalibration", "Adversarial",
                    "Normalisation study", "fixed global depth scale"):
        assert section in md, section
    assert {p.name for p in rep.figures} == {"box_static_vip.png", "box_static_obstacle.png", "quadrants.png",
                                              "error_over_time.png"}
    header = (tmp_path / "results.csv").read_text().splitlines()[0]
    assert header.startswith("section,kind,method,class,scene,distance,count,median_signed")
