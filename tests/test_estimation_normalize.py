"""Depth-score normalizations (paper §4.2) on synthetic maps."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from neo_flight.errors import EstimationError, InvalidInputError
from neo_flight.estimation import NORMALIZATIONS, normalize_score
from neo_flight.types import Box, DepthMap

NEAR, FAR = 2.0, 10.0


def lt_reference(values: np.ndarray, percentile: float) -> float:
    """Mean of the values at or below numpy's p-th percentile (full sort inside np.percentile)."""
    v = values.ravel().astype(np.float64)
    thr = np.percentile(v, percentile, method="lower")
    return float(v[v <= thr].mean())


def bicycle_map() -> tuple[np.ndarray, Box]:
    """A ring-shaped near object (like a bicycle frame) whose box centre falls on far background."""
    d = np.full((320, 1024), FAR, np.float32)
    box = Box(400, 100, 500, 200)  # 100 x 100 px
    d[100:200, 400:500] = NEAR
    d[130:170, 430:470] = FAR  # the hole around the centre is background
    return d, box


def test_lt_picks_the_near_object_and_center_fails_on_background():
    d, box = bicycle_map()
    assert normalize_score(d, box, "lt") == pytest.approx(NEAR)
    assert normalize_score(d, box, "center") == pytest.approx(FAR)
    # 40 px disc inscribed at the centre sits entirely on the hole
    assert normalize_score(d, box, "disc") == pytest.approx(FAR)
    # quadrant centres (425, 125), ... fall on the object, the centre on background
    assert normalize_score(d, box, "five_point_uniform") == pytest.approx((FAR + 4 * NEAR) / 5)
    assert normalize_score(d, box, "five_point_center_weighted") == pytest.approx(0.5 * FAR + 0.5 * NEAR)
    region = d[100:200, 400:500].astype(np.float64)
    assert normalize_score(d, box, "mean") == pytest.approx(region.mean())
    assert normalize_score(d, box, "median") == pytest.approx(np.median(region))


def test_every_normalization_agrees_on_a_uniform_object():
    d = np.full((320, 1024), FAR, np.float32)
    d[50:250, 300:500] = NEAR
    box = Box(300, 50, 500, 250)
    for method in NORMALIZATIONS:
        assert normalize_score(d, box, method) == pytest.approx(NEAR), method


def test_ring_reads_the_rim_of_the_disc():
    yy, xx = np.mgrid[0:320, 0:1024]
    cx, cy = 500.0, 150.0
    dist = np.hypot(xx + 0.5 - cx, yy + 0.5 - cy)
    d = np.where(dist > 18.0, 5.0, 1.0).astype(np.float32)  # rim (18, 20] px is 5, inside is 1
    box = Box(cx - 50, cy - 50, cx + 50, cy + 50)
    assert normalize_score(d, box, "ring", disc_diameter_px=40, ring_width_px=2.0) == pytest.approx(5.0)
    inside = dist <= 20.0
    assert normalize_score(d, box, "disc", disc_diameter_px=40) == pytest.approx(d[inside].mean(dtype=np.float64))


def test_lt_only_touches_the_box():
    d = np.full((320, 1024), np.nan, np.float32)
    d[100:150, 200:260] = np.arange(50 * 60, dtype=np.float32).reshape(50, 60)
    box = Box(200, 100, 260, 150)
    assert normalize_score(d, box, "lt") == pytest.approx(lt_reference(d[100:150, 200:260], 10.0))
    for method in NORMALIZATIONS:
        normalize_score(d, box, method)  # NaN outside the box never matters


def test_box_is_clipped_to_the_map():
    rng = np.random.default_rng(1)
    d = rng.random((100, 200)).astype(np.float32)
    assert normalize_score(d, Box(-50, -20, 30, 40), "lt") == pytest.approx(lt_reference(d[0:40, 0:30], 10.0))
    assert normalize_score(d, Box(180, 90, 260, 130), "mean") == pytest.approx(d[90:, 180:].mean(dtype=np.float64))


def test_depthmap_is_accepted():
    d = np.full((320, 1024), 3.0, np.float32)
    dm = DepthMap(d, 1.0 / d, 960, 720)
    assert normalize_score(dm, dm.to_map(Box(100, 100, 200, 300)), "lt") == pytest.approx(3.0)


@pytest.mark.parametrize("method", NORMALIZATIONS)
def test_bad_regions_raise(method):
    d = np.ones((50, 50), np.float32)
    with pytest.raises(EstimationError):
        normalize_score(d, Box(60, 60, 80, 80), method)  # outside the map
    bad = d.copy()
    bad[:, :] = np.nan
    with pytest.raises(EstimationError):
        normalize_score(bad, Box(10, 10, 30, 30), method)
    with pytest.raises(EstimationError):
        normalize_score(d, (10, 10, 10, 30), method)  # empty box


def test_bad_arguments_raise_invalid_input():
    d = np.ones((50, 50), np.float32)
    with pytest.raises(InvalidInputError):
        normalize_score(d, Box(0, 0, 10, 10), "nearest")
    with pytest.raises(InvalidInputError):
        normalize_score(np.ones(50), Box(0, 0, 10, 10))
    with pytest.raises(InvalidInputError):
        normalize_score(d, Box(0, 0, 10, 10), "lt", percentile=0.0)
    with pytest.raises(InvalidInputError):
        normalize_score(d, Box(0, 0, 10, 10), "lt", stride=0)


def test_lt_finds_inf_and_nan_in_the_far_part():
    d = np.ones((50, 50), np.float32)
    d[20, 20] = np.inf
    with pytest.raises(EstimationError):
        normalize_score(d, Box(0, 0, 50, 50), "lt")


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float32, st.tuples(st.integers(1, 40), st.integers(1, 40)),
           elements=st.integers(0, 20).map(float)),  # small integers: many ties
    st.floats(1.0, 100.0),
    st.integers(1, 3),
)
def test_lt_matches_full_sort_reference(values, percentile, stride):
    h, w = values.shape
    got = normalize_score(values, Box(0, 0, w, h), "lt", percentile=percentile, stride=stride)
    assert got == pytest.approx(lt_reference(values[::stride, ::stride], percentile))


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 50.0), st.floats(-5.0, 5.0))
def test_lt_is_affine_equivariant(scale, shift):
    rng = np.random.default_rng(3)
    d = rng.random((60, 80))
    box = Box(5, 5, 70, 50)
    assert normalize_score(d * scale + shift, box, "lt") == pytest.approx(
        scale * normalize_score(d, box, "lt") + shift, rel=1e-9, abs=1e-9)
