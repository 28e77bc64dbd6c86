"""VIP distance filter: constant-velocity Kalman filter on (d, d_dot) built on filterpy.

One filter state, one update per VIP measurement source (Regression, Neo, Geometric) with
its own noise, chi-square gating, predict-only coasting and a `nearest` distance that
governs every d_min rule (DESIGN.md, Control).

Timestamps: every source of one frame carries the frame's capture time, so a measurement
at the filter's current time is applied with dt = 0; a measurement older than the filter
time (out of order) or a second one of the same source at the same time (duplicate) is
rejected and counted. The filter never predicts with a negative dt.

The drone's own motion (`own_speed`, body-forward speed from telemetry) is a known input of the process
model (controllers/own_motion.py): the second state is then the VIP's own speed u along the line of sight,
d_dot = u - v_own, and a prediction moves d by u dt minus the distance the drone itself flew. Without
own-speed samples v_own = 0 and the filter is the plain relative constant-velocity filter. `VipTrack.rate`
is always d_dot at the track's time.
"""
from __future__ import annotations

import logging
import math
from collections import Counter, deque
from typing import Iterable, Mapping

import numpy as np
from filterpy.kalman import KalmanFilter

from controllers.height_doubt import HEIGHT_SOURCES, HeightDoubt, may_read_far
from controllers.own_motion import OwnMotion
from neo_flight.config import FilterConfig, checked_section
from neo_flight.errors import InvalidInputError
from neo_flight.types import VIP_SOURCES, VipMeasurement, VipTrack

__all__ = ["VipFilter", "REJECT_REASONS", "process_noise", "NEAREST_SMOOTH_S", "NEAREST_DISAGREE_M"]

log = logging.getLogger(__name__)

#: `nearest` averages each source's readings of the last this many seconds (each moved to the query time),
#: not its latest reading alone: the minimum over sources of single noisy readings is biased near by about
#: one noise sigma (a -0.12 m median and -0.44 m p5 under the realistic profile at 3-4 m), and that bias,
#: not the VIP, then holds the drone back. A source that reads near for longer than this window reads near
#: in full; a single near reading still pulls its source's value down by its share of the window.
NEAREST_SMOOTH_S = 0.2

#: When `nearest` reads this far below the filtered distance the sources disagree, and the filter's VIP speed
#: may be the far sources drifting (a bending VIP's box shrinks: the box sources read the VIP walking away).
#: The same 0.3 m at which the follow controller stops trusting the fused rate (controllers/follow.py,
#: NEAREST_TRUST_M).
NEAREST_DISAGREE_M = 0.3
#: While they disagree, each source's readings move to the query time no faster than the source's own readings
#: do: the least-squares slope of its readings of the last this many seconds, floored at no relative motion
#: (15 frames at 30 FPS: about 0.2 m/s of noise at 0.1 m a reading).
NEAREST_RATE_S = 0.5


#: Why a measurement can be rejected (the second half of each `rejected` key).
REJECT_REASONS = (
    "non_finite",  # NaN/inf distance
    "negative",  # distance <= 0
    "bad_time",  # NaN/inf timestamp
    "bad_variance",  # variance given but not finite and > 0
    "out_of_order",  # older than the filter time
    "duplicate",  # same source twice at one timestamp
    "gate",  # outside the chi-square gate
    "not_vip",  # cannot initialise / re-initialise on someone who is not the identified VIP
)

_H = np.array([[1.0, 0.0]])


def process_noise(dt: float, accel_psd: float) -> np.ndarray:
    """Discretised continuous white-acceleration noise for (d, d_dot) over dt.

    Continuous white noise acceleration model: d_ddot = w(t), w white with power spectral density
    q = `accel_psd` (m^2/s^3). With the transition F(t) = [[1, t], [0, 1]] and noise gain G = [0, 1]^T,

        Q(dt) = integral_0^dt F(t) G q G^T F(t)^T dt = q * [[dt^3 / 3, dt^2 / 2],
                                                             [dt^2 / 2, dt      ]]

    so the distance's variance grows as q dt^3 / 3 and the rate's as q dt. Reference: Y. Bar-Shalom,
    X. R. Li, T. Kirubarajan, "Estimation with Applications to Tracking and Navigation", Wiley 2001,
    section 6.2.2 (continuous white noise acceleration model); R. Labbe, "Kalman and Bayesian Filters in
    Python", chapter 7 (filterpy's Q_continuous_white_noise).

    Same matrix as filterpy.common.Q_continuous_white_noise(2, dt, accel_psd), written out
    because that helper builds it through block_diag, which costs more than the update itself.
    """
    dt2 = dt * dt
    return accel_psd * np.array([[dt2 * dt / 3.0, dt2 / 2.0], [dt2 / 2.0, dt]])


