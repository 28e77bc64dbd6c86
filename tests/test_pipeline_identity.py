"""VIP identity in the pipeline: re-ID on real people, track continuity, obstacles seen past the VIP."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from neo_flight.config import EstimationConfig, FlightConfig, ModelsConfig
from neo_flight.perception.vest import VEST_CLASS, VestDetector
from neo_flight.pipeline import _TRACK_TIMEOUT_S, Perception, _grown, unoccluded_part
from neo_flight.types import Box, CameraIntrinsics, DepthMap, Detection, Frame

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FASTESTDET = SHARED / "models" / "fastestdet" / "FastestDet.onnx"
REID = SHARED / "models" / "person_reid" / "person-reidentification-retail-0288.onnx"
STREET = SHARED / "data" / "images" / "street_persons.jpg"
KITTI = SHARED / "data" / "kitti" / "image_2" / "000000.png"
KITTI_LABEL = SHARED / "data" / "kitti" / "label_2" / "000000.txt"
VEST_BGR = (0, 255, 204)  # fluorescent yellow-green, inside VestConfig's yellow HSV range


def accepted_by_app(scene) -> bool:
    """The app's rule (neo_flight/app/mission.py `_filter`): measurements reach the VIP filter only when
    the scene has some and its identity is not ambiguous."""
    return bool(scene.vip_measurements) and not scene.identity_ambiguous


# ---------------------------------------------------------------------------------------------
# 1. Re-ID with the real network on real people
# ---------------------------------------------------------------------------------------------
class PersonDetector:
    """FastestDet's person detections on the frame (the real network, not a mock)."""

    def __init__(self, det) -> None:
        self.det = det

    def detect(self, frame):
        return [d for d in self.det.detect(frame) if d.class_name == "person" and d.score >= 0.5]


@pytest.fixture(scope="module")
def street():
    for p in (FASTESTDET, REID, STREET):
        if not p.exists():
            pytest.skip(f"{p} is absent: the real-network identity tests need ../shared/models and ../shared/data")
    from neo_flight.perception.reid import OnnxReidEmbedder
    from neo_flight.perception.yolo import OnnxYoloDetector

    det = PersonDetector(OnnxYoloDetector(FASTESTDET, layout="auto"))
    image = cv2.imread(str(STREET))
    persons = det.detect(image)
    assert len(persons) >= 4, "FastestDet should find the four persons of street_persons.jpg"
    # The two persons whose torsos get a vest: the leftmost and the rightmost (they do not overlap).
    left = min(persons, key=lambda d: d.box.center[0]).box
    right = max(persons, key=lambda d: d.box.center[0]).box
    painted = _paint_vests(image, (left, right))
    reid = OnnxReidEmbedder(REID, threads=1)
    return {"det": det, "reid": reid, "painted": painted, "vip": left, "stranger": right}


def _paint_vests(image: np.ndarray, boxes) -> np.ndarray:
    out = image.copy()
    for b in boxes:
        # a vest patch on the upper-middle torso, well inside the person's box
        x1, x2 = int(b.x1 + 0.3 * b.width), int(b.x1 + 0.65 * b.width)
        y1, y2 = int(b.y1 + 0.2 * b.height), int(b.y1 + 0.5 * b.height)
        out[y1:y2, x1:x2] = VEST_BGR
    return out


