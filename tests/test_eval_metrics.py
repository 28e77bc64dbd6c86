"""Error statistics with the paper's sign, grouping and the quadrant matrix."""
from __future__ import annotations

import statistics

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neo_flight.evaluation.metrics import EstimateRecord, error_stats, group_stats, quadrant_matrix


def _rec(method, true, pred, cls="car", scene="A", kind="dynamic"):
    return EstimateRecord(method, cls, scene, kind, true, pred, frame_index=0)


def test_sign_is_true_minus_predicted():
    s = error_stats([3.0], [2.5])
    assert s.median_signed == pytest.approx(0.5)  # predicted nearer: positive, an under-estimate
    assert _rec("m", 3.0, 3.4).error == pytest.approx(-0.4)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(0.5, 20), st.floats(0.1, 30)), min_size=1, max_size=40))
def test_stats_agree_with_the_standard_library(pairs):
    t = [p[0] for p in pairs]
    p = [q[1] for q in pairs]
    e = [a - b for a, b in pairs]
    s = error_stats(t, p)
    assert s.count == len(e)
    assert s.median_signed == pytest.approx(statistics.median(e))
    assert s.median_abs == pytest.approx(statistics.median([abs(x) for x in e]))
    assert (s.min, s.max) == (pytest.approx(min(e)), pytest.approx(max(e)))
    assert s.mape == pytest.approx(100 * statistics.fmean([abs(x) / a for x, a in zip(e, t)]))
    if len(e) >= 2:
        q = statistics.quantiles(e, n=4, method="inclusive")
        assert (s.q1, s.q3) == (pytest.approx(q[0]), pytest.approx(q[2]))


def test_empty_group_and_shape_mismatch():
    assert error_stats([], []).count == 0
    with pytest.raises(ValueError):
        error_stats([1.0, 2.0], [1.0])


def test_group_stats_bins_distance_and_sorts():
    recs = [_rec("neo", 2.02, 2.0), _rec("neo", 1.98, 2.1), _rec("neo", 3.0, 3.3), _rec("geo", 3.0, 3.6)]
    rows = group_stats(recs, ("method", "distance"))
    assert [(r.key["method"], r.key["distance"], r.stats.count) for r in rows] == [
        ("geo", 3.0, 1), ("neo", 2.0, 2), ("neo", 3.0, 1)]
    with pytest.raises(ValueError, match="unknown grouping key"):
        group_stats(recs, ("colour",))


def test_quadrants_split_by_true_and_predicted_distance():
    recs = [
        _rec("neo", 3.0, 2.5),   # Q2, under
        _rec("neo", 3.5, 3.9),   # Q2, over
        _rec("neo", 3.8, 4.6),   # Q3: near, said far
        _rec("neo", 6.0, 3.5),   # Q1: far, said near
        _rec("neo", 7.0, 7.5),   # Q4, over
        _rec("neo", 9.0, 9.0),   # beyond 8 m: excluded like the paper
    ]
    cells = {c.quadrant: c for c in quadrant_matrix(recs)[("neo", "car")]}
    assert cells["Q2"].count == 2 and cells["Q2"].ase_u == pytest.approx(0.5) and cells["Q2"].ase_o == pytest.approx(-0.4)
    assert cells["Q3"].count_o == 1 and cells["Q3"].ase_o == pytest.approx(-0.8) and cells["Q3"].ase_u is None
    assert cells["Q1"].count_u == 1 and cells["Q1"].ase_u == pytest.approx(2.5)
    assert cells["Q4"].count == 1
    assert sum(c.count for c in cells.values()) == 5
    # ASE is the mean of the signed errors in the cell, split by sign.
    under = [r.error for r in recs[:2] if r.error > 0]
    assert cells["Q2"].ase_u == pytest.approx(np.mean(under))
