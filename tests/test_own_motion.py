"""The drone's own motion as a known input of the VIP filter (controllers/own_motion.py, VipFilter.own_speed)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import VipFilter
from controllers.own_motion import OwnMotion, forward_speed, own_speed
from neo_flight.types import Telemetry, VipMeasurement

DT = 1.0 / 30.0


def test_displacement_integrates_held_samples():
    m = OwnMotion()
    assert m.displacement(0.0, 1.0) == 0.0 and m.speed_at(0.5) == 0.0  # no samples: no own motion
    m.add(0.0, 1.0)
    m.add(1.0, 2.0)
    m.add(2.0, 0.0)
    assert m.displacement(0.0, 2.0) == pytest.approx(3.0)
    assert m.displacement(0.5, 1.5) == pytest.approx(0.5 * 1.0 + 0.5 * 2.0)
    assert m.displacement(2.0, 5.0) == pytest.approx(0.0)
    assert m.displacement(-1.0, 0.0) == pytest.approx(1.0)  # before the first sample: the first sample's speed
    assert m.displacement(1.5, 1.0) == 0.0
    assert m.speed_at(1.5) == 2.0 and m.speed_at(9.0) == 0.0
    assert not m.add(1.0, 5.0) and not m.add(3.0, math.nan)  # older than the last sample / not finite
    assert len(m) == 3


def test_forward_speed_from_telemetry_is_body_x():
    tel = Telemetry(1.0, True, "GUIDED", (0, 0, -1.5), 1.5, (0.0, 2.0, 0.0), (0.0, 0.0, math.pi / 2), 80.0, 0.0, True)
    assert forward_speed(tel) == pytest.approx(2.0)
    assert forward_speed(None) is None
    f = VipFilter()
    assert own_speed(f, tel) and f.own.speed_at(1.0) == pytest.approx(2.0)


def _chase(with_own: bool, latency: float = 0.25, seed: int = 0):
    """A VIP walking at 1.2 m/s ahead of a drone that speeds up from 0 to 1.2 m/s and back to 0.3 m/s;
    measurements arrive `latency` late and the track is predicted to the command time."""
    rng = np.random.default_rng(seed)
    f = VipFilter()
    ts = np.arange(0.0, 12.0, DT)
    v_drone = np.select([ts < 3.0, ts < 6.0, ts < 9.0], [0.0, np.minimum(1.2, (ts - 3.0) * 1.5), 1.2], 0.3)
    x_drone = np.concatenate([[0.0], np.cumsum(v_drone[:-1]) * DT])
    d_true = 3.0 + 1.2 * ts - x_drone
    lag = int(round(latency / DT))
    d_err, rate_err = [], []
    for k, t in enumerate(ts):
        if with_own:
            f.own_speed(t, v_drone[k])
        if k >= lag:
            j = k - lag
            f.update_measurements(ts[j], [VipMeasurement(ts[j], d_true[j] + rng.normal(0, 0.05), "regression", 0.0)])
        if t > 2.0:
            tr = f.track(t)
            d_err.append(tr.distance - d_true[k])
            rate_err.append(tr.rate - (1.2 - v_drone[k]))
    return np.asarray(d_err), np.asarray(rate_err)


def test_own_speed_removes_the_lag_of_the_drones_own_accelerations():
    d_rel, rate_rel = _chase(False)
    d_own, rate_own = _chase(True)
    # the relative model learns each change of the drone's speed as a change of the VIP's: late and wrong
    # (measured, seed 0: distance max 0.15 vs 0.28 m, rate RMS 0.09 vs 0.28 m/s, rate max 0.27 vs 1.02 m/s)
    assert np.max(np.abs(d_own)) < 0.6 * np.max(np.abs(d_rel))
    assert np.sqrt(np.mean(d_own**2)) < 0.6 * np.sqrt(np.mean(d_rel**2))
    assert np.sqrt(np.mean(rate_own**2)) < 0.5 * np.sqrt(np.mean(rate_rel**2))
    assert np.max(np.abs(rate_own)) < 0.3 * np.max(np.abs(rate_rel))


def test_own_speed_track_reports_relative_rate_and_leaves_filter_untouched():
    f = VipFilter()
    for k in range(60):
        t = k * DT
        f.own_speed(t, 1.0)
        f.update_measurements(t, [VipMeasurement(t, 3.0 + 0.2 * t, "regression", 0.0)])  # VIP at 1.2 m/s
    tr = f.track(2.5)
    assert tr.rate == pytest.approx(0.2, abs=0.05)  # d_dot, not the VIP's own speed
    assert tr.ground_speed == pytest.approx(1.2, abs=0.05)  # the VIP's own walk (the hazard zones use it)
    f.own_speed(2.5, 0.0)  # the drone stopped: the VIP's 1.2 m/s now all opens the gap
    assert f.track(2.6).rate == pytest.approx(1.2, abs=0.05)
    assert f.track(2.6).ground_speed == pytest.approx(1.2, abs=0.05)
    assert math.isnan(VipFilter().track(1.0).ground_speed)  # no track: not known
    t0 = f.time
    f.track(5.0)
    assert f.time == t0
