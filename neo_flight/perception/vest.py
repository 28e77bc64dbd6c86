"""The VIP's high-visibility vest found by colour: no weights, so the stack runs on a fresh machine.

HSV thresholds (fluorescent yellow and orange by default) -> morphology (open removes specks, a
tall close bridges the vest's horizontal reflective stripes) -> every connected blob that passes
the area, fill and aspect checks, ranked by a score, not just the largest.

Tuning: `neo-flight tune-vest IMAGE --box x1,y1,x2,y2 --out vest.yaml` reads the vest's pixels in a
sample frame and writes ranges around their hue/saturation/value percentiles.
"""
from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from neo_flight.config import VestConfig
from neo_flight.perception.letterbox import as_bgr_image
from neo_flight.perception.resize_cache import shared_resize
from neo_flight.types import Box, Detection

__all__ = ["VestDetector", "VEST_CLASS", "hsv_ranges_from_pixels"]

#: class_name of every vest detection (is_vip=True).
VEST_CLASS = "vip_vest"


class VestDetector:
    """`detect(frame) -> list[Detection]`: vest candidates, best first, in frame pixels."""

    def __init__(self, config: VestConfig | None = None) -> None:
        self.config = config or VestConfig()
        c = self.config
        self._ranges = [(np.array(r[:3], np.uint8), np.array(r[3:], np.uint8)) for r in c.hsv_ranges]

    def _scale(self, w: int) -> float:
        return min(1.0, self.config.max_width_px / float(w))

    def mask(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(cleaned mask, HSV image, scale) at the processing scale."""
        c = self.config
        s = self._scale(image.shape[1])
        small = image if s == 1.0 else shared_resize(image, (max(1, round(image.shape[1] * s)),
                                                              max(1, round(image.shape[0] * s))))
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        mask = None
        for lo, hi in self._ranges:
            m = cv2.inRange(hsv, lo, hi)
            mask = m if mask is None else cv2.bitwise_or(mask, m, dst=mask)
        if mask is None:
            mask = np.zeros(hsv.shape[:2], np.uint8)
        k = max(1, int(round(c.morph_kernel_px * s))) | 1  # odd: an even kernel shifts the mask
        if k > 1:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
            # Tall closing kernel: bridges horizontal reflective stripes without merging side-by-side clutter.
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (k, 3 * k)))
        return mask, hsv, s

    def detect(self, frame: Any) -> list[Detection]:
        image = as_bgr_image(frame)
        c = self.config
        H, W = image.shape[:2]
        mask, hsv, s = self.mask(image)
        labels, stats = _components(mask)
        min_area = c.min_area_px * s * s
        mh, mw = mask.shape
        big = np.flatnonzero(stats[:, 4] >= 0.25 * min_area)
        big = big[big > 0]  # label 0 is the background
        groups = _merge_stripes([(x, y, w, h, a, [i]) for i, (x, y, w, h, a) in zip(big.tolist(), stats[big].tolist())])
        out: list[tuple[float, Detection]] = []
        for x, y, w, h, area, ids in groups:
            if area < min_area or min(w, h) < max(2.0, c.min_side_px * s):
                continue
            fill = area / float(w * h)
            if fill < c.min_fill:
                continue
            aspect = h / float(w)
            at_edge = x <= 0 or y <= 0 or x + w >= mw or y + h >= mh
            # A vest cut by the frame edge keeps its colour but not its shape: widen the aspect window.
            lo, hi = (c.aspect_min / 3.0, c.aspect_max * 3.0) if at_edge else (c.aspect_min, c.aspect_max)
            if not lo <= aspect <= hi:
                continue
            sub = labels[y:y + h, x:x + w]
            region = sub == ids[0] if len(ids) == 1 else np.isin(sub, ids)
            third = max(1, h // 3)
            # fractions of the blob's pixels in its top and bottom thirds (counts: cheaper than bool means)
            top = np.count_nonzero(region[:third]) / float(third * w)
            bottom = np.count_nonzero(region[-third:]) / float(third * w)
            if min(top, bottom) < c.min_taper * max(top, bottom):
                continue  # tapered like a traffic cone, not a torso
            # mean saturation over the blob's pixels, in C (a uint8 view of the bool region is the mask)
            sat = cv2.mean(hsv[y:y + h, x:x + w], mask=region.view(np.uint8))[1] / 255.0
            # Score in [0, 1]: compact, saturated, and not tiny.
            size = min(1.0, math.sqrt(area / max(min_area, 1.0)) / 4.0)
            score = fill * (0.5 + 0.5 * sat) * (0.5 + 0.5 * size)
            box = Box(x / s, y / s, min(W, (x + w) / s), min(H, (y + h) / s))
            out.append((score, Detection(box, VEST_CLASS, float(score), is_vip=True)))
        out.sort(key=lambda t: -t[0])
        return [d for _, d in out[: c.max_candidates]]


def _components(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels, stats) of the mask's 8-connected components, as `cv2.connectedComponentsWithStats`."""
    h, w = mask.shape
    # 16-bit labels give the same labels and stats about 3x faster (0.43 vs 1.4 ms at 640x360). Two
    # 8-connected components never touch, so there are at most ceil(h/2) * ceil(w/2) of them.
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
    return labels, stats


def _stripe_pairs(b: np.ndarray, i: int | None = None) -> np.ndarray:
    """Whether blob pairs (rows x, y, w, h) stack with a small gap; all pairs, or row i against all."""
    a = b if i is None else b[i:i + 1]
    ax1, ay1, ax2, ay2 = (a[:, k][:, None] for k in range(4))
    bx1, by1, bx2, by2 = (b[:, k][None, :] for k in range(4))
    ox = np.minimum(ax2, bx2) - np.maximum(ax1, bx1)
    ux = np.maximum(ax2, bx2) - np.minimum(ax1, bx1)
    gap = np.maximum(ay1, by1) - np.minimum(ay2, by2)
    return (ox >= 0.7 * ux) & (gap <= 0.35 * np.maximum(ay2 - ay1, by2 - by1))


def _merge_stripes(blobs: list[tuple[int, int, int, int, int, list[int]]]
                   ) -> list[tuple[int, int, int, int, int, list[int]]]:
    """Join blobs stacked above each other with a small gap: a vest cut by its reflective stripes.

    Repeatedly merges the first pair (in list order) that stacks, as a plain double loop would,
    with the pair test vectorised: a street scene holds hundreds of small coloured blobs.
    """
    n = len(blobs)
    if n < 2:
        return list(blobs)
    box = np.array([[x, y, x + w, y + h] for x, y, w, h, _, _ in blobs], np.float64)
    area = [int(bl[4]) for bl in blobs]
    ids = [list(bl[5]) for bl in blobs]
    alive = np.ones(n, bool)
    pairs = np.triu(_stripe_pairs(box), 1)
    while True:
        hits = np.flatnonzero(pairs)
        if hits.size == 0:
            break
        i, j = divmod(int(hits[0]), n)
        box[i, :2] = np.minimum(box[i, :2], box[j, :2])
        box[i, 2:] = np.maximum(box[i, 2:], box[j, 2:])
        area[i] += area[j]
        ids[i] += ids[j]
        alive[j] = False
        pairs[j, :] = False
        pairs[:, j] = False
        row = _stripe_pairs(box, i)[0] & alive
        row[i] = False
        pairs[i, :] = row & (np.arange(n) > i)
        pairs[:, i] = row & (np.arange(n) < i)
    rows = box.astype(np.int64).tolist()  # integer pixel edges: python ints without per-element numpy indexing
    return [(x1, y1, x2 - x1, y2 - y1, area[k], ids[k])
            for k, (x1, y1, x2, y2) in enumerate(rows) if alive[k]]


def hsv_ranges_from_pixels(bgr_pixels: np.ndarray, *, hue_margin: int = 4, low_pct: float = 5.0,
                           sat_floor: int = 60, val_floor: int = 60) -> list[list[int]]:
    """An HSV range [h_lo, s_lo, v_lo, h_hi, s_hi, v_hi] around sample vest pixels (Nx3 BGR uint8).

    Hue: the 5th..95th percentile widened by `hue_margin`; saturation/value: from the low
    percentile (minus a margin for darker light) up to 255. Hues that wrap past 179 (reds) give two
    ranges.
    """
    px = np.asarray(bgr_pixels, np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(px, cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(float)
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    # Keep only saturated pixels: the reflective stripes and shadows are not the vest's colour.
    colourful = s >= max(sat_floor, np.percentile(s, 25) * 0.8)
    if colourful.sum() >= 10:
        h, s, v = h[colourful], s[colourful], v[colourful]
    h_lo = int(np.floor(np.percentile(h, low_pct))) - hue_margin
    h_hi = int(np.ceil(np.percentile(h, 100 - low_pct))) + hue_margin
    s_lo = int(max(sat_floor, np.percentile(s, low_pct) * 0.8))
    v_lo = int(max(val_floor, np.percentile(v, low_pct) * 0.6))
    if h_lo < 0:
        return [[0, s_lo, v_lo, h_hi, 255, 255], [180 + h_lo, s_lo, v_lo, 179, 255, 255]]
    if h_hi > 179:
        return [[h_lo, s_lo, v_lo, 179, 255, 255], [0, s_lo, v_lo, h_hi - 180, 255, 255]]
    return [[h_lo, s_lo, v_lo, h_hi, 255, 255]]
