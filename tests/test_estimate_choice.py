"""Which estimate places an obstacle for the hazard zones: Neo in range, Geometric where Neo extrapolates."""
from __future__ import annotations

from neo_flight.estimation import choose_estimate, choose_per_detection
from neo_flight.estimation.choice import MAX_DISAGREEMENT, NEO_TRUSTED_MAX_M
from neo_flight.types import Box, Detection, ObjectEstimate


def _est(det, method, d):
    return ObjectEstimate(det, method, d, 0.0, (0.0, 0.0, d))


DET = Detection(Box(10, 10, 50, 120), "person", 0.9)


def test_neo_inside_its_range_is_kept_even_when_geometric_disagrees():
    # a truncated bystander at 2 m: Geometric over-estimates it (paper §6), Neo is right
    chosen = choose_estimate([_est(DET, "neo", 2.0), _est(DET, "geometric", 4.5)])
    assert chosen.method == "neo"
    chosen = choose_estimate([_est(DET, "neo", NEO_TRUSTED_MAX_M), _est(DET, "geometric", 20.0)])
    assert chosen.method == "neo"


def test_far_neo_contradicted_by_geometric_gives_way():
    far = NEO_TRUSTED_MAX_M + 0.8
    chosen = choose_estimate([_est(DET, "neo", far), _est(DET, "geometric", far * (MAX_DISAGREEMENT + 0.3))])
    assert chosen.method == "geometric"
    # much nearer by Geometric wins too: it errs on the side of a warning
    chosen = choose_estimate([_est(DET, "neo", 9.0), _est(DET, "geometric", 3.0)])
    assert chosen.method == "geometric" and chosen.distance == 3.0


def test_far_neo_that_agrees_is_kept():
    chosen = choose_estimate([_est(DET, "neo", 7.0), _est(DET, "geometric", 7.0 * MAX_DISAGREEMENT * 0.95)])
    assert chosen.method == "neo"


def test_missing_methods_fall_back_and_groups_stay_per_detection():
    assert choose_estimate([]) is None
    assert choose_estimate([_est(DET, "geometric", 8.0)]).method == "geometric"
    other = Detection(Box(100, 10, 140, 120), "car", 0.8)
    picks = choose_per_detection([_est(DET, "neo", 3.0), _est(DET, "geometric", 3.2),
                                  _est(other, "neo", 12.0), _est(other, "geometric", 30.0)])
    assert [(p.detection.class_name, p.method) for p in picks] == [("person", "neo"), ("car", "geometric")]
