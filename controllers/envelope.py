"""The stopping envelope: the forward speed at which the drone can still stop before d_min on the TRUE distance.

Worst case: the VIP stops dead the moment a frame has been captured. The drone learns of it one
reaction time L later (capture -> command, the p95 of the measured latency, plus one frame interval
because the stop may happen just after a capture), flying on at v meanwhile; then the vehicle,
given a zero setpoint, needs S_stop(v) to stop. So the speed v allowed at distance d satisfies

    v * L + S_stop(v) + margin <= d - d_min.                                            (1)

Uplink blackout: while nothing we send reaches the autopilot it flies our last setpoint until its own
timeout T_hold runs out (ArduPilot GUID_TIMEOUT, PX4 COM_OF_LOSS_T; the link sets it at connect and the
firmware confirms it, drivers/mavlink_params.py), and only then stops. The worst case is the VIP stopping
just as the uplink goes dark, so the drone flies on at v for L + T_hold before its stop begins:

    v * (L + T_hold) + S_stop(v) + margin <= d - d_min.                                 (1')

(1') is (1) with L + T_hold in place of L, so every formula below holds with that sum as the latency;
`blackout_hold_s` gives T_hold and the mission adds it to the reaction time (one more term, no rule eased).

Stale track: (1) counts L from the capture of the frame the command acts on. Through a run of missed
detections the newest accepted capture is older, by the track's age a, and a VIP who stopped just after it is
seen no sooner than a frame after now, so the mission uses max(L, a + one frame + T_hold) as the latency
(`FollowMission.reaction_s(track)`; a lost track holds and has no envelope to size).

S_stop from the vehicle model: the autopilot's horizontal velocity loop is a first-order lag of time
constant tau whose deceleration is limited to a (vehicle.velocity_tau_s, vehicle.max_decel_mps2).
After a zero setpoint from speed v:  dv/dt = -min(v / tau, a).

* v <= a * tau: the lag never reaches the limit; v(t) = v e^(-t/tau), and S = integral v dt = v * tau.
* v >  a * tau: constant deceleration a until v has fallen to a * tau (distance (v^2 - (a tau)^2) / (2 a)),
  then the exponential tail from a * tau (distance a * tau * tau):

      S_stop(v) = v * tau                           for v <= a tau
      S_stop(v) = v^2 / (2 a) + a tau^2 / 2          for v >  a tau                        (2)

  (continuous at v = a tau, where both give a tau^2). The lag already contains its own slowdown, so no
  braking term is added on top of it.

  References: the first-order lag's step response v(t) = v e^(-t/tau) and its time constant (63 % of a
  step after tau), K. J. Astrom and R. M. Murray, "Feedback Systems", Princeton University Press 2008,
  chapter 5 (linear systems, step response); constant deceleration a from v to u covers (v^2 - u^2) / (2 a)
  (kinematics); tau and a are the real ArduCopter SITL's measured response (neo_flight/config_timing.py).

Solving (1) with (2) for the largest v (S_stop is increasing, so the bound is unique), with
R = d - d_min - margin:

      v_max = R / (L + tau)                                   if that is <= a tau
      v_max = a * (-L + sqrt(L^2 + (2 R - a tau^2) / a))        otherwise.
"""
from __future__ import annotations

import math
from collections import deque

__all__ = ["stop_distance", "envelope_speed", "required_room", "blackout_hold_s", "LatencyStats",
           "ENVELOPE_MARGIN_M"]

#: Distance kept in hand on top of (1): setpoint transport, the autopilot's own loop period, noise.
ENVELOPE_MARGIN_M = 0.15


def stop_distance(v: float, tau_s: float, max_decel: float) -> float:
    """S_stop(v): distance travelled after a zero setpoint from speed v >= 0 (equation 2)."""
    v = max(0.0, float(v))
    knee = max_decel * tau_s
    if v <= knee:
        return v * tau_s
    return v * v / (2.0 * max_decel) + 0.5 * max_decel * tau_s * tau_s


def required_room(v: float, latency_s: float, tau_s: float, max_decel: float,
                  margin_m: float = ENVELOPE_MARGIN_M) -> float:
    """Left side of (1): the distance beyond d_min needed to fly at v."""
    return max(0.0, v) * max(0.0, latency_s) + stop_distance(v, tau_s, max_decel) + margin_m


def envelope_speed(room_m: float, latency_s: float, tau_s: float, max_decel: float,
                   margin_m: float = ENVELOPE_MARGIN_M) -> float:
    """Largest forward speed v >= 0 satisfying (1) with `room_m` = d - d_min (0 when there is no room)."""
    r = room_m - margin_m
    if not math.isfinite(r) or r <= 0.0:
        return 0.0
    lat = max(0.0, latency_s)
    v = r / (lat + tau_s)
    if v <= max_decel * tau_s:
        return v
    disc = lat * lat + (2.0 * r - max_decel * tau_s * tau_s) / max_decel
    return max(0.0, max_decel * (-lat + math.sqrt(max(0.0, disc))))


def blackout_hold_s(link: object, configured_s: float | None) -> float:
    """T_hold of (1'): the firmware's hold on our last setpoint as the link's autopilot confirmed it
    (`setpoint_hold_s`), else the configured `link.guided_timeout_s` (0 when neither is known)."""
    for v in (getattr(link, "setpoint_hold_s", None), configured_s):
        if isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0:
            return float(v)
    return 0.0


class LatencyStats:
    """Running high percentile of measured latencies (capture -> command), over the last `window` samples.

    `value` is never below the latest sample, and is `prior_s` until the first sample arrives.
    """

    def __init__(self, window: int = 150, percentile: float = 95.0, prior_s: float = 0.0) -> None:
        self._samples: deque[float] = deque(maxlen=max(1, int(window)))
        self._q = float(percentile)
        self._prior = float(prior_s)
        self._cached: float | None = None
        self._latest = 0.0

    def add(self, latency_s: float) -> None:
        if latency_s is None or not math.isfinite(latency_s) or latency_s < 0.0:
            return
        self._samples.append(float(latency_s))
        self._latest = float(latency_s)
        self._cached = None

    @property
    def count(self) -> int:
        return len(self._samples)

    @property
    def value(self) -> float:
        if not self._samples:
            return self._prior
        if self._cached is None:
            xs = sorted(self._samples)
            k = (len(xs) - 1) * self._q / 100.0
            lo = int(math.floor(k))
            hi = min(lo + 1, len(xs) - 1)
            self._cached = xs[lo] + (xs[hi] - xs[lo]) * (k - lo)
        return max(self._cached, self._latest)
