"""VestDetector on rendered frames: sizes, edge crops, brightness, clutter, no false vest."""
from __future__ import annotations

import numpy as np
import pytest

from neo_flight.config import VestConfig
from neo_flight.perception.vest import VEST_CLASS, VestDetector, hsv_ranges_from_pixels
from neo_flight.types import Box, Frame

YELLOW = (40, 255, 220)   # BGR fluorescent yellow-green
ORANGE = (0, 120, 255)    # BGR safety orange


def background(w: int = 1280, h: int = 720, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[: h // 2] = (170, 150, 130)   # sky-ish
    img[h // 2:] = (90, 95, 100)      # pavement
    noise = rng.normal(0, 8, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def draw_vest(img: np.ndarray, x: int, y: int, h: int, colour=YELLOW) -> Box:
    """A vest h px tall (width 0.8 h) with two grey reflective stripes; returns its visible box."""
    w = int(round(0.8 * h))
    H, W = img.shape[:2]
    x1, y1, x2, y2 = max(0, x), max(0, y), min(W, x + w), min(H, y + h)
    img[y1:y2, x1:x2] = colour
    for f in (0.45, 0.7):  # reflective stripes, ~6% of the height each
        s1, s2 = y + int(f * h), y + int((f + 0.06) * h)
        img[max(0, s1):max(0, min(H, s2)), x1:x2] = (200, 200, 200)
    return Box(x1, y1, x2, y2)


def draw_clutter(img: np.ndarray) -> None:
    h, w = img.shape[:2]
    img[h - 60:h - 52, 100:900] = YELLOW                   # lane line: far too flat
    for k in range(12):                                    # small specks
        cx, cy = 80 + 97 * k, 330 + (k % 3) * 20
        img[cy:cy + 3, cx:cx + 3] = ORANGE
    # A traffic cone: a tapered orange triangle.
    base_y, tip_y, cx = 690, 520, 1150
    for yy in range(tip_y, base_y):
        half = int((yy - tip_y) * 0.35)
        img[yy, cx - half:cx + half + 1] = ORANGE
    img[200:205, 700:1100] = ORANGE                        # thin horizontal sign band


def brighten(img: np.ndarray, f: float) -> np.ndarray:
    return np.clip(img.astype(np.float32) * f, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("h", [40, 90, 200, 420])
@pytest.mark.parametrize("colour", [YELLOW, ORANGE])
def test_vest_found_at_several_sizes(h, colour):
    img = background()
    truth = draw_vest(img, 500, 150, h, colour)
    dets = VestDetector().detect(Frame(img, 0.0, 0))
    assert dets and dets[0].is_vip and dets[0].class_name == VEST_CLASS
    assert dets[0].box.iou(truth) >= 0.8


@pytest.mark.parametrize("x,y", [(-60, 200), (1180, 200), (500, 560)])
def test_vest_cropped_at_frame_edge(x, y):
    img = background()
    truth = draw_vest(img, x, y, 220)
    dets = VestDetector().detect(img)
    assert dets and dets[0].box.iou(truth) >= 0.75
    assert dets[0].box.touches_edge(1280, 720, margin=2.0)


@pytest.mark.parametrize("factor", [0.6, 0.8, 1.3])
def test_vest_under_brightness_changes(factor):
    img = background()
    truth = draw_vest(img, 300, 100, 180)
    dets = VestDetector().detect(brighten(img, factor))
    assert dets and dets[0].box.iou(truth) >= 0.8


def test_vest_ranked_first_among_clutter_and_no_false_vest():
    img = background(seed=1)
    draw_clutter(img)
    assert VestDetector().detect(img) == []
    assert VestDetector().detect(background(seed=2)) == []
    truth = draw_vest(img, 420, 180, 160)
    dets = VestDetector().detect(img)
    assert len(dets) == 1 and dets[0].box.iou(truth) >= 0.8


def test_two_vests_both_reported_ranked():
    img = background()
    a = draw_vest(img, 200, 200, 200)
    b = draw_vest(img, 900, 250, 120, ORANGE)
    dets = VestDetector().detect(img)
    assert len(dets) == 2
    assert max(d.box.iou(a) for d in dets) > 0.8 and max(d.box.iou(b) for d in dets) > 0.8
    assert dets[0].score >= dets[1].score


def test_tuned_ranges_find_an_unusual_vest_colour():
    # A pink vest: the default thresholds miss it; ranges tuned from a sample frame find it.
    pink = (180, 60, 255)
    img = background()
    truth = draw_vest(img, 400, 200, 200, pink)
    assert VestDetector().detect(img) == []
    crop = img[int(truth.y1):int(truth.y2), int(truth.x1):int(truth.x2)].reshape(-1, 3)
    cfg = VestConfig(hsv_ranges=hsv_ranges_from_pixels(crop))
    other = background(seed=5)
    truth2 = draw_vest(other, 700, 100, 150, pink)
    dets = VestDetector(cfg).detect(other)
    assert dets and dets[0].box.iou(truth2) >= 0.8