def _view(painted: np.ndarray, scale: float) -> np.ndarray:
    """Another look at the scene: rescaled and brighter (the crops the re-ID sees differ)."""
    q = cv2.resize(painted, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    return cv2.convertScaleAbs(q, alpha=0.9, beta=15)


def _scaled(b: Box, s: float) -> Box:
    return Box(b.x1 * s, b.y1 * s, b.x2 * s, b.y2 * s)


def _perception(street, reid_threshold: float | None = None) -> Perception:
    models = ModelsConfig() if reid_threshold is None else ModelsConfig(reid_threshold=reid_threshold)
    cfg = FlightConfig(models=models)
    return Perception(cfg, detector=street["det"], vip_detector=VestDetector(cfg.vest), reid=street["reid"])


def test_enrolled_vip_chosen_among_two_vests_by_reid(street):
    p = _perception(street)
    emb = p.enroll(Frame(street["painted"], 0.0, 0), street["vip"])
    assert emb.shape == (256,) and np.linalg.norm(emb) == pytest.approx(1.0, abs=1e-4)
    s_ = 1.25
    frame = Frame(_view(street["painted"], s_), 0.1, 1)
    vests = p.vip_detector.detect(frame)
    assert len(vests) >= 2, "both painted vests must be vest candidates"
    scene = p.process(frame)
    assert not scene.identity_ambiguous, scene.identity_reason
    vip_box, stranger_box = _scaled(street["vip"], s_), _scaled(street["stranger"], s_)
    assert scene.vip is not None and scene.vip.is_vip
    assert scene.vip.box.iou(vip_box) >= 0.8
    # The other vest holder is an obstacle, not the VIP, and never carries the VIP flag.
    assert all(not e.detection.is_vip for e in scene.obstacles)
    assert any(e.detection.box.iou(stranger_box) >= 0.8 for e in scene.obstacles)
    assert not any(e.detection.box.iou(vip_box) >= 0.5 for e in scene.obstacles)
    assert accepted_by_app(scene)


def _kitti_pedestrian(street) -> tuple[np.ndarray, Box]:
    if not (KITTI.exists() and KITTI_LABEL.exists()):
        pytest.skip(f"{KITTI} or its label is absent: no third person to enroll")
    f = KITTI_LABEL.read_text().split("\n")[0].split()
    assert f[0] == "Pedestrian"
    return cv2.imread(str(KITTI)), Box(*map(float, f[4:8]))


# Measured on these crops: the same person under rescale + brightness 0.98-1.00; different people
# 0.53-0.80, and 0.82-0.87 when both wear the vest patch (the README says 0.3-0.7). A threshold
# between the two populations (the default is chosen to be: see the test below):
SEPARATING_THRESHOLD = 0.9


def test_enrolled_third_person_not_in_view_is_ambiguous(street):
    image, box = _kitti_pedestrian(street)
    p = _perception(street, reid_threshold=SEPARATING_THRESHOLD)
    p.enroll(image, box)
    scene = p.process(Frame(_view(street["painted"], 1.25), 0.1, 1))
    assert scene.identity_ambiguous
    assert "re-ID similarity" in scene.identity_reason
    assert not accepted_by_app(scene)
    # Neither vest holder is called an obstacle while unsure.
    for b in (street["vip"], street["stranger"]):
        assert not any(e.detection.box.iou(_scaled(b, 1.25)) >= 0.5 for e in scene.obstacles)


def _single_stranger_in_vest_scene(street, reid_threshold):
    """Enroll the pink-shirted person wearing the vest (calibration of a VIP); in flight only the
    rightmost person, someone else, wears a vest and there is no VIP track yet."""
    image = cv2.imread(str(STREET))
    persons = sorted(street["det"].detect(image), key=lambda d: d.box.center[0])
    third = persons[-2].box
    assert third.iou(street["stranger"]) < 0.3 and third.iou(street["vip"]) < 0.3
    p = _perception(street, reid_threshold)
    p.enroll(_paint_vests(image, (third,)), third)
    return p.process(Frame(_view(_paint_vests(image, (street["stranger"],)), 1.25), 0.1, 1))


def test_single_stranger_in_vest_refused_by_reid(street):
    scene = _single_stranger_in_vest_scene(street, SEPARATING_THRESHOLD)
    assert scene.identity_ambiguous and "re-ID similarity" in scene.identity_reason
    assert not accepted_by_app(scene)


def test_default_reid_threshold_refuses_single_stranger_in_vest(street):
    # two different vest wearers reach 0.82-0.87 cosine with retail-0288 here: the default (0.9)
    # must lie above that, or a lone stranger in a vest would be accepted as the VIP
    scene = _single_stranger_in_vest_scene(street, None)
    assert scene.identity_ambiguous


# ---------------------------------------------------------------------------------------------
# 2. Track continuity without re-ID (synthetic detections, no image)
# ---------------------------------------------------------------------------------------------
W, H, F = 1280, 720, 1000.0
INTR = CameraIntrinsics(W, H, F, F, W / 2, H / 2)


def person_and_vest(d: float, u: float) -> list[Detection]:
    """A 1.7 m person at forward depth d with a 0.63 m vest, centred on column u."""
    ph, pw = F * 1.7 / d, F * 0.55 / d
    top = H / 2 - F * 0.3 / d
    vh = F * 0.63 / d
    vw = min(pw * 0.9, vh * 0.8)
    vtop = top + F * 0.3 / d
    return [Detection(Box(u - pw / 2, top, u + pw / 2, top + ph), "person", 0.9),
            Detection(Box(u - vw / 2, vtop, u + vw / 2, vtop + vh), VEST_CLASS, 0.95, is_vip=True)]


class MetaDetector:
    def detect(self, frame):
        return list(frame.meta["dets"])


def _frame(t: float, i: int, dets: list[Detection]) -> Frame:
    return Frame(None, t, i, INTR, meta={"dets": dets})


def _is(scene, dets: list[Detection]) -> bool:
    return scene.vip is not None and scene.vip.box.iou(dets[0].box) > 0.9


def test_track_keeps_vip_and_never_follows_a_jumping_stranger():
    det = MetaDetector()
    p = Perception(FlightConfig(), detector=det, vip_detector=det, intrinsics=INTR)
    i, t = 0, 0.0

    def step(dets):
        nonlocal i, t
        s = p.process(_frame(t, i, dets))
        i += 1
        t = round(t + 0.1, 6)
        return s

    # VIP walks smoothly at 3 m.
    for k in range(10):
        vip = person_and_vest(3.0, 600 + 10 * k)
        s = step(vip)
        assert not s.identity_ambiguous and _is(s, vip)
    vip_last = vip
    stranger = person_and_vest(3.5, 100.0)  # track cost ~1.2 > _JUMP_COST
    # A second vest appears far away: the VIP is kept (or the frame held), never the stranger.
    for _ in range(5):
        s = step(vip_last + stranger)
        assert not _is(s, stranger) or s.identity_ambiguous
        assert _is(s, vip_last) or s.identity_ambiguous
        assert not any(e.detection.is_vip for e in s.obstacles)
    t_seen = t - 0.1
    # The VIP leaves; only the stranger's vest, far from the VIP's last box: the vest "jumps".
    for _ in range(5):
        s = step(stranger)
        assert s.identity_ambiguous and "jumps" in s.identity_reason
        assert not accepted_by_app(s)  # the stranger's measurements never reach the VIP filter
    # The track was not moved to the stranger: the VIP back at the old place is accepted at once.
    s = step(vip_last + stranger)
    assert not s.identity_ambiguous and _is(s, vip_last) and accepted_by_app(s)
    t_seen = t - 0.1
    # The VIP leaves again: the stranger stays refused until the track times out ...
    while t - t_seen <= _TRACK_TIMEOUT_S:
        s = step(stranger)
        assert s.identity_ambiguous and not accepted_by_app(s)
    # ... then the single remaining vest is accepted. Designed fallback: after _TRACK_TIMEOUT_S the
    # VIP track is forgotten and one vest with no re-ID is taken as the VIP (as on the first frame).
    s = step(stranger)
    assert not s.identity_ambiguous and _is(s, stranger) and accepted_by_app(s)


# ---------------------------------------------------------------------------------------------
# 3. Obstacles seen past the VIP
# ---------------------------------------------------------------------------------------------
class MetaDepth:
    def infer(self, frame):
        m = frame.meta["depth"]
        return DepthMap(scores=m, raw=1.0 / m, frame_width=frame.width, frame_height=frame.height)


def test_obstacle_behind_vip_gets_no_neo_but_geometric():
    vip = person_and_vest(4.0, 640.0)  # person box (571, 285)-(709, 710), vest from y 360
    pbox = vip[0].box
    assert not pbox.touches_edge(W, H)
    # A bystander farther away, seen past the VIP's head and shoulders: about 77 % of it is covered.
    behind = Detection(Box(590, 215, 690, 420), "person", 0.8)
    # Partly hidden: half of it reaches out to the right of the VIP's grown box.
    g = _grown(pbox)
    side = Detection(Box(g.x2 - 100, 300, g.x2 + 150, 560), "person", 0.8)
    depth = np.full((H, W), 30.0, np.float32)
    for b, d in ((side.box, 6.0), (behind.box, 5.0), (pbox, 4.0)):  # far to near: nearer paints over
        depth[int(b.y1):int(b.y2), int(b.x1):int(b.x2)] = d
    cfg = FlightConfig(estimation=EstimationConfig(neo_m=1.0, neo_s=0.0))
    det = MetaDetector()
    p = Perception(cfg, detector=det, vip_detector=det, depth_model=MetaDepth(), intrinsics=INTR)
    s = p.process(Frame(None, 0.0, 0, INTR, meta={"dets": vip + [behind, side], "depth": depth}))
    assert _is(s, vip) and not s.identity_ambiguous
    assert s.rejected.get("neo_occluded_by_vip") == 1
    by = {(round(e.detection.box.x1), e.method): e for e in s.obstacles}
    assert (round(behind.box.x1), "neo") not in by
    assert (round(behind.box.x1), "geometric") in by
    # The partly hidden one is measured on its free part: its own depth, not the VIP's 4 m.
    assert by[(round(side.box.x1), "neo")].distance == pytest.approx(6.0, rel=0.05)
    # Without the VIP mask the lower-percentile score over the whole box would hit the VIP.
    assert p._neo_score(MetaDepth().infer(Frame(None, 0, 0, INTR, meta={"depth": depth})), side.box) \
        == pytest.approx(4.0, rel=0.05)


def _largest_free_rect_area(box: tuple[int, int, int, int], occ: tuple[int, int, int, int]) -> int:
    """Brute force on the integer grid: the largest axis-aligned rectangle inside box with no
    cell in occ (an independent check of unoccluded_part)."""
    x1, y1, x2, y2 = box
    free = np.ones((y2 - y1, x2 - x1), np.int32)
    ox1, oy1, ox2, oy2 = max(occ[0], x1), max(occ[1], y1), min(occ[2], x2), min(occ[3], y2)
    if ox2 > ox1 and oy2 > oy1:
        free[oy1 - y1:oy2 - y1, ox1 - x1:ox2 - x1] = 0
    ii = np.pad(np.cumsum(np.cumsum(1 - free, 0), 1), ((1, 0), (1, 0)))
    h, w = free.shape
    best = 0
    for a in range(h):
        for b in range(a + 1, h + 1):
            for c in range(w):
                for d in range(c + 1, w + 1):
                    if ii[b, d] - ii[a, d] - ii[b, c] + ii[a, c] == 0:
                        best = max(best, (b - a) * (d - c))
    return best


def test_unoccluded_part_no_overlap_returns_the_box():
    b = Box(10, 10, 50, 90)
    assert unoccluded_part(b, Box(60, 0, 100, 100)) == b
    assert unoccluded_part(b, Box(0, 95, 100, 120)) == b


def test_unoccluded_part_is_the_largest_free_strip():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(60):
        bx = (0, 0, int(rng.integers(6, 13)), int(rng.integers(6, 13)))
        ox1, oy1 = int(rng.integers(-3, bx[2])), int(rng.integers(-3, bx[3]))
        occ = (ox1, oy1, ox1 + int(rng.integers(1, 10)), oy1 + int(rng.integers(1, 10)))
        box, occluder = Box(*map(float, bx)), Box(*map(float, occ))
        got = unoccluded_part(box, occluder, min_fraction=1e-9)
        expect = _largest_free_rect_area(bx, occ)
        if expect == box.area:
            assert got == box
            continue
        if expect == 0:
            assert got is None
            continue
        assert got is not None and got.area == pytest.approx(expect)
        # inside the box and free of the occluder
        assert box.x1 <= got.x1 and got.x2 <= box.x2 and box.y1 <= got.y1 and got.y2 <= box.y2
        ix = max(0.0, min(got.x2, occluder.x2) - max(got.x1, occluder.x1))
        iy = max(0.0, min(got.y2, occluder.y2) - max(got.y1, occluder.y1))
        assert ix * iy == 0.0
        checked += 1
    assert checked > 20


def test_unoccluded_part_mostly_covered_is_none():
    b = Box(100, 100, 200, 300)
    assert unoccluded_part(b, Box(90, 90, 180, 310)) is None  # 20 % left
    part = unoccluded_part(b, Box(90, 90, 160, 310))  # 40 % left >= 30 %
    assert part == Box(160, 100, 200, 300)
    assert unoccluded_part(b, Box(0, 0, 1000, 1000)) is None
