"""The drone's own forward speed over the last seconds, for the VIP filter's process model.

The filter's distance changes as d_dot = u - v_own: u is the VIP's ground speed along the line of sight
(what a walking person keeps nearly constant) and v_own the drone's own forward speed (body x, from
telemetry: known, not estimated). Feeding v_own in as a known input keeps the filter's prediction over the
perception delay and its rate from lagging behind the drone's own accelerations (every start and stop of
the drone otherwise reads to a constant-velocity model as a change of the relative rate it must learn).

Samples are held zero-order: a sample at t_i is the speed from t_i until the next sample; before the first
sample the speed is the first sample's (there is no older knowledge); with no samples it is 0, which makes
the filter exactly the old relative constant-velocity filter.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

__all__ = ["OwnMotion", "forward_speed", "own_speed"]


class OwnMotion:
    """A short history of (t, forward speed m/s) samples, in time order."""

    def __init__(self, window: int = 256) -> None:
        self._t: deque[float] = deque(maxlen=max(2, int(window)))
        self._v: deque[float] = deque(maxlen=max(2, int(window)))

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        self._t.clear()
        self._v.clear()

    def add(self, t: float, speed_mps: float) -> bool:
        """Record the speed at t; a non-finite value or a time before the last sample is ignored (False)."""
        try:
            t, v = float(t), float(speed_mps)
        except (TypeError, ValueError):
            return False
        if not (math.isfinite(t) and math.isfinite(v)):
            return False
        if self._t and t < self._t[-1]:
            return False
        if self._t and t == self._t[-1]:
            self._v[-1] = v
            return True
        self._t.append(t)
        self._v.append(v)
        return True

    def speed_at(self, t: float) -> float:
        """The speed in force at t (0 with no samples)."""
        if not self._t:
            return 0.0
        i = bisect_right(self._t, t) - 1
        return self._v[max(i, 0)]

    def displacement(self, t0: float, t1: float) -> float:
        """Distance flown forward from t0 to t1 (t1 <= t0: 0), integrating the held samples."""
        if not self._t or not (t1 > t0):
            return 0.0
        ts, vs = self._t, self._v
        i = max(bisect_right(ts, t0) - 1, 0)
        total, a = 0.0, t0
        n = len(ts)
        while a < t1:
            b = ts[i + 1] if i + 1 < n else math.inf
            b = min(max(b, a), t1)
            total += vs[i] * (b - a)
            a = b
            i += 1
            if i >= n:
                total += vs[-1] * (t1 - a)
                break
        return total


def forward_speed(telemetry) -> float | None:
    """The drone's body-forward speed from telemetry's NED velocity and yaw, None when not usable."""
    if telemetry is None:
        return None
    try:
        vn, ve = float(telemetry.velocity[0]), float(telemetry.velocity[1])
        yaw = float(telemetry.yaw)
    except (TypeError, ValueError, IndexError, AttributeError):
        return None
    if not (math.isfinite(vn) and math.isfinite(ve) and math.isfinite(yaw)):
        return None
    return vn * math.cos(yaw) + ve * math.sin(yaw)


def own_speed(vip_filter, telemetry) -> bool:
    """Feed telemetry's forward speed, at telemetry's time, into `vip_filter.own_speed`; False when unusable."""
    v = forward_speed(telemetry)
    t = getattr(telemetry, "t", None)
    if v is None or t is None:
        return False
    return bool(vip_filter.own_speed(t, v))
