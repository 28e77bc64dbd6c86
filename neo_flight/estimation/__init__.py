"""Distance estimators of the NeoARCADE paper: Regression, Geometric, Neo, and recalibration.

Imports only numpy and the leaf modules neo_flight.types / errors / config / geometry.
"""
from neo_flight.estimation.choice import choose_estimate, choose_per_detection
from neo_flight.estimation.geometric import (
    DEFAULT_CLASS_HEIGHTS,
    FocalEstimate,
    GeometricEstimator,
    calibrate_focal_length,
    canonical_class,
    focal_length_from_fov,
)
from neo_flight.estimation.neo import NeoEstimator, PairResult, fit_depth_coefficients, select_calibration_pair
from neo_flight.estimation.normalize import NORMALIZATIONS, normalize_score
from neo_flight.estimation.recalibration import Recalibrator, new_sample_count
from neo_flight.estimation.regression import REGRESSION_FEATURES, FitRange, RegressionEstimator

__all__ = [
    "NORMALIZATIONS",
    "normalize_score",
    "RegressionEstimator",
    "FitRange",
    "REGRESSION_FEATURES",
    "GeometricEstimator",
    "DEFAULT_CLASS_HEIGHTS",
    "FocalEstimate",
    "focal_length_from_fov",
    "calibrate_focal_length",
    "canonical_class",
    "NeoEstimator",
    "fit_depth_coefficients",
    "select_calibration_pair",
    "PairResult",
    "Recalibrator",
    "new_sample_count",
    "choose_estimate",
    "choose_per_detection",
]
