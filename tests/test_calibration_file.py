"""Calibration YAML: round trip, estimators built from it, errors that name the file."""
from __future__ import annotations

import pytest
import yaml

from neo_flight.calibration_file import (
    Calibration,
    FocalCalibration,
    NeoCalibration,
    RegressionCalibration,
    format_calibration,
    read_calibration,
    write_calibration,
)
from neo_flight.errors import CalibrationError
from neo_flight.estimation import FitRange
from neo_flight.types import Box


def sample() -> Calibration:
    fr = FitRange(60.0, 140.0, 100.0, 230.0, 2.0, 4.0, 1.6)
    return Calibration(
        regression=RegressionCalibration(-0.01, -0.005, 1e-5, 5.9, ("w", "h", "area"), fr, True),
        focal=FocalCalibration(905.0, 880.0, 930.0, 40),
        neo=NeoCalibration(0.8, 0.4, "lt", 10.0, 1, (2.5, 4.0), (2.6, 2.7, 4.5, 4.4), (2.5, 2.5, 4.0, 4.0),
                           ({"pair_m": [2.5, 4.0], "m": 0.8, "s": 0.4, "sum_abs_median_error_m": 0.01,
                             "sum_signed_median_error_m": 0.0},)),
        vest_height_m=0.63, source="calib.jsonl")


def test_round_trip(tmp_path):
    cal = sample()
    p = write_calibration(cal, tmp_path / "sub" / "calib.yaml")
    back = read_calibration(p)
    assert back == cal
    assert "pair 2.5-4 m" in format_calibration(back)


def test_estimators_from_calibration(tmp_path):
    cal = read_calibration(write_calibration(sample(), tmp_path / "c.yaml"))
    reg = cal.regression.estimator()
    box = Box(0, 0, 100, 160)
    assert reg.distance(box) == pytest.approx(-0.01 * 100 - 0.005 * 160 + 1e-5 * 16000 + 5.9)
    assert reg.is_extrapolated(Box(0, 0, 10, 20))
    assert cal.geometric_estimator().distance(Box(0, 0, 50, 181), "vip_vest") == pytest.approx(905 * 0.63 / 181)
    neo = cal.neo.estimator()
    assert (neo.m, neo.s, neo.method) == (0.8, 0.4, "lt")
    rec = cal.neo.recalibrator()
    assert rec.n_o == 4


def test_missing_and_invalid_files_name_the_file(tmp_path):
    with pytest.raises(CalibrationError, match="nope.yaml"):
        read_calibration(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("regression: {a: x, b: 1}\nneo: {m: 1, s: 0, method: nearest, stride: 0}\nfocal: {focal_px: -3}\n"
                   "extra: 1\n")
    with pytest.raises(CalibrationError) as exc:
        read_calibration(bad)
    msg = str(exc.value)
    assert "bad.yaml" in msg
    for piece in ("regression.a", "neo.method", "neo.stride", "focal.focal_px", "extra: unknown key"):
        assert piece in msg  # every problem at once
    broken = tmp_path / "broken.yaml"
    broken.write_text("neo: [1, 2\n")
    with pytest.raises(CalibrationError, match="broken.yaml"):
        read_calibration(broken)


def test_mismatched_samples_rejected(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"neo": {"m": 1.0, "s": 0.0, "samples": {"scores": [1, 2], "distances_m": [2]}}}))
    with pytest.raises(CalibrationError, match="distances_m"):
        read_calibration(p)
