"""Neo's VIP readings reach the VIP filter with Neo's own error model (estimation/fusion.py), not a fixed variance.

Weighed as a few-centimetre source (the filter's fixed `variance_neo`, 0.2 m), a Neo reading that sits 20 %
short - what the realistic profile's PyDNet-like depth gives for seconds at a time - pulls the filter towards
itself until the two box sources, which agree with each other and with the truth, fall outside the gate; the
filter then follows Neo alone until its rate swings it back (seen in `obstacles` seed 1: the filtered distance
jumped between 3.1 and 4.8 m around a true 4.1 m while Regression and Geometric read 3.9-4.4 m).
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.kalman import VipFilter
from neo_flight.estimation.fusion import NEO_SIGMA_LOG, neo_variance_m2
from neo_flight.types import VipMeasurement

DT = 1.0 / 30.0
TRUE_M = 4.0


def _abs_error_p95(neo_variance, seed: int) -> float:
    """30 s at a steady 4 m: Regression 4 % and Geometric 6 % white noise, Neo 20 % short with a slow AR(1)
    drift on top (the realistic profile's figures at 3-4 m); p95 of |filtered - true| after the first 2 s."""
    f = VipFilter()
    rng = np.random.default_rng(seed)
    drift, errors = 0.0, []
    for k in range(900):
        t = k * DT
        drift = 0.95 * drift + rng.normal(0.0, 0.03)
        neo = TRUE_M * np.exp(-0.2 + drift)
        tr = f.update_measurements(t, [
            VipMeasurement(t, TRUE_M * np.exp(rng.normal(0.0, 0.04)), "regression", 0.0),
            VipMeasurement(t, neo, "neo", 0.0, neo_variance(neo)),
            VipMeasurement(t, TRUE_M * np.exp(rng.normal(0.0, 0.06)), "geometric", 0.0),
        ])
        if k >= 60:
            errors.append(abs(tr.distance - TRUE_M))
    return float(np.percentile(errors, 95))


def test_neo_error_model_keeps_the_filter_on_the_box_sources_that_agree():
    fixed = [_abs_error_p95(lambda d: None, seed) for seed in range(3)]
    model = [_abs_error_p95(neo_variance_m2, seed) for seed in range(3)]
    assert max(fixed) > 0.5  # the failure: locked on Neo for a while
    assert max(model) < 0.2, model


def test_neo_variance_is_its_log_sigma_in_metres():
    assert neo_variance_m2(3.0) == pytest.approx((NEO_SIGMA_LOG * 3.0) ** 2)
    assert neo_variance_m2(10.0) > (NEO_SIGMA_LOG * 10.0) ** 2  # grows faster beyond Neo's trusted range


def test_perception_hands_neo_vip_readings_their_error_model():
    from test_pipeline import Scene, make  # the synthetic scene and Perception of the pipeline tests

    s = make().process(Scene([(3.0, 640.0, True, False)]).frame(0.0, 0))
    by = {m.source: m for m in s.vip_measurements}
    assert by["neo"].variance == pytest.approx(neo_variance_m2(by["neo"].distance))
    assert by["regression"].variance is None and by["geometric"].variance is None  # the filter's own
