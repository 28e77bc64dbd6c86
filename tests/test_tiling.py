"""Tiled detection for small people: grid, merge, rate, and recall on real images with FastestDet."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from neo_flight.evaluation.matching import match_objects
from neo_flight.perception.tiling import TiledDetector, tile_grid
from neo_flight.types import Box, Frame

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "kitti"
STREET = SHARED / "data" / "images" / "street_persons.jpg"
FASTEST = SHARED / "models" / "fastestdet" / "FastestDet.onnx"
YOLOX = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"
needs = pytest.mark.skipif(not (FASTEST.is_file() and STREET.is_file() and (KITTI / "label_2").is_dir()),
                           reason=f"FastestDet, street_persons.jpg or the KITTI frames not found under {SHARED}")


def test_tiles_cover_the_frame_with_overlap():
    for w, h, t in [(1242, 375, 416), (1280, 720, 512), (300, 200, 416)]:
        tiles = tile_grid(w, h, t, 0.25)
        cover = np.zeros((h, w), bool)
        for x1, y1, x2, y2 in tiles:
            assert 0 <= x1 < x2 <= w and 0 <= y1 < y2 <= h and x2 - x1 == min(t, w) and y2 - y1 == min(t, h)
            cover[y1:y2, x1:x2] = True
        assert cover.all()
        xs = sorted({x1 for x1, *_ in tiles})
        for a, b in zip(xs, xs[1:]):
            assert b - a <= 0.75 * min(t, w) + 1  # neighbours overlap by at least a quarter
    assert len(tile_grid(1242, 375, 416, 0.25)) == 4


@pytest.fixture(scope="module")
def fastestdet():
    if not FASTEST.is_file():
        pytest.skip(f"FastestDet not found at {FASTEST}")
    from neo_flight.perception.yolo import OnnxYoloDetector

    return OnnxYoloDetector(FASTEST)


@needs
def test_kitti_pedestrians_found_and_matched_one_to_one(fastestdet):
    from neo_flight.evaluation.kitti import read_kitti

    tiled = TiledDetector(fastestdet, tile_px=416)
    found = total = 0
    for fr in read_kitti(KITTI):
        dets = tiled.detect(cv2.imread(str(fr.image_path)))
        ms = match_objects([o.box for o in fr.objects], [o.type for o in fr.objects], dets)
        for o, m in zip(fr.objects, ms):
            if o.type == "Pedestrian" and o.occluded == 0 and o.distance <= 25.0:
                total += 1
                found += m.detection is not None
        used = [p for m in ms for p in m.parts]
        assert len(used) == len(set(used))
    assert total >= 2 and found / total >= 0.8


@needs
def test_large_people_are_not_split_into_fragments(fastestdet):
    img = cv2.imread(str(STREET))
    whole = [d for d in fastestdet.detect(img) if d.class_name == "person" and d.score >= 0.7]
    assert len(whole) == 4  # the image's four people (model README: 0.78-0.90)
    tiled = [d for d in TiledDetector(fastestdet, tile_px=256).detect(img) if d.class_name == "person"]
    ms = match_objects([d.box for d in whole], ["Pedestrian"] * 4, tiled)
    assert all(m.detection is not None for m in ms)
    # no fragment of a person from a tile: no other box lies mostly inside one of the four
    matched = {id(m.detection) for m in ms}
    for d in tiled:
        if id(d) in matched:
            continue
        for w in whole:
            ix = max(0.0, min(d.box.x2, w.box.x2) - max(d.box.x1, w.box.x1))
            iy = max(0.0, min(d.box.y2, w.box.y2) - max(d.box.y1, w.box.y1))
            assert ix * iy < 0.8 * d.box.area, (d.box, w.box)


def _small_people(img: np.ndarray, people: list[Box], bg: np.ndarray, heights: list[int]) -> tuple[np.ndarray, list[Box]]:
    """The street photo's people, shrunk to `heights` px, pasted into a KITTI frame: real pixels, known boxes."""
    out, boxes = bg.copy(), []
    xs = np.linspace(80, bg.shape[1] - 120, len(heights))
    for k, (h, x) in enumerate(zip(heights, xs)):
        b = people[k % len(people)]
        crop = img[int(b.y1):int(b.y2), int(b.x1):int(b.x2)]
        c = cv2.resize(crop, (max(2, int(crop.shape[1] * h / crop.shape[0])), h), interpolation=cv2.INTER_AREA)
        y = int(0.62 * bg.shape[0]) - h
        out[y:y + h, int(x):int(x) + c.shape[1]] = c
        boxes.append(Box(int(x), y, int(x) + c.shape[1], y + h))
    return out, boxes


