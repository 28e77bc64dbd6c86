"""Regression estimator (paper §3.1): fit, extrapolation flag, monotonicity check."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neo_flight.errors import CalibrationError, EstimationError
from neo_flight.estimation import RegressionEstimator
from neo_flight.types import Box

A, B, C, ICPT = -0.012, -0.006, 1.5e-5, 6.0  # a made-up model, monotonic over the boxes below


def vip_boxes(n: int = 60, seed: int = 0) -> list[Box]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        h = rng.uniform(150, 330)
        w = h / rng.uniform(1.3, 2.0)  # varying aspect keeps w, h and area independent
        out.append(Box(400, 200, 400 + w, 200 + h))
    return out


def truth(box: Box, a=A, b=B, c=C, i=ICPT) -> float:
    return a * box.width + b * box.height + c * box.width * box.height + i


def test_recovers_coefficients_from_noiseless_data():
    boxes = vip_boxes()
    reg = RegressionEstimator.fit(boxes, [truth(b) for b in boxes])
    assert (reg.a, reg.b, reg.c, reg.intercept) == pytest.approx((A, B, C, ICPT), rel=1e-6)
    assert reg.monotonic is True


def test_two_feature_variant_recovers_its_coefficients():
    boxes = vip_boxes()
    reg = RegressionEstimator.fit(boxes, [truth(b, c=0.0) for b in boxes], features=("w", "h"))
    assert (reg.a, reg.b, reg.c, reg.intercept) == pytest.approx((A, B, 0.0, ICPT), rel=1e-6)
    # through the origin (the paper's Eq. 1 form); a positive model so every distance is positive
    no_icpt = RegressionEstimator.fit(boxes, [truth(b, a=0.01, b=0.004, c=0.0, i=0.0) for b in boxes],
                                      features=("w", "h"), intercept=False)
    assert no_icpt.intercept == 0.0
    assert (no_icpt.a, no_icpt.b) == pytest.approx((0.01, 0.004), rel=1e-6)


def test_stays_close_under_noise():
    boxes = vip_boxes(400, seed=2)
    rng = np.random.default_rng(5)
    d = np.array([truth(b) for b in boxes]) + rng.normal(0, 0.05, len(boxes))
    reg = RegressionEstimator.fit(boxes, d)
    test = vip_boxes(50, seed=9)
    err = np.array([reg.distance(b) - truth(b) for b in test])
    assert np.max(np.abs(err)) < 0.05


def test_fit_range_and_extrapolation_flag():
    boxes = vip_boxes()
    reg = RegressionEstimator.fit(boxes, [truth(b) for b in boxes])
    fr = reg.fit_range
    assert fr.h_min == pytest.approx(min(b.height for b in boxes))
    assert fr.d_max == pytest.approx(max(truth(b) for b in boxes))
    inside = boxes[0]
    d, extra = reg.predict(inside)
    assert d == pytest.approx(truth(inside)) and not extra
    tiny = Box(0, 0, 20, 40)
    assert reg.is_extrapolated(tiny) and reg.predict(tiny)[1]


def test_non_monotonic_fit_says_so():
    boxes = vip_boxes()
    # strong positive area term: distance grows again for big boxes
    reg = RegressionEstimator.fit(boxes, [truth(b, c=4e-4) for b in boxes])
    assert reg.monotonic is False
    assert "not monotonic" in reg.monotonic_note


def test_bad_inputs_raise():
    boxes = vip_boxes(10)
    with pytest.raises(CalibrationError):
        RegressionEstimator.fit(boxes, [3.0] * 10)  # one distance only
    with pytest.raises(CalibrationError):
        RegressionEstimator.fit(boxes, [3.0] * 9)
    with pytest.raises(CalibrationError):
        RegressionEstimator.fit(boxes, [float("nan")] + [3.0] * 9)
    with pytest.raises(CalibrationError):
        RegressionEstimator.fit(boxes, list(np.linspace(2, 4, 10)), features=("w", "depth"))
    with pytest.raises(CalibrationError):
        RegressionEstimator.fit(boxes[:3], [2.0, 3.0, 4.0])  # 4 parameters, 3 frames
    with pytest.raises(EstimationError):
        RegressionEstimator(1, 1).distance((0, 0, 0, 5))


@settings(max_examples=25, deadline=None)
@given(st.floats(0.01, 100.0))
def test_scaling_distances_scales_every_coefficient(k):
    boxes = vip_boxes(30, seed=4)
    d = [truth(b) for b in boxes]
    r1 = RegressionEstimator.fit(boxes, d)
    rk = RegressionEstimator.fit(boxes, [k * x for x in d])
    assert (rk.a, rk.b, rk.c, rk.intercept) == pytest.approx((k * r1.a, k * r1.b, k * r1.c, k * r1.intercept),
                                                            rel=1e-6)
