"""An obstacle's lateral extent from its own depth pixels (neo_flight/estimation/lateral_extent.py).

The scenes are built from the pinhole model alone: a car's side as a vertical plane at a known lateral
offset, seen from behind, its pixels at their true depths; the background far behind it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from neo_flight.estimation.lateral_extent import pixel_lateral_span
from neo_flight.types import Box
from safety.zone_evidence import nearest_lateral

W, H, FX, CX = 320, 240, 180.0, 160.0


def _parked_car(side_m: float = -2.0, near_m: float = 4.0, far_m: float = 8.5, width_m: float = 1.8):
    """Depth map (m) of a car left of the path: rear face at near_m from side_m - width_m to side_m, its side
    facing the path at lateral side_m from near_m to far_m; background at 40 m. Returns (depth, box)."""
    depth = np.full((H, W), 40.0)
    cols = (np.arange(W) + 0.5 - CX) / FX  # x / z of each column
    rear = (cols * near_m >= side_m - width_m) & (cols * near_m <= side_m)
    side = (cols < 0) & (side_m / np.where(cols < 0, cols, -1.0) >= near_m) & (side_m / np.where(cols < 0, cols, -1.0) <= far_m)
    top, bottom = 60, 200
    depth[top:bottom, rear] = near_m
    z_side = side_m / cols[side]
    depth[top:bottom, side] = np.minimum(depth[top:bottom, side], z_side[None, :])
    used = np.flatnonzero(rear | side)
    return depth, Box(float(used.min()), float(top), float(used.max() + 1), float(bottom))


def test_a_parked_cars_side_is_placed_where_it_is_not_at_its_near_depth():
    depth, box = _parked_car(side_m=-2.0)
    lo, hi = pixel_lateral_span(depth, box, 1.0, 0.0, px_per_map_px=1.0, cx=CX, fx=FX)
    assert hi == pytest.approx(-2.0, abs=0.1)  # the side facing the path
    assert lo < -3.2  # the rear face's outer corner (-3.8 m), read inwards by the percentile
    at_near_depth = 4.0 * (box.x2 - CX) / FX
    assert at_near_depth > -1.2  # the box edge at the near depth: the car's front corner, half-way to the path
    assert nearest_lateral((lo, hi), -2.9, 0.0, at_edge_depth=True) == pytest.approx(hi)


def test_a_frontal_object_keeps_its_box_edges():
    depth = np.full((H, W), 30.0)
    depth[80:200, 200:260] = 5.0
    box = Box(200.0, 80.0, 260.0, 200.0)
    lo, hi = pixel_lateral_span(depth, box, 1.0, 0.0, px_per_map_px=1.0, cx=CX, fx=FX)
    width = 5.0 * 60 / FX
    # each edge read 5 % of the object's width inwards (the percentile), never more
    assert 0.0 <= lo - 5.0 * (200 - CX) / FX <= 0.05 * width + 5.0 / FX
    assert 0.0 <= 5.0 * (260 - CX) / FX - hi <= 0.05 * width + 5.0 / FX


def test_scores_map_through_the_calibration_and_map_scale():
    depth, box = _parked_car(side_m=-2.0)
    scores = (depth - 0.5) / 2.0  # depth = 2 * score + 0.5
    half = scores[:, ::2]  # a map at half the frame's width
    mbox = Box(box.x1 / 2, box.y1, box.x2 / 2, box.y2)
    lo, hi = pixel_lateral_span(half, mbox, 2.0, 0.5, px_per_map_px=2.0, cx=CX, fx=FX)
    assert hi == pytest.approx(-2.0, abs=0.15)


def test_background_never_pulls_an_edge_towards_the_path():
    depth, box = _parked_car(side_m=-2.0)
    wide = Box(box.x1, box.y1, min(W, box.x2 + 30), box.y2)  # a box too wide on the path's side: background
    lo, hi = pixel_lateral_span(depth, wide, 1.0, 0.0, px_per_map_px=1.0, cx=CX, fx=FX)
    assert hi <= -1.9 or hi > 0  # background beyond the car reads further out, or across the axis, never nearer


@pytest.mark.parametrize("bad", ["nan", "outside", "negative", "tiny"])
def test_unreadable_boxes_give_none(bad):
    depth, box = _parked_car()
    m, s = 1.0, 0.0
    if bad == "nan":
        depth[int(box.y1) + 1, int(box.x1) + 1] = math.nan
    elif bad == "outside":
        box = Box(W + 10.0, 0.0, W + 50.0, 10.0)
    elif bad == "negative":
        m, s = 1.0, -100.0
    else:
        box = Box(10.0, 10.0, 10.5, 10.5)
    assert pixel_lateral_span(depth, box, m, s, px_per_map_px=1.0, cx=CX, fx=FX) is None


def test_a_stride_reads_the_same_side():
    depth, box = _parked_car(side_m=-2.0)
    full = pixel_lateral_span(depth, box, 1.0, 0.0, px_per_map_px=1.0, cx=CX, fx=FX)
    strided = pixel_lateral_span(depth, box, 1.0, 0.0, px_per_map_px=1.0, cx=CX, fx=FX, stride=2)
    assert strided[1] == pytest.approx(full[1], abs=0.05)
