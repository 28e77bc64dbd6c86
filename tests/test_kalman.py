"""VipFilter: convergence, gating, coasting, re-initialisation, timestamps, bad inputs, nearest."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import VipFilter, process_noise
from neo_flight.config import FilterConfig
from neo_flight.errors import InvalidInputError
from neo_flight.types import VipMeasurement

DT = 1.0 / 30.0
SOURCES = ("regression", "neo", "geometric")


def _walk(profile: str, duration: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """True drone-to-VIP distance over time: constant rate, or rate steps (speed changes)."""
    ts = np.arange(0.0, duration, DT)
    if profile == "constant":
        rate = np.full_like(ts, 0.1)
    else:
        rate = np.select([ts < 5, ts < 10, ts < 15], [0.0, 0.4, -0.3], 0.1)
    return ts, 2.2 + np.concatenate([[0.0], np.cumsum(rate[:-1]) * DT])


def _run(profile: str, sources: tuple[str, ...], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = VipFilter()
    ts, true = _walk(profile)
    errors = []
    for t, d in zip(ts, true):
        track = f.update_measurements(t, [VipMeasurement(t, d + rng.normal(0, 0.10), s, 0.0) for s in sources])
        if t > 2.0:  # after convergence
            errors.append(track.distance - d)
    return np.asarray(errors)


@pytest.mark.parametrize("profile", ["constant", "changing"])
@pytest.mark.parametrize("sources", [("regression",), SOURCES])
def test_converges_below_5cm_rms_with_10cm_noise(profile, sources, record_property):
    e = _run(profile, sources, seed=7)
    rms, worst = float(np.sqrt(np.mean(e**2))), float(np.abs(e).max())
    record_property("rms_m", rms)
    record_property("max_abs_m", worst)
    print(f"{profile} {len(sources)} source(s): RMS {rms*100:.1f} cm, max {worst*100:.1f} cm")
    assert rms < 0.05
    # The raw noise is 10 cm sigma (max over 540 samples ~ 30 cm); filtering must cut the worst case too.
    assert worst < 0.2


def test_rate_estimated():
    rng = np.random.default_rng(3)
    f = VipFilter()
    rates = []
    for k in range(300):
        t = k * DT
        f.update(t, 2.5 + 0.6 * t + rng.normal(0, 0.1), "regression")
        rates.append(f.track().rate)
    # One sample of the rate is noisy (white-acceleration model); its average is not biased.
    assert np.mean(rates[-150:]) == pytest.approx(0.6, abs=0.08)


def test_rejects_outlier_and_counts_it():
    rng = np.random.default_rng(1)
    f = VipFilter()
    for k in range(60):
        f.update(k * DT, 3.0 + rng.normal(0, 0.05), "regression")
    before = f.track().distance
    assert f.update(60 * DT, before + 1.5, "regression") is False
    assert f.rejected["regression:gate"] == 1
    assert f.rejected_by_source() == {"regression": 1}
    assert f.rejected_by_reason() == {"gate": 1}
    tr = f.track()
    assert abs(tr.distance - before) < 0.05
    assert tr.rejected == {"regression:gate": 1}
    # The next good reading is accepted again.
    assert f.update(61 * DT, 3.0, "regression") is True


def test_coasts_through_2s_dropout_and_recovers():
    # With the default accel_psd (0.5 m^2/s^3) the predicted variance passes the default
    # max_variance (1 m^2) after ~1.7 s; a 2 s coast needs a looser bound (see the next test).
    f = VipFilter(FilterConfig(max_variance=2.5))
    for k in range(90):  # 3 s at 0.5 m/s closing-away
        t = k * DT
        f.update(t, 2.5 + 0.5 * t, "regression")
    t_last = 89 * DT
    tr = f.track(t_last + 0.2)
    assert tr.status == "tracking"
    mid = f.track(t_last + 1.0)
    assert mid.status == "coasting"
    assert mid.age == pytest.approx(1.0)
    # Prediction keeps moving with the estimated rate; variance grows.
    assert mid.distance == pytest.approx(2.5 + 0.5 * (t_last + 1.0), abs=0.05)
    assert f.track(t_last + 2.0).variance > mid.variance > tr.variance
    # Predict-only steps during the dropout leave the filter coasting, not lost.
    for k in range(1, 61):
        f.predict(t_last + k * DT)
    assert f.track().status == "coasting"
    t_back = t_last + 2.0 + DT
    assert f.update(t_back, 2.5 + 0.5 * t_back, "regression") is True
    back = f.track()
    assert back.status == "tracking"
    assert back.distance == pytest.approx(2.5 + 0.5 * t_back, abs=0.05)
    assert f.reinits == 0


def test_default_config_recovers_after_2s_dropout():
    f = VipFilter()
    for k in range(90):
        f.update(k * DT, 2.5 + 0.5 * k * DT, "regression")
    t_back = 89 * DT + 2.0
    assert f.update(t_back, 2.5 + 0.5 * t_back, "regression") is True
    tr = f.track()
    assert tr.status == "tracking"
    assert tr.distance == pytest.approx(2.5 + 0.5 * t_back, abs=0.05)


def test_lost_after_t_lost_then_reinitialises_on_the_vip():
    cfg = FilterConfig()
    f = VipFilter(cfg)
    f.update(0.0, 3.0, "regression")
    assert f.track(cfg.t_lost + 0.1).status == "lost"
    # A stranger cannot restart a lost track; the VIP can.
    assert f.update(cfg.t_lost + 0.2, 2.4, "neo", is_vip=False) is False
    assert f.rejected["neo:not_vip"] == 1
    assert f.update(cfg.t_lost + 0.3, 2.4, "neo") is True
    assert f.track().distance == pytest.approx(2.4)
    assert f.track().status == "tracking"


def test_lost_when_variance_exceeds_bound():
    cfg = FilterConfig(max_variance=0.05, t_lost=100.0, t_coast=50.0)
    f = VipFilter(cfg)
    f.update(0.0, 3.0, "regression")
    assert f.track(0.1).status == "tracking"
    assert f.track(10.0).status == "lost"


def test_reinitialises_after_persistent_jump_on_vip_only():
    cfg = FilterConfig(reinit_after=10)
    f = VipFilter(cfg)
    for k in range(60):
        for s in SOURCES:
            f.update(k * DT, 3.0, s)
    k0 = 60
    # A stranger (is_vip=False) at 5 m: gated out forever, never a re-initialisation.
    for k in range(k0, k0 + 10):
        for s in SOURCES:
            assert f.update(k * DT, 5.0, s, is_vip=False) is False
    assert f.reinits == 0
    assert f.track().distance == pytest.approx(3.0, abs=0.2)
    # The VIP really is at 4.5 m now (perception re-acquired them): after `reinit_after`
    # rejections of every source the filter restarts there.
    accepted_at = None
    for k in range(k0 + 10, k0 + 40):
        for s in SOURCES:
            if f.update(k * DT, 4.5, s) and accepted_at is None:
                accepted_at = k
    assert f.reinits == 1
    assert accepted_at is not None and accepted_at - (k0 + 10) == cfg.reinit_after - 1
    assert f.track().distance == pytest.approx(4.5, abs=0.01)
    assert f.track().status == "tracking"


def test_one_good_source_prevents_reinit():
    f = VipFilter(FilterConfig(reinit_after=5))
    for k in range(200):
        t = k * DT
        f.update(t, 3.0, "neo")  # consistent
        f.update(t, 4.6, "regression")  # persistently off (e.g. a bent VIP)
    assert f.reinits == 0
    assert f.track().distance == pytest.approx(3.0, abs=0.05)
    assert f.rejected["regression:gate"] >= 190


def test_irregular_dt_matches_process_noise_model():
    rng = np.random.default_rng(5)
    f = VipFilter()
    t = 0.0
    for _ in range(300):
        t += float(rng.uniform(0.005, 0.25))
        f.update(t, 3.0 + 0.2 * t + rng.normal(0, 0.1), "geometric")
    tr = f.track()
    assert tr.distance == pytest.approx(3.0 + 0.2 * t, abs=0.15)
    assert tr.rate == pytest.approx(0.2, abs=0.1)
    # The predict step uses dt from timestamps: compare with the continuous white-noise model.
    p_before = f._kf.P.copy()
    f.predict(t + 0.37)
    F = np.array([[1.0, 0.37], [0.0, 1.0]])
    np.testing.assert_allclose(f._kf.P, F @ p_before @ F.T + process_noise(0.37, f.config.accel_psd))


def test_process_noise_equals_filterpy_helper():
    from filterpy.common import Q_continuous_white_noise

    for dt in (0.001, 0.033, 0.5):
        np.testing.assert_allclose(process_noise(dt, 0.7), Q_continuous_white_noise(2, dt, 0.7))


def test_out_of_order_and_duplicate_timestamps_rejected():
    f = VipFilter()
    assert f.update(1.0, 3.0, "regression")
    assert f.update(1.0, 3.0, "neo")  # another source of the same frame: dt = 0, applied
    assert f.update(1.0, 3.0, "regression") is False  # same source twice at one time
    assert f.update(0.9, 3.0, "geometric") is False  # older than the filter
    f.predict(0.5)  # never backwards
    assert f.time == 1.0
    assert f.rejected["regression:duplicate"] == 1
    assert f.rejected["geometric:out_of_order"] == 1


@pytest.mark.parametrize(
    "distance, reason", [(math.nan, "non_finite"), (math.inf, "non_finite"), (-1.0, "negative"), (0.0, "negative"),
                         ("x", "non_finite"), (None, "non_finite")]
)
def test_bad_distances_counted_never_propagated(distance, reason):
    f = VipFilter()
    f.update(0.0, 3.0, "regression")
    assert f.update(0.1, distance, "neo") is False
    assert f.rejected[f"neo:{reason}"] == 1
    tr = f.track()
    assert math.isfinite(tr.distance) and tr.distance == pytest.approx(3.0)


def test_bad_time_and_variance_counted_unknown_source_raises():
    f = VipFilter()
    assert f.update(math.nan, 3.0, "regression") is False
    assert f.update(0.0, 3.0, "regression", variance=-1.0) is False
    assert f.update(0.0, 3.0, "regression", variance=math.inf) is False
    assert f.rejected["regression:bad_time"] == 1
    assert f.rejected["regression:bad_variance"] == 2
    with pytest.raises(InvalidInputError, match="unknown VIP measurement source"):
        f.update(0.0, 3.0, "lidar")


def test_track_before_any_measurement_is_lost():
    tr = VipFilter().track(1.0)
    assert tr.status == "lost" and math.isnan(tr.distance) and tr.nearest is None


def test_track_does_not_change_filter():
    f = VipFilter()
    f.update(0.0, 3.0, "regression")
    f.track(5.0)
    assert f.time == 0.0
    assert f.update(0.1, 3.0, "regression") is True  # not rejected as out of order


def test_update_measurements_sets_bearing_and_uses_all_sources():
    f = VipFilter()
    ms = [VipMeasurement(0.0, 3.0, "regression", 0.10), VipMeasurement(0.0, 3.1, "neo", 0.12),
          VipMeasurement(0.0, 2.9, "geometric", 0.14)]
    tr = f.update_measurements(0.0, ms)
    assert tr.bearing == pytest.approx(0.12)
    assert sum(f.accepted.values()) == 3
    assert tr.nearest == pytest.approx(2.9)


def test_nearest_governs_when_box_sources_read_too_far():
    """A bent VIP: box sources drift far, Neo reads the true (closer) distance."""
    f = VipFilter()
    rng = np.random.default_rng(2)
    for k in range(120):
        t = k * DT
        bend = min(1.0, max(0.0, (t - 1.0) / 1.5))  # box readings ramp to 1.5x over 1.5 s
        true = 2.3
        f.update_measurements(t, [
            VipMeasurement(t, true * (1 + 0.5 * bend) + rng.normal(0, 0.03), "regression", 0.0),
            VipMeasurement(t, true * (1 + 0.5 * bend) + rng.normal(0, 0.03), "geometric", 0.0),
            VipMeasurement(t, true + rng.normal(0, 0.03), "neo", 0.0),
        ])
    tr = f.track()
    assert tr.distance > 2.6  # the fused value was pulled far by the two box sources
    assert tr.nearest == pytest.approx(2.3, abs=0.15)
    assert tr.governing_distance == pytest.approx(2.3, abs=0.15)


def test_nearest_ignores_implausibly_small_and_stale_readings():
    cfg = FilterConfig(nearest_floor_ratio=0.5, nearest_window_s=1.0)
    f = VipFilter(cfg)
    for k in range(30):
        f.update(k * DT, 3.0, "regression")
    t = 30 * DT
    f.update(t, 0.4, "neo")  # a depth artefact at 0.4 m: below half the filtered 3 m
    assert f.track().nearest == pytest.approx(3.0)
    f.update(t, 2.0, "geometric")  # gated but credible: counts for nearest
    assert f.rejected["geometric:gate"] == 1
    assert f.track().nearest == pytest.approx(2.0, abs=0.01)
    assert f.track(t + 1.5).nearest is None or f.track(t + 1.5).nearest > 2.5  # stale after the window


def test_unreliable_measurement_is_downweighted():
    a, b = VipFilter(), VipFilter()
    for f in (a, b):
        f.update(0.0, 3.0, "regression")
    a.update_measurements(0.1, [VipMeasurement(0.1, 3.2, "regression", 0.0, reliable=True)])
    b.update_measurements(0.1, [VipMeasurement(0.1, 3.2, "regression", 0.0, reliable=False)])
    assert abs(b.track().distance - 3.0) < abs(a.track().distance - 3.0)


def test_reset_forgets_track():
    f = VipFilter()
    f.update(0.0, 3.0, "regression")
    f.reset()
    assert f.track().status == "lost"
    assert f.update(0.0, 2.0, "regression") is True  # old timestamps forgotten too