@needs
@pytest.mark.skipif(not YOLOX.is_file(), reason=f"YOLOX-nano not found at {YOLOX}")
def test_tiles_find_more_small_people_than_the_whole_frame(fastestdet):
    # YOLOX letterboxes a 1242x375 frame into 416x416 (a third of its size): small people vanish;
    # FastestDet stretches it and keeps their height, so it finds most of them either way
    from neo_flight.perception.yolo import OnnxYoloDetector

    img = cv2.imread(str(STREET))
    people = [d.box for d in fastestdet.detect(img) if d.class_name == "person" and d.score >= 0.7]
    yolox = OnnxYoloDetector(YOLOX)
    tiled = TiledDetector(yolox, tile_px=416)
    counts = {"whole": 0, "tiled": 0}
    for f in ("000001", "000004", "000007"):
        bg = cv2.imread(str(KITTI / "image_2" / f"{f}.png"))
        scene, boxes = _small_people(img, people, bg, [40, 50, 60, 70, 80])
        for name, det in (("whole", yolox), ("tiled", tiled)):
            ms = match_objects(boxes, ["Pedestrian"] * len(boxes), det.detect(scene))
            counts[name] += sum(m.detection is not None for m in ms)
    assert counts["tiled"] >= 2 * max(counts["whole"], 1), counts  # measured here: 0/15 whole, 9/15 tiled


class _Counting:
    """The real detector, counting its calls (one per whole frame or tile)."""

    def __init__(self, det) -> None:
        self.det, self.calls = det, 0

    def __getattr__(self, name):
        return getattr(self.__dict__["det"], name)

    def detect(self, image):
        self.calls += 1
        return self.det.detect(image)


@needs
def test_tiles_spread_over_their_interval_whole_frame_every_frame(fastestdet):
    img = cv2.imread(str(STREET))
    n_tiles = len(tile_grid(img.shape[1], img.shape[0], 256, 0.25))
    counting = _Counting(fastestdet)
    tiled = TiledDetector(counting, tile_px=256, interval_s=0.2)
    per_frame = []
    for i in range(13):  # 30 frames/s: a 0.2 s interval spans 6 frames
        before = counting.calls
        tiled.detect(Frame(img, i / 30.0, i))
        per_frame.append(counting.calls - before - 1)  # the whole frame runs every frame
        assert per_frame[-1] == tiled.tiles_last and tiled.last_timings["inference"] > 0
    assert per_frame[0] == n_tiles  # the first frame fills every tile
    # then each tile once per 0.2 s, in even shares: no frame pays for the whole grid
    assert sum(per_frame[1:7]) == n_tiles and sum(per_frame[7:13]) == n_tiles
    assert max(per_frame[1:]) <= -(-n_tiles // 6)
    assert TiledDetector(fastestdet, tile_px=256).detect(img)  # a bare image: every tile, every call
    # frames slower than 10 Hz earn no more tiles than a 10 Hz frame: a slow CPU slows the tiles, not the VIP
    slow = TiledDetector(fastestdet, tile_px=256, interval_s=0.2)
    runs = []
    for i in range(6):
        slow.detect(Frame(img, i * 0.5, i))
        runs.append(slow.tiles_last)
    assert runs[0] == n_tiles and all(r <= -(-n_tiles // 2) for r in runs[1:]) and sum(runs[1:]) >= 2 * n_tiles


@needs
def test_kept_tile_detections_fill_in_and_never_replace_fresh_ones(fastestdet):
    img = cv2.imread(str(STREET))
    every = TiledDetector(fastestdet, tile_px=256)
    spread = TiledDetector(fastestdet, tile_px=256, interval_s=1.0)
    key = lambda ds: sorted((d.class_name, round(d.box.x1, 3), round(d.box.y1, 3), round(d.score, 6)) for d in ds)
    first = spread.detect(Frame(img, 0.0, 0))
    assert key(first) == key(every.detect(Frame(img, 0.0, 0)))  # a full pass merges as running every tile
    # the next frame runs few tiles; the others' detections are kept, so the same image gives the same
    # objects (where the whole frame also finds one, its fresh box is the one given)
    nxt = spread.detect(Frame(img, 1 / 30.0, 1))
    assert 0 <= spread.tiles_last < len(tile_grid(img.shape[1], img.shape[0], 256, 0.25))
    assert len(nxt) == len(first)
    for d in first:
        assert max(e.box.iou(d.box) for e in nxt if e.class_name == d.class_name) >= 0.5
    # a changed scene: the whole frame's fresh boxes win over the kept boxes of the same objects
    shifted = np.roll(img, 12, axis=1)
    whole = [d for d in fastestdet.detect(shifted) if d.class_name == "person" and d.score >= 0.7]
    out = spread.detect(Frame(shifted, 2 / 30.0, 2))
    for w in whole:
        best = max((d for d in out if d.class_name == "person"), key=lambda d: d.box.iou(w.box))
        assert best.box.iou(w.box) > 0.9
    # going back in time (a replay) or a new frame size starts afresh with every tile
    spread.detect(Frame(img, 0.0, 3))
    assert spread.tiles_last == len(tile_grid(img.shape[1], img.shape[0], 256, 0.25))
    small = cv2.resize(img, (400, 300))
    spread.detect(Frame(small, 0.1, 4))
    assert spread.tiles_last == len(tile_grid(400, 300, 256, 0.25)) == 4
