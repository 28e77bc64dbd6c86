"""VipFilter's `nearest` (the distance every d_min rule uses) averages each source over NEAREST_SMOOTH_S.

The minimum over sources of single noisy readings sits about one noise sigma below the truth; averaging each
source over a short window first removes most of that bias, while a source that keeps reading near still
governs in full once the window has filled, and any one near reading still lowers it.
"""
from __future__ import annotations

import numpy as np
import pytest

import controllers.kalman as kalman
from controllers.kalman import NEAREST_SMOOTH_S, VipFilter
from neo_flight.types import VipMeasurement

DT = 1.0 / 30.0
TRUE_M = 3.5
#: White per-frame noise of each source at 3.5 m: about the realistic profile's spread there
#: (regression 4 %, geometric 6 %, Neo 9-13 % of the distance, tests/../sim_sitl/realistic).
SIGMA = {"regression": 0.15, "geometric": 0.2, "neo": 0.35}


def _nearest_errors(seed: int = 4, frames: int = 600) -> np.ndarray:
    f = VipFilter()
    rng = np.random.default_rng(seed)
    errs = []
    for k in range(frames):
        t = k * DT
        tr = f.update_measurements(t, [VipMeasurement(t, TRUE_M + rng.normal(0, s), src, 0.0)
                                       for src, s in SIGMA.items()])
        if k > 30 and tr.nearest is not None:
            errs.append(tr.nearest - TRUE_M)
    return np.array(errs)


def test_noise_alone_no_longer_pulls_nearest_a_sigma_below_the_truth(monkeypatch):
    smoothed = float(np.median(_nearest_errors()))
    monkeypatch.setattr(kalman, "NEAREST_SMOOTH_S", 0.0)  # latest reading only: the old rule
    single = float(np.median(_nearest_errors()))
    assert single < -0.15  # the bias the averaging is there to remove
    assert -0.1 < smoothed < 0.0  # still on the near (safe) side of the truth, by less than half as much
    assert smoothed > single + 0.08


def test_a_source_that_keeps_reading_near_governs_in_full_after_the_window():
    f = VipFilter()
    for k in range(60):
        t = k * DT
        f.update_measurements(t, [VipMeasurement(t, 3.0, "regression", 0.0), VipMeasurement(t, 3.0, "neo", 0.0)])
    t_step = 60 * DT
    seen = []
    k = 60
    while k * DT <= t_step + NEAREST_SMOOTH_S + 2 * DT:
        t = k * DT
        # Neo alone now reads 2.3 m (a bending VIP's box sources stay at 3.0 m)
        tr = f.update_measurements(t, [VipMeasurement(t, 3.0, "regression", 0.0),
                                       VipMeasurement(t, 2.3, "neo", 0.0)])
        seen.append(tr.nearest)
        k += 1
    assert seen[0] < 3.0 - 0.7 / (NEAREST_SMOOTH_S / DT + 1) + 1e-6  # the first near reading counts at once
    assert all(b <= a + 1e-9 for a, b in zip(seen, seen[1:]))  # and the value only falls
    assert seen[-1] == pytest.approx(2.3, abs=0.05)  # in full once the window holds only near readings
    assert f.track().governing_distance == pytest.approx(2.3, abs=0.05)


def test_readings_are_moved_to_the_query_time_so_an_approach_does_not_lag():
    """A steady approach at 1 m/s: the window's older readings are moved along with the filter's rate, so
    the averaged nearest is not a window's half-length (0.1 m) behind the latest reading."""
    f = VipFilter()
    for k in range(45):
        t = k * DT
        d = 4.0 - 1.0 * t
        f.update_measurements(t, [VipMeasurement(t, d, "regression", 0.0), VipMeasurement(t, d, "neo", 0.0)])
    t = 44 * DT
    assert f.track(t).nearest == pytest.approx(4.0 - t, abs=0.03)
