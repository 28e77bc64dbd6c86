"""The pipeline's fast paths give what the plain computations they replace give (issue 15's 3 ms overhead).

Each test runs the fast path and the straightforward computation side by side on many inputs and
compares them: 16-bit connected-component labels, YOLOX's objectness pre-filter, the NHWC
preprocessing's uint8 channel swap, the vest detector's counts and masked means, and the 16-bit
Laplacian of the blur check.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from neo_flight.perception.depth_kinds import NhwcPreprocess
from neo_flight.perception.vest import VestDetector, _components, _merge_stripes
from neo_flight.perception.yolo import _yolox_grid, decode_yolox
from neo_flight.pipeline_reliability import is_blurred
from neo_flight.types import Box, Frame

YELLOW = (40, 255, 220)
ORANGE = (0, 120, 255)


def _masks(seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        h, w = int(rng.integers(2, 420)), int(rng.integers(2, 700))
        m = (rng.random((h, w)) < rng.uniform(0.01, 0.7)).astype(np.uint8) * 255
        if k % 3 == 1:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        elif k % 3 == 2:
            m = cv2.dilate(m, np.ones((1, 7), np.uint8))
        out.append(m)
    return out


def test_16_bit_components_equal_opencvs_32_bit_labels_and_stats():
    for m in _masks(0, 40) + [np.zeros((360, 640), np.uint8), np.full((360, 640), 255, np.uint8)]:
        labels, stats = _components(m)
        assert labels.dtype == np.uint16
        _, ref_labels, ref_stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8, ltype=cv2.CV_32S)
        np.testing.assert_array_equal(labels, ref_labels)
        np.testing.assert_array_equal(stats, ref_stats)


def test_components_fall_back_to_32_bit_where_16_bit_labels_could_overflow():
    # isolated pixels on a 2-pixel grid: the most 8-connected blobs a mask can hold (here 67,600 > 65,535)
    m = np.zeros((520, 520), np.uint8)
    m[::2, ::2] = 255
    labels, stats = _components(m)
    assert labels.dtype == np.int32 and len(stats) == 260 * 260 + 1


def _reference_yolox(out: np.ndarray, conf: float, grid: tuple[np.ndarray, np.ndarray]):
    """YOLOX decoding over every row, as written before the pre-filter."""
    pred = out[0]
    cls = pred[:, 5:]
    best = cls.argmax(axis=1)
    score = pred[:, 4] * cls[np.arange(len(best)), best]
    keep = np.flatnonzero(score >= conf)
    p = pred[keep]
    cxy = (p[:, 0:2] + grid[0][keep]) * grid[1][keep][:, None]
    wh = np.exp(p[:, 2:4]) * grid[1][keep][:, None]
    return np.column_stack([cxy - 0.5 * wh, cxy + 0.5 * wh]), score[keep], best[keep]


@pytest.mark.parametrize("conf", [0.0, 0.1, 0.25, 0.6])
def test_yolox_objectness_prefilter_decodes_the_same_boxes(conf):
    rng = np.random.default_rng(1)
    grid = _yolox_grid(416, 416)
    for k in range(20):
        out = (rng.random((1, 3549, 85)) ** rng.uniform(1.0, 8.0)).astype(np.float32)  # sigmoid-range scores
        out[0, :, :4] = rng.normal(0.0, 1.0, (3549, 4))
        for a, b in zip(decode_yolox(out, conf, grid), _reference_yolox(out, conf, grid)):
            np.testing.assert_array_equal(a, b)


def test_nhwc_preprocess_equals_the_float_rgb_over_255_of_the_resized_frame():
    rng = np.random.default_rng(2)
    pre = NhwcPreprocess()
    for w, h in [(1280, 720), (1242, 375), (448, 256), (333, 211)]:
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        blob = pre(img).copy()
        tw, th = pre.size_for(w, h)
        resized = img if (w, h) == (tw, th) else cv2.resize(img, (tw, th), interpolation=cv2.INTER_LINEAR)
        ref = resized[:, :, ::-1].astype(np.float32) * np.float32(1.0 / 255.0)
        np.testing.assert_array_equal(blob[0], ref)
    crop = rng.integers(0, 256, (300, 600, 3), dtype=np.uint8)[:, 50:498]  # a non-contiguous view
    fixed = NhwcPreprocess(fixed=(448, 256))
    np.testing.assert_array_equal(fixed(crop)[0], cv2.resize(crop, (448, 256))[:, :, ::-1].astype(np.float32)
                                  * np.float32(1.0 / 255.0))


def _scene(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal(110, 25, (720, 1280, 3)), 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(1, 5))):  # vests with reflective stripes, some at the edges
        h = int(rng.integers(30, 400))
        x, y, w = int(rng.integers(-40, 1240)), int(rng.integers(-40, 680)), int(0.8 * h)
        x1, y1, x2, y2 = max(0, x), max(0, y), min(1280, x + w), min(720, y + h)
        if x2 - x1 < 2 or y2 - y1 < 2:
            continue
        img[y1:y2, x1:x2] = YELLOW if rng.random() < 0.5 else ORANGE
        for f in (0.45, 0.7):
            img[max(0, y + int(f * h)):max(0, min(720, y + int((f + 0.06) * h))), x1:x2] = (200, 200, 200)
    for _ in range(int(rng.integers(50, 300))):  # coloured clutter of every size
        x, y = int(rng.integers(0, 1280)), int(rng.integers(0, 720))
        img[y:y + int(rng.integers(1, 30)), x:x + int(rng.integers(1, 30))] = YELLOW if rng.random() < 0.5 else ORANGE
    return img


def _reference_vest_scores(det: VestDetector, image: np.ndarray) -> list[tuple[tuple[float, ...], float]]:
    """The vest detector's candidate boxes and scores with bool means and boolean-indexed means."""
    c = det.config
    H, W = image.shape[:2]
    mask, hsv, s = det.mask(image)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    min_area = c.min_area_px * s * s
    mh, mw = mask.shape
    big = np.flatnonzero(stats[:, 4] >= 0.25 * min_area)
    groups = _merge_stripes([(int(st[0]), int(st[1]), int(st[2]), int(st[3]), int(st[4]), [int(i)])
                             for i, st in zip(big, stats[big].tolist()) if i > 0])
    out = []
    for x, y, w, h, area, ids in groups:
        if area < min_area or min(w, h) < max(2.0, c.min_side_px * s) or area / float(w * h) < c.min_fill:
            continue
        at_edge = x <= 0 or y <= 0 or x + w >= mw or y + h >= mh
        lo, hi = (c.aspect_min / 3.0, c.aspect_max * 3.0) if at_edge else (c.aspect_min, c.aspect_max)
        if not lo <= h / float(w) <= hi:
            continue
        region = np.isin(labels[y:y + h, x:x + w], ids)
        third = max(1, h // 3)
        top, bottom = float(region[:third].mean()), float(region[-third:].mean())
        if min(top, bottom) < c.min_taper * max(top, bottom):
            continue
        sat = float(hsv[y:y + h, x:x + w, 1][region].mean()) / 255.0
        size = min(1.0, math.sqrt(area / max(min_area, 1.0)) / 4.0)
        score = area / float(w * h) * (0.5 + 0.5 * sat) * (0.5 + 0.5 * size)
        out.append(((x / s, y / s, min(W, (x + w) / s), min(H, (y + h) / s)), score))
    out.sort(key=lambda t: -t[1])
    return out[: c.max_candidates]


def test_vest_detections_equal_the_plain_computation():
    det = VestDetector()
    found = 0
    for seed in range(12):
        img = _scene(seed)
        got = det.detect(Frame(img, 0.0, seed))
        ref = _reference_vest_scores(det, img)
        assert [d.box.as_tuple() for d in got] == [b for b, _ in ref]
        for d, (_, score) in zip(got, ref):
            assert d.score == pytest.approx(score, rel=1e-12, abs=0.0)  # cv2.mean: sum * (1/n), a last-bit difference
        found += len(got)
    assert found >= 12


def test_blur_check_uses_the_exact_laplacian_variance():
    rng = np.random.default_rng(3)
    for k in range(12):
        h, w = int(rng.integers(3, 700)), int(rng.integers(3, 900))
        img = (rng.integers(0, 256, (h, w, 3)) if k % 3 else ((np.indices((h, w)).sum(0) % 2) * 255)[..., None]
               .repeat(3, 2)).astype(np.uint8)
        if k % 3 == 2:
            img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(1, 8)))
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        var = float(np.var(cv2.Laplacian(grey, cv2.CV_64F)))
        box = Box(0.0, 0.0, float(w), float(h))
        for thr in (var * (1 - 1e-9), var * (1 + 1e-9)):
            assert is_blurred(Frame(img, 0.0, 0), box, thr) == (var < thr)