class VipFilter:
    """Kalman filter of the drone-to-VIP distance with per-source noise and gating.

    `nearest` (see `track`) is the smallest credible recent reading among the sources: for each
    source whose latest reading is within `nearest_window_s`, the mean of its readings over the
    `NEAREST_SMOOTH_S` before that latest one, each moved to the query time with the filter's
    rate and not below `nearest_floor_ratio` x the filtered distance. Readings the
    gate rejected still count there when they are closer than the filter, because a bent or
    seated VIP makes the box sources (and so the fused value) read too far while Neo reads
    near; only implausibly small readings (below the floor) are ignored. Readings passed with
    is_vip=False count too (conservative: the d_min rules then keep clear of them as well).

    The height sources' doubt and the stopped-VIP witness (`stop_witness`) are controllers/height_doubt.py's: while
    the heights are in doubt (a bend, a sit, the posture check sees it), `nearest` also counts where the VIP would
    be had they stopped when the doubt began.

    Neo in `nearest` (`nearest_neo`): with "always" it counts like every source. With "corroborated" it counts
    unless a height source (Regression, Geometric) and the vest width both have recent readings and the height
    sources have not been in doubt for `neo_doubt_hold_s`. With "unwitnessed" (the default) it counts only
    where neither kind of box source stands nor a witness: while a height source or the width has no recent
    readings, or while the heights are in doubt (and not `neo_doubt_consecutive` frames clear again) with no
    stopped-VIP witness anchored. A real monocular network
    is off by 20-35 % for seconds (issue 14): as one vote in a minimum it held the drone out of the band on a
    VIP the three box sources agreed on, and through bends and sits it read 0.5-1 m short or 0.8 m far by
    chance, no witness either way. The residual risk (a posture that fools both kinds unflagged) is stated in
    the README.

    When the sources disagree (`nearest` more than NEAREST_DISAGREE_M below the filtered distance) a source's
    readings are moved to the query time no faster than they move themselves (NEAREST_RATE_S): the filter's
    VIP speed may then be the far sources' drift, and moving a near reading away with it undid the near reading.
    """

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.config = checked_section(config or FilterConfig(), "filter")
        self._variances = {
            "regression": self.config.variance_regression,
            "neo": self.config.variance_neo,
            "geometric": self.config.variance_geometric,
            "vest_width": self.config.variance_vest_width,
        }
        self.rejected: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.reinits = 0
        #: The drone's own forward speed (known input; kept across `reset`: it is telemetry, not the track).
        self.own = OwnMotion()
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Forget the track (counters are kept; `clear_counters` drops them)."""
        self._kf = KalmanFilter(dim_x=2, dim_z=1)
        self._kf.H = _H.copy()
        self._initialised = False
        self._t: float | None = None
        self._last_accept_t: float | None = None
        self._last_t_by_source: dict[str, float] = {}
        self._consecutive_rejects: dict[str, int] = {}
        #: source -> its recent credible-candidate readings (t, distance), oldest first (for `nearest`).
        self._recent: dict[str, deque[tuple[float, float]]] = {}
        self._bearing = 0.0
        #: The height sources' doubt and the stopped-VIP witness.
        self._doubt = HeightDoubt(self.config)

    def clear_counters(self) -> None:
        self.rejected.clear()
        self.accepted.clear()
        self.reinits = 0

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def time(self) -> float | None:
        """The filter's current time (last predict or update), None before the first."""
        return self._t

    def rejected_by_source(self) -> dict[str, int]:
        out: Counter[str] = Counter()
        for key, n in self.rejected.items():
            out[key.split(":", 1)[0]] += n
        return dict(out)

    def rejected_by_reason(self) -> dict[str, int]:
        out: Counter[str] = Counter()
        for key, n in self.rejected.items():
            out[key.split(":", 1)[1]] += n
        return dict(out)

    # ------------------------------------------------------------------ filter steps

    def own_speed(self, t: float, speed_mps: float) -> bool:
        """Tell the filter the drone's own forward speed (body x, m/s) at t; False when ignored (bad/old)."""
        return self.own.add(t, speed_mps)

    def predict(self, t: float) -> None:
        """Advance the state to time t; an earlier or equal t changes nothing (never dt < 0)."""
        t = float(t)
        if not math.isfinite(t) or not self._initialised or self._t is None:
            return
        dt = t - self._t
        if dt <= 0.0:
            return
        self._kf.predict(F=np.array([[1.0, dt], [0.0, 1.0]]), Q=process_noise(dt, self.config.accel_psd))
        self._kf.x[0, 0] -= self.own.displacement(self._t, t)
        self._t = t

    def update(
        self,
        t: float,
        distance: float,
        source: str,
        variance: float | None = None,
        *,
        is_vip: bool = True,
    ) -> bool:
        """Apply one measurement of `source` taken at t; returns True when it was accepted.

        Bad values, stale or duplicate timestamps and gated outliers are counted in
        `rejected[f"{source}:{reason}"]` and dropped. Unknown sources raise InvalidInputError
        (a wiring mistake, not a flight condition).
        """
        checked = self._checked(t, distance, source, variance)
        if isinstance(checked, str):
            return self._reject(source, checked)
        t, z, r = checked
        self._last_t_by_source[source] = t

        if not self._initialised or self._status_at(t) == "lost":
            if not is_vip:
                return self._reject(source, "not_vip")
            self._initialise(t, z, r)
            self.accepted[source] += 1
            self._remember(source, t, z)
            return True

        self.predict(t)
        x = self._kf.x
        p = self._kf.P
        innovation = z - x[0, 0]
        s = p[0, 0] + r
        if innovation * innovation > self.config.gate_chi2 * s:
            # Remember closer-than-filter readings for `nearest` (see class docstring).
            if innovation < 0.0:
                self._remember(source, t, z)
            # Only the identified VIP's readings build up to a re-initialisation: a stranger
            # in view must never pull the track over to themselves.
            if is_vip:
                self._consecutive_rejects[source] = self._consecutive_rejects.get(source, 0) + 1
                if self._all_sources_persistently_rejected():
                    log.info("VIP filter re-initialised on %s = %.2f m after persistent gate rejections", source, z)
                    self.reinits += 1
                    self._initialise(t, z, r)
                    self.accepted[source] += 1
                    return True
            return self._reject(source, "gate")
        self._kf.update(z, R=r)
        self._consecutive_rejects.clear()
        self._last_accept_t = t
        self.accepted[source] += 1
        self._remember(source, t, z)
        return True

    def _checked(self, t: float, distance: float, source: str,
                 variance: float | None) -> tuple[float, float, float] | str:
        """(t, distance, variance) of a usable measurement, else the REJECT_REASONS entry it fails."""
        if source not in self._variances:
            raise InvalidInputError(f"unknown VIP measurement source {source!r}; expected one of {VIP_SOURCES}")
        try:
            t = float(t)
            z = float(distance)
        except (TypeError, ValueError):
            return "non_finite"
        if not math.isfinite(t):
            return "bad_time"
        if not math.isfinite(z):
            return "non_finite"
        if z <= 0.0:
            return "negative"
        if variance is None:
            r = self._variances[source]
        else:
            try:
                r = float(variance)
            except (TypeError, ValueError):
                return "bad_variance"
            if not (math.isfinite(r) and r > 0.0):
                return "bad_variance"
        if self._t is not None and t < self._t:
            return "out_of_order"
        last = self._last_t_by_source.get(source)
        if last is not None and t <= last:
            return "duplicate"
        return t, z, r

    def update_measurements(
        self, t: float, measurements: Iterable[VipMeasurement], *, is_vip: bool = True
    ) -> VipTrack:
        """Apply every source of one frame (time t), set the VIP bearing, return the track at t.

        Measurements flagged `reliable=False` (bent, seated, truncated box) are fused with their
        variance scaled by `unreliable_variance_scale`; they still count for `nearest`. While the heights
        are in doubt (controllers/height_doubt.py) and the frame has another source (the width, Neo), a
        height reading that may read far has its variance scaled by `doubt_variance_scale` too: through a
        bend they read 0.5-2 m far for seconds and pulled the state with them, and at the stand-up the
        state's rate turned negative while the VIP walked off (`adversarial` seed 5, realistic). A reading
        on a depth map `depth_age_s` old gets variance + (depth_age_sigma_mps * age)^2.
        """
        bearings = []
        measurements = list(measurements)
        state = (self._t, float(self._kf.x[0, 0]), float(self._kf.x[1, 0])) \
            if self._initialised and self._t is not None else None
        self._doubt.note(t, measurements, is_vip, state)
        # heights in doubt beside another source: their flagged readings hardly move the state (docstring)
        doubting = self._doubt.in_doubt(t) and any(m.source not in HEIGHT_SOURCES for m in measurements)
        for m in measurements:
            var = m.variance
            if not m.reliable:
                base = var if var is not None else self._variances.get(m.source, 1.0)
                var = base * self.config.unreliable_variance_scale
            if doubting and m.source in HEIGHT_SOURCES and may_read_far(m):
                base = var if var is not None else self._variances.get(m.source, 1.0)
                var = base * self.config.doubt_variance_scale
            age = getattr(m, "depth_age_s", 0.0) or 0.0
            if age > 0.0 and math.isfinite(age):
                # a reading on a stale depth map: the VIP may have moved since that map's frame
                base = var if var is not None else self._variances.get(m.source, 1.0)
                var = base + (self.config.depth_age_sigma_mps * age) ** 2
            accepted = self.update(m.t, m.distance, m.source, var, is_vip=is_vip)
            if accepted and math.isfinite(m.bearing):
                bearings.append(float(m.bearing))
        if bearings:
            self._bearing = float(np.median(bearings))
        # track(t), not predict(t): the filter stays at the measurement time, so a later frame
        # whose capture time precedes t is not rejected as out of order.
        return self.track(t)

    # ------------------------------------------------------------------ output

    def track(self, t: float | None = None) -> VipTrack:
        """The track predicted to time t (default: filter time) without changing the filter."""
        snapshot = dict(self.rejected)
        if not self._initialised or self._t is None:
            tt = float(t) if t is not None else (self._t if self._t is not None else 0.0)
            return VipTrack(tt, math.nan, 0.0, math.inf, "lost", math.inf, None, self._bearing, snapshot)
        x = self._kf.x[:, 0]
        p = self._kf.P
        tq = self._t if t is None or not math.isfinite(float(t)) else max(float(t), self._t)
        dt = tq - self._t
        if dt > 0.0:
            f = np.array([[1.0, dt], [0.0, 1.0]])
            x = f @ x
            p = f @ p @ f.T + process_noise(dt, self.config.accel_psd)
            x = x - np.array([self.own.displacement(self._t, tq), 0.0])
        u = float(x[1])
        d, rate, var = float(x[0]), u - self.own.speed_at(tq), float(p[0, 0])
        age = tq - self._last_accept_t if self._last_accept_t is not None else math.inf
        status = self._status(age, var)
        return VipTrack(tq, d, rate, var, status, age, self._nearest(tq, d, u), self._bearing, snapshot, u)

    # ------------------------------------------------------------------ internals

    def _status(self, age: float, variance: float) -> str:
        if age > self.config.t_lost or variance > self.config.max_variance:
            return "lost"
        if age > self.config.t_coast:
            return "coasting"
        return "tracking"

    def _status_at(self, t: float) -> str:
        """Status the track would have at t >= filter time (cheap: no VipTrack built)."""
        if not self._initialised or self._t is None or self._last_accept_t is None:
            return "lost"
        dt = max(0.0, t - self._t)
        p = self._kf.P
        var = p[0, 0] + 2.0 * dt * p[0, 1] + dt * dt * p[1, 1] + self.config.accel_psd * dt**3 / 3.0
        return self._status(t - self._last_accept_t, float(var))

    def _initialise(self, t: float, z: float, r: float) -> None:
        # d_dot = 0 at the start (u = the drone's own speed), as the relative filter always assumed
        self._kf.x = np.array([[z], [self.own.speed_at(t)]])
        self._kf.P = np.array([[r, 0.0], [0.0, self.config.initial_rate_variance]])
        self._initialised = True
        self._t = t
        self._last_accept_t = t
        self._consecutive_rejects.clear()
        # Readings from before a (re)initialisation describe another state of affairs.
        self._recent = {k: deque(r for r in v if r[0] >= t) for k, v in self._recent.items()}
        self._doubt.forget_states()

    def _neo_left_out(self, t: float, live: set[str]) -> bool:
        """Whether `nearest` leaves Neo out at t (class doc, `nearest_neo`)."""
        c = self.config
        if c.nearest_neo == "always" or "vest_width" not in live or not live.intersection(HEIGHT_SOURCES):
            return False
        doubt = self._doubt
        if c.nearest_neo == "unwitnessed":
            # heights positively clear again (the run that releases a witness) end the doubt for Neo too
            return not doubt.in_doubt(t) or doubt.clear or doubt.anchored
        return not doubt.in_doubt(t)

    def _all_sources_persistently_rejected(self) -> bool:
        # "Every source" = every source that has reported since the last accepted update;
        # a source that is not running (e.g. Neo disabled) cannot veto a re-initialisation.
        counts = self._consecutive_rejects.values()
        return bool(counts) and min(counts) >= self.config.reinit_after

    def _remember(self, source: str, t: float, z: float) -> None:
        q = self._recent.setdefault(source, deque())
        q.append((t, z))
        while q and q[0][0] < t - max(NEAREST_SMOOTH_S, NEAREST_RATE_S):
            q.popleft()

    def _nearest(self, t: float, d: float, vip_speed: float) -> float | None:
        """Smallest over sources of the source's mean recent reading at t (class doc, `NEAREST_SMOOTH_S`)."""
        window = self.config.nearest_window_s
        live = {k for k, r in self._recent.items() if r and 0.0 <= t - r[-1][0] <= window}
        if self._neo_left_out(t, live):
            live.discard("neo")
        best = self._smallest(t, d, vip_speed, live)
        if best is not None and d - best > NEAREST_DISAGREE_M:
            best = self._smallest(t, d, vip_speed, live, own_rate=True)
        witness = self._doubt.witness(t, self.own.displacement)
        if witness is not None and witness >= self.config.nearest_floor_ratio * d and (best is None or witness < best):
            best = witness
        return best

    def _smallest(self, t: float, d: float, vip_speed: float, sources: Iterable[str],
                  own_rate: bool = False) -> float | None:
        """The smallest over `sources` of the mean of its readings of its last NEAREST_SMOOTH_S, each moved to
        t with the VIP at `vip_speed` and the drone's own flight; readings below the floor are not credible."""
        floor = self.config.nearest_floor_ratio * d
        best: float | None = None
        for source in sources:
            readings = self._recent[source]
            t_last = readings[-1][0]
            cap = _slope(readings, t_last - NEAREST_RATE_S) if own_rate else None
            moved = []
            for t_i, z in readings:
                if t_i < t_last - NEAREST_SMOOTH_S:
                    continue
                # Move the reading to the query time: the VIP's speed less the drone's own flight (while the
                # sources disagree, at most as fast as this source's own readings move).
                step = vip_speed * (t - t_i) - self.own.displacement(t_i, t)
                if cap is not None:
                    step = min(step, max(0.0, cap) * (t - t_i))
                z_now = z + step
                if z_now >= floor:
                    moved.append(z_now)
            if moved:
                z_mean = sum(moved) / len(moved)
                if best is None or z_mean < best:
                    best = z_mean
        return best

    def _reject(self, source: str, reason: str) -> bool:
        self.rejected[f"{source}:{reason}"] += 1
        log.debug("VIP %s measurement rejected: %s", source, reason)
        return False

    def counters(self) -> Mapping[str, int]:
        """All rejection counters, `source:reason` -> count."""
        return dict(self.rejected)


def _slope(readings: Iterable[tuple[float, float]], since: float) -> float:
    """Least-squares slope (m/s) of the (t, z) readings at or after `since`; 0 (no relative motion) with fewer
    than 5 readings or no time spread."""
    pts = [(t, z) for t, z in readings if t >= since]
    if len(pts) < 5:
        return 0.0
    n = len(pts)
    mt = sum(t for t, _ in pts) / n
    mz = sum(z for _, z in pts) / n
    stt = sum((t - mt) ** 2 for t, _ in pts)
    if stt <= 1e-12:
        return 0.0
    return sum((t - mt) * (z - mz) for t, z in pts) / stt
