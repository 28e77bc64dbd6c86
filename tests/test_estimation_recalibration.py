"""Dynamic recalibration (paper Algorithm 1, §4.4)."""
from __future__ import annotations

import numpy as np
import pytest

from neo_flight.config import RecalibrationConfig
from neo_flight.errors import CalibrationError, InvalidInputError
from neo_flight.estimation import Recalibrator, fit_depth_coefficients, new_sample_count

M, S = 0.8, 0.4  # the scene's coefficients at calibration time
FPS = 30.0


def calib_set(n_per_distance: int = 15):
    d = np.repeat([2.5, 4.0], n_per_distance)
    return (d - S) / M, d


def feed(rec: Recalibrator, seconds: float, m_scene: float, s_scene: float, *, t0: float = 0.0,
         reliable: bool = True, walk=lambda t: 3.0 + 0.8 * np.sin(0.5 * t)):
    """Feed VIP frames at 30 FPS from a scene whose true mapping is d = m_scene*score + s_scene.

    Returns (times of refits, |d_ref - d_neo| per frame with the coefficients before each update).
    """
    refits, errors = [], []
    for i in range(int(seconds * FPS)):
        t = t0 + i / FPS
        d_ref = float(walk(t))
        score = (d_ref - s_scene) / m_scene
        errors.append(abs(d_ref - (rec.m * score + rec.s)))
        _, _, did = rec.update(t, score, d_ref, reliable=reliable)
        if did:
            refits.append(t)
    return refits, np.array(errors)


def scene_with_bias(bias: float) -> tuple[float, float]:
    """A scene whose true mapping is shifted: Neo with the calibrated (M, S) reads `bias` m too far."""
    return M, S - bias  # true d = M*score + S - bias, so Neo (M, S) overestimates by bias


def test_triggers_at_half_a_metre_bias_and_reduces_the_error():
    sc, d = calib_set()
    rec = Recalibrator(M, S, sc, d)
    refits, err = feed(rec, 20.0, *scene_with_bias(0.5))
    assert refits, "a 0.5 m bias must trigger recalibration"
    assert refits[0] >= 4.0  # needs a full 5-sample window at 1 FPS first
    first = int(refits[0] * FPS)
    assert err[: first].mean() == pytest.approx(0.5, abs=1e-6)
    # The error falls but need not vanish: each refit weighs the old scene's n_o samples at
    # alpha = 0.75, so (m, s) move only part of the way and the drift keeps re-triggering.
    assert err[first + 1:].mean() < 0.85 * err[: first].mean()
    assert len(refits) >= 2


def test_stays_quiet_at_a_tenth_of_a_metre():
    sc, d = calib_set()
    rec = Recalibrator(M, S, sc, d)
    refits, _ = feed(rec, 30.0, *scene_with_bias(0.1))
    assert refits == [] and rec.recalibrations == 0


def test_draws_a_third_of_n_o_new_samples_at_alpha_075():
    for n_o in (30, 60, 21, 20):
        sc = np.linspace(1, 5, n_o)
        rec = Recalibrator(M, S, sc, np.linspace(2, 4, n_o), alpha=0.75)
        assert rec.n_o == n_o
        assert rec.n_new == round(n_o / 3)  # n_o*(1-a)/a = n_o/3, nearest integer
    assert new_sample_count(10, 0.5) == 10 and new_sample_count(3, 0.75) == 1


def test_refit_uses_the_original_samples_plus_n_new_recent_ones():
    sc, d = calib_set(15)  # n_o = 30 -> n_new = 10
    rec = Recalibrator(M, S, sc, d, seed=3)
    m_scene, s_scene = scene_with_bias(0.6)
    refits, _ = feed(rec, 6.0, m_scene, s_scene, walk=lambda t: 3.0)
    assert len(refits) == 1
    # every recent frame is (score_3m, 3.0) in this static scene: the refit equals the fit on
    # the 30 originals plus 10 copies of it
    recent_score = (3.0 - s_scene) / m_scene
    expect = fit_depth_coefficients(np.concatenate([sc, [recent_score] * 10]), np.concatenate([d, [3.0] * 10]))
    assert (rec.m, rec.s) == pytest.approx(expect)


def test_detection_window_restarts_after_a_refit():
    sc, d = calib_set()
    rec = Recalibrator(M, S, sc, d)
    refits, _ = feed(rec, 30.0, *scene_with_bias(3.0))  # a large drift re-triggers several windows
    assert len(refits) >= 2
    gaps = np.diff(refits)
    assert np.all(gaps >= 5.0 - 1.0 / FPS - 1e-9)  # window w = 5 fresh 1 FPS samples each time


def test_unreliable_frames_are_skipped():
    sc, d = calib_set()
    rec = Recalibrator(M, S, sc, d)
    refits, _ = feed(rec, 20.0, *scene_with_bias(0.8), reliable=False)
    assert refits == [] and rec.skipped == int(20 * FPS)
    _, _, did = rec.update(0.0, float("nan"), 3.0)
    assert not did


def test_same_seed_same_coefficients():
    sc, d = calib_set()
    out = []
    for _ in range(2):
        rec = Recalibrator(M, S, sc, d, seed=11)
        feed(rec, 12.0, *scene_with_bias(0.7))
        out.append((rec.m, rec.s))
    assert out[0] == out[1]


def test_from_config_and_bad_parameters():
    sc, d = calib_set()
    cfg = RecalibrationConfig(window=3, tau=0.2)
    rec = Recalibrator.from_config(M, S, sc, d, cfg)
    assert rec.window == 3 and rec.tau == 0.2
    with pytest.raises(CalibrationError):
        Recalibrator(M, S, [1.0], [2.0])
    with pytest.raises(CalibrationError):
        Recalibrator(M, S, [1.0, 2.0], [2.0])
    with pytest.raises(InvalidInputError):
        Recalibrator(M, S, sc, d, alpha=1.0)
    with pytest.raises(InvalidInputError):
        Recalibrator(M, S, sc, d, window=0)
    with pytest.raises(InvalidInputError):
        Recalibrator(M, S, sc, d, tau=-0.1)


def test_stale_depth_maps_are_gated_out_of_the_refit():
    # issue 14: a depth map older than max_depth_age_s pairs a walked-on score with a current reference
    sc, d = calib_set()
    rec = Recalibrator(M, S, sc, d, max_depth_age_s=0.1)
    m_scene, s_scene = scene_with_bias(0.8)
    refits = 0
    for i in range(int(20 * FPS)):
        t = i / FPS
        d_ref = 3.0 + 0.8 * np.sin(0.5 * t)
        _, _, did = rec.update(t, (d_ref - s_scene) / m_scene, d_ref, depth_age_s=0.2)
        refits += did
    assert refits == 0 and rec.skipped_stale == int(20 * FPS) and rec.skipped == rec.skipped_stale
    # the same frames with a fresh map do refit
    fresh = Recalibrator(M, S, sc, d, max_depth_age_s=0.1)
    for i in range(int(20 * FPS)):
        t = i / FPS
        d_ref = 3.0 + 0.8 * np.sin(0.5 * t)
        fresh.update(t, (d_ref - s_scene) / m_scene, d_ref, depth_age_s=0.03)
    assert fresh.recalibrations >= 1 and fresh.skipped_stale == 0
    with pytest.raises(InvalidInputError):
        Recalibrator(M, S, sc, d, max_depth_age_s=0.0)
