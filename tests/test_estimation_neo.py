"""Neo estimator (paper §4, Eq. 10), depth-coefficient fit and calibration-pair selection (§4.3)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neo_flight.errors import CalibrationError, InvalidInputError
from neo_flight.estimation import NeoEstimator, fit_depth_coefficients, normalize_score, select_calibration_pair
from neo_flight.estimation.neo import PairResult, pair_rank
from neo_flight.types import Box

M, S = 0.8, 0.4  # made-up true depth coefficients
DISTANCES = (2.0, 2.5, 3.0, 3.5, 4.0)
PAPER_PAIRS = {(2.0, 3.0), (2.0, 3.5), (2.0, 4.0), (2.5, 3.5), (2.5, 4.0), (3.0, 4.0)}


def score_of(d: float) -> float:
    return (d - S) / M


def test_neo_distance_is_linear_in_the_normalized_score():
    d = np.full((320, 1024), 20.0, np.float32)
    d[100:200, 300:360] = score_of(3.0)
    box = Box(290, 90, 370, 210)
    neo = NeoEstimator(M, S, "lt", percentile=10.0)
    assert neo.score(d, box) == pytest.approx(normalize_score(d, box, "lt"))
    assert neo.distance(d, box) == pytest.approx(3.0, abs=1e-5)
    neo.set_coefficients(2 * M, S)
    assert neo.distance(d, box) == pytest.approx(2 * M * score_of(3.0) + S, abs=1e-5)
    with pytest.raises(InvalidInputError):
        NeoEstimator(M, S, "nearest")
    with pytest.raises(InvalidInputError):
        NeoEstimator(M, S, "lt", radius=3)


def test_fit_recovers_coefficients_exactly_and_under_noise():
    d = np.repeat([2.5, 4.0], 10)
    m, s = fit_depth_coefficients([score_of(x) for x in d], d)
    assert (m, s) == pytest.approx((M, S))
    rng = np.random.default_rng(0)
    d = np.repeat(DISTANCES, 200)
    scores = np.array([score_of(x) for x in d]) + rng.normal(0, 0.05, d.size)
    m, s = fit_depth_coefficients(scores, d)
    assert m == pytest.approx(M, rel=0.03) and s == pytest.approx(S, abs=0.1)


def test_fit_needs_two_distances_and_varying_scores():
    with pytest.raises(CalibrationError):
        fit_depth_coefficients([1.0, 1.1, 1.2], [3.0, 3.0, 3.0])
    with pytest.raises(CalibrationError):
        fit_depth_coefficients([1.0, 1.0], [2.0, 4.0])
    with pytest.raises(CalibrationError):
        fit_depth_coefficients([1.0, 2.0], [2.0])
    with pytest.raises(CalibrationError):
        fit_depth_coefficients([1.0, float("nan")], [2.0, 4.0])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 20.0), st.floats(0.05, 20.0))
def test_fit_scale_invariance(k_score, k_dist):
    rng = np.random.default_rng(1)
    d = np.repeat([2.0, 3.0, 4.0], 5)
    sc = np.array([score_of(x) for x in d]) + rng.normal(0, 0.02, d.size)
    m, s = fit_depth_coefficients(sc, d)
    m2, s2 = fit_depth_coefficients(sc * k_score, d * k_dist)
    assert m2 == pytest.approx(m * k_dist / k_score, rel=1e-7)
    assert s2 == pytest.approx(s * k_dist, rel=1e-7, abs=1e-9)


def test_candidate_pairs_are_the_papers():
    samples = {d: [score_of(d)] for d in DISTANCES}
    _, _, _, table = select_calibration_pair(samples, min_separation=1.0)
    assert {r.pair for r in table} == PAPER_PAIRS


def test_picks_the_pair_whose_frames_are_clean():
    # At 2, 3 and 3.5 m a third of the frames are outliers (a reflective vest): the median
    # score stays on the true line but the mean does not, so a least-squares fit on a pair
    # holding any of those distances is biased. Only (2.5, 4) is clean: median errors all 0.
    samples = {}
    for d in DISTANCES:
        frames = [score_of(d)] * 10
        if d in (2.0, 3.0, 3.5):
            frames += [score_of(d) + 0.8] * 4
        samples[d] = frames
    pair, m, s, table = select_calibration_pair(samples)
    assert pair == (2.5, 4.0)
    assert (m, s) == pytest.approx((M, S))
    chosen = next(r for r in table if r.pair == pair)
    assert chosen.sum_abs_median_error == pytest.approx(0.0, abs=1e-9)
    assert all(r.sum_abs_median_error > 0.01 for r in table if r.pair != pair)


def test_ties_go_to_the_lowest_signed_sum():
    a = PairResult((2.0, 3.0), 1.0, 0.0, 0.2, 0.2, {})
    b = PairResult((2.5, 4.0), 1.0, 0.0, 0.2, -0.05, {})
    c = PairResult((3.0, 4.0), 1.0, 0.0, 0.25, 0.0, {})
    assert min([a, b, c], key=pair_rank) is b
    assert min([a, c], key=pair_rank) is a


def test_validation_set_decides_when_given():
    samples = {d: [score_of(d)] for d in (2.0, 3.0, 4.0)}
    samples[3.0] = [score_of(3.0) + 0.3]  # 3 m frames are off in the calibration set
    val = {d: [score_of(d)] for d in (2.0, 3.0, 4.0)}
    pair, m, s, _ = select_calibration_pair(samples, validation=val)
    assert pair == (2.0, 4.0) and (m, s) == pytest.approx((M, S))


def test_no_usable_pair_raises():
    with pytest.raises(CalibrationError):
        select_calibration_pair({2.0: [1.0], 2.5: [1.2]}, min_separation=1.0)
    with pytest.raises(CalibrationError):
        select_calibration_pair({2.0: [], 4.0: [1.0]})
