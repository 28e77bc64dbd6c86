"""Geometric estimator (paper §3.2, Eq. 9) and focal-length calibration."""
from __future__ import annotations

import math

import pytest

from neo_flight.errors import CalibrationError, EstimationError, InvalidInputError
from neo_flight.estimation import (
    DEFAULT_CLASS_HEIGHTS,
    GeometricEstimator,
    calibrate_focal_length,
    focal_length_from_fov,
)
from neo_flight.types import Box, CameraIntrinsics

PAPER_F = 1592.0  # the paper's own calibration of its own frames: used only to pin its table
VEST = 0.63


@pytest.mark.parametrize("d, cm_per_px", [(2.0, 0.126), (2.5, 0.157), (3.0, 0.188), (3.5, 0.220), (4.0, 0.251)])
def test_paper_height_ratio_table(d, cm_per_px):
    h_b = PAPER_F * VEST / d  # vest height in px at distance d (Eq. 9)
    assert round(100.0 * VEST / h_b, 3) == pytest.approx(cm_per_px)
    geo = GeometricEstimator(PAPER_F, {})
    assert geo.distance(Box(0, 0, 50, h_b), "vip_vest") == pytest.approx(d)


def test_default_heights_hold_the_paper_values_and_pavement_classes():
    paper = {"person": 1.65, "bystander": 1.65, "motorcycle": 1.12, "scooter": 1.12, "bicycle": 0.97,
             "car": 1.70, "vip_vest": 0.63, "vip": 0.63}
    for k, v in paper.items():
        assert DEFAULT_CLASS_HEIGHTS[k] == v
    for k in ("truck", "bus", "dog", "bench", "fire hydrant", "stop sign", "traffic light", "potted plant", "chair"):
        assert 0.1 < DEFAULT_CLASS_HEIGHTS[k] < 5.0


def test_geometric_star_and_class_lookup():
    geo = GeometricEstimator(1000.0, {"bicycle": 1.18})
    box = Box(0, 100, 80, 300)  # 200 px high
    assert geo.distance(box, "bicycle") == pytest.approx(1000 * 1.18 / 200)  # override wins
    assert geo.distance(box, "car", true_height=1.38) == pytest.approx(1000 * 1.38 / 200)
    assert geo.distance(box, "fire_hydrant") == pytest.approx(1000 * DEFAULT_CLASS_HEIGHTS["fire hydrant"] / 200)
    assert geo.distance(box, "Person") == pytest.approx(1000 * 1.65 / 200)
    with pytest.raises(EstimationError, match="class_heights"):
        geo.distance(box, "giraffe")
    with pytest.raises(InvalidInputError):
        geo.distance(box, "car", true_height=-1.0)
    with pytest.raises(InvalidInputError):
        GeometricEstimator(0.0)


def test_focal_from_fov_matches_intrinsics():
    intr = CameraIntrinsics.from_fov(960, 720, 82.6, "diagonal")
    assert focal_length_from_fov(math.radians(82.6), math.hypot(960, 720)) == pytest.approx(intr.fx)
    assert focal_length_from_fov(math.pi / 2, 1000) == pytest.approx(500.0)
    with pytest.raises(InvalidInputError):
        focal_length_from_fov(math.pi, 1000)


def test_calibrate_focal_length_gives_median_and_quartiles():
    per_frame_f = [1500.0, 1538.0, 1592.0, 1610.0, 1700.0]
    heights = [f * VEST / 3.0 for f in per_frame_f]  # vest at 3 m
    fe = calibrate_focal_length(heights, VEST, 3.0)
    assert (fe.q1, fe.median, fe.q3) == pytest.approx((1538.0, 1592.0, 1610.0))
    assert fe.n == 5
    per_dist = calibrate_focal_length([900 * VEST / d for d in (2, 3, 4)], VEST, [2, 3, 4])
    assert per_dist.median == pytest.approx(900.0)


def test_calibrate_focal_length_bad_inputs():
    with pytest.raises(CalibrationError):
        calibrate_focal_length([], VEST, 3.0)
    with pytest.raises(CalibrationError):
        calibrate_focal_length([100.0, 0.0], VEST, 3.0)
    with pytest.raises(CalibrationError):
        calibrate_focal_length([100.0], 0.0, 3.0)
    with pytest.raises(CalibrationError):
        calibrate_focal_length([100.0, 120.0], VEST, [3.0])
