"""Follow controller: distance hold in [d_min, d_max], FoV-constrained height, yaw centring.

Returns a `VelocityCommand` in body FRD (vx forward = towards the VIP, who walks ahead of the
drone facing away from it; vz down positive; yaw_rate positive clockwise seen from above).
Hard rules, applied after the control law so no gain setting can break them:

- governing distance (`VipTrack.governing_distance`) below d_min: never a forward component;
  back off at <= backoff_speed for at most backoff_max_m of retreat (integrated from the
  commanded speed and time), then hold until back in band;
- an empty FoV band at the governing distance: back off the same way, hold altitude;
- any reverse motion is blind (one front camera), so vx >= -backoff_speed always;
- the distance hold follows the nearest source when it reads well below the fused value;
- forward speed never exceeds the braking envelope sqrt(2 * max_accel * (d_gov - d_min - 0.1 m)), so the
  drone can stop before d_min even if the VIP stops dead;
- nor the stopping envelope (controllers/envelope.py): v * reaction + S_stop(v) + margin <= d_gov - d_min,
  with the measured reaction time (latency p95 + a frame) and the vehicle's lag and braking limit;
  the distance hold then aims further back (up to d_max - TARGET_BAND_MARGIN_M) where the envelope
  needs more room to follow the VIP at their own speed;
- no reverse (blind) command from the distance hold while the held distance is within REVERSE_DEADBAND_M
  below d_target and the VIP is not approaching (their speed, track rate + own speed, above
  APPROACH_SPEED_MPS): the band allows it, and a drone backing on perception noise is late when the VIP
  sets off (the d_min back-off above is unaffected);
- `coasting` for longer than coast_grace_s: zero horizontal speed, hold altitude;
- `lost`: a hold command that says so (the supervisor decides about landing).
"""
from __future__ import annotations

import math

from controllers.envelope import envelope_speed, required_room
from neo_flight.config import FlightConfig, FollowConfig, VehicleConfig, validate_section
from neo_flight.errors import ConfigError
from neo_flight.geometry import camera_vfov_rad, follow_line, follow_line_problems, offset_band
from neo_flight.types import CameraIntrinsics, Telemetry, VelocityCommand, VipTrack

__all__ = ["offset_band", "FollowController", "target_offset"]

#: The retreat budget is refilled only once the governing distance is this far above d_min,
#: so noise around d_min cannot refill it on every frame.
RESET_HYSTERESIS_M = 0.1
#: The distance hold uses min(fused, governing + this): when the nearest source reads well below
#: the fused value (a bent VIP's box sources read far), the hold follows the nearest source
#: instead of closing in on a distance that is not there; within this margin the smooth fused
#: value is used and the raw sources' noise stays out of the command.
NEAREST_TRUST_M = 0.3
#: Distance kept in hand by the braking envelope for latency and the vehicle's response lag.
ENVELOPE_MARGIN_M = 0.1
#: The envelope may move the distance target back, but never closer than this to d_max.
TARGET_BAND_MARGIN_M = 0.35
#: Gain of the lag compensation on (v_des - measured speed): a tau loop then responds in tau / (1 + gain).
LAG_GAIN = 1.5
#: No reverse (blind) command while the VIP is not approaching and the held distance is at most this far
#: inside d_target: the band allows it, and a drone backing on noise is late when the VIP sets off. 0.8 m
#: (down to 2.2 m held, the d_min back-off below 2.0 m unaffected): a VIP who stops at a kerb is often met
#: at 2.3-2.5 m, and a drone still backing there at 0.5 m/s needs the firmware's 0.35 s dead time and its
#: lag to turn round when the VIP walks off (`default` ideal, 20 s: band 0.92 with 0.5 m, 0.96 with 0.8 m).
REVERSE_DEADBAND_M = 0.8
#: The VIP counts as approaching below this own speed (m/s, negative = walking towards the drone).
APPROACH_SPEED_MPS = -0.3
#: Longest time step the slew limits accept (a stalled loop must not allow a huge jump).
MAX_SLEW_DT_S = 0.5


def target_offset(d: float, follow: FollowConfig, vfov_rad: float, pitch_rad: float = 0.0) -> float:
    """h' on the follow line at distance d, clamped into `offset_band(d)`.

    The line joins (h_near, d_min) and (h_far, d_max) (extrapolated outside). Where the band is
    empty the unclamped line value is returned; the controller does not fly to it (it backs off).
    """
    h_near, h_far = follow_line(follow, vfov_rad, pitch_rad)
    s = (d - follow.d_min) / (follow.d_max - follow.d_min)
    h = h_near + s * (h_far - h_near)
    lo, hi = offset_band(d, vfov_rad, pitch_rad, follow.vip_height_m, follow.visible_fraction)
    if lo > hi:
        return h
    return min(max(h, lo), hi)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _slew(target: float, previous: float, max_step: float) -> float:
    return _clamp(target, previous - max_step, previous + max_step)


class FollowController:
    """Distance/height/yaw follow law with hard safety rules (see module docstring).

    Give the camera either as `vfov_rad` (+ `pitch_rad`) or as `intrinsics` (its vfov is used).
    """

    def __init__(
        self,
        config: FollowConfig | None = None,
        *,
        vfov_rad: float | None = None,
        pitch_rad: float = 0.0,
        intrinsics: CameraIntrinsics | None = None,
        vehicle: VehicleConfig | None = None,
    ) -> None:
        self.config = config or FollowConfig()
        self.vehicle = vehicle or VehicleConfig()
        if vfov_rad is None:
            if intrinsics is None:
                raise ConfigError("FollowController needs the camera: pass vfov_rad or intrinsics")
            vfov_rad = intrinsics.vfov_rad
        if not (math.isfinite(vfov_rad) and 0.0 < vfov_rad < math.pi):
            raise ConfigError(f"FollowController: vfov_rad must lie in (0, pi), got {vfov_rad}")
        if not (math.isfinite(pitch_rad) and abs(pitch_rad) <= 0.5 * math.pi):
            raise ConfigError(f"FollowController: pitch_rad must lie in [-pi/2, pi/2], got {pitch_rad}")
        self.vfov_rad = float(vfov_rad)
        self.pitch_rad = float(pitch_rad)
        problems = validate_section(self.config, "follow") + validate_section(self.vehicle, "vehicle")
        if not problems:
            problems += follow_line_problems(self.config, self.vfov_rad, self.pitch_rad)
        if problems:
            raise ConfigError(problems, "FollowController")
        self.h_near, self.h_far = follow_line(self.config, self.vfov_rad, self.pitch_rad)
        self.reset()

    @classmethod
    def from_config(cls, cfg: FlightConfig) -> "FollowController":
        """The controller of a flight: its `follow` and `vehicle` sections and the camera's vertical FoV and pitch."""
        return cls(cfg.follow, vfov_rad=camera_vfov_rad(cfg.camera), pitch_rad=cfg.camera.pitch_rad,
                   vehicle=cfg.vehicle)

    def reset(self) -> None:
        """Forget the integrator, slew history, retreat budget and coasting timer."""
        self._integral = 0.0
        self._last_t: float | None = None
        self._last_dt = 0.0
        self._last = VelocityCommand.zero()
        self._vdes = 0.0  # the forward speed the vehicle should have (acceleration-limited)
        self._retreat_m = 0.0
        self._coasting_since: float | None = None

    @property
    def retreat_m(self) -> float:
        """Retreat commanded since the VIP was last back in band, m."""
        return self._retreat_m

    # ------------------------------------------------------------------ geometry

    def band(self, d: float) -> tuple[float, float]:
        """The admissible h' interval at distance d (lo > hi: empty)."""
        c = self.config
        return offset_band(d, self.vfov_rad, self.pitch_rad, c.vip_height_m, c.visible_fraction)

    def target_offset(self, d: float) -> float:
        """h' the controller aims for at distance d (line clamped into the band)."""
        return target_offset(d, self.config, self.vfov_rad, self.pitch_rad)

    def target_altitude(self, d: float) -> float:
        """Drone height above the VIP's ground the controller aims for at distance d."""
        return self.config.vip_height_m + self.target_offset(d)

    # ------------------------------------------------------------------ control

    def update(self, track: VipTrack, bearing_rad: float, telemetry: Telemetry | None,
               reaction_s: float = 0.0) -> VelocityCommand:
        """One command from the VIP track, the VIP's bearing (rad, + right) and telemetry (may be None).

        `track` should be predicted to the command time; `reaction_s` is the time from a frame's
        capture until a command can act on it (the app passes latency p95 + one frame interval).
        """
        c = self.config
        t = float(track.t) if math.isfinite(track.t) else (self._last_t or 0.0)
        dt = 0.0 if self._last_t is None else _clamp(t - self._last_t, 0.0, MAX_SLEW_DT_S)
        # Retreat integrates the previous command over the time it was in force.
        self._retreat_m += max(0.0, -self._last.vx) * dt
        self._last_t = t
        if dt > 0.0:
            self._last_dt = dt

        held = self._status_hold(track, t)
        if held is not None:
            return held

        d = float(track.distance)
        gov = float(track.governing_distance)
        if not math.isfinite(gov):
            gov = d
        lo, hi = self.band(gov)
        band_empty = lo > hi
        if gov >= c.d_min + RESET_HYSTERESIS_M and not band_empty:
            self._retreat_m = 0.0

        yaw = self._yaw(bearing_rad)
        step = c.max_accel * dt

        if gov < c.d_min or band_empty:
            return self._backoff(t, gov, band_empty, yaw, step, telemetry)

        # Forward PID on (d - d_target): derivative on measurement is the filter's rate.
        d_hold, rate = self._held_distance(d, gov, track.rate)
        v_drone = self._forward_speed(telemetry)
        v_vip = rate + v_drone
        err = d_hold - self.target_distance(v_vip, reaction_s)
        raw = c.kp * err + c.ki * self._integral + c.kd * rate + c.feed_forward * v_vip
        lo_vx, hi_vx, envelope = self._speed_limits(d_hold, gov, v_vip, reaction_s)
        # The acceleration limit shapes the speed the VEHICLE should have (v_des); the command adds a
        # lag compensation on the measured speed so a slow velocity loop still follows v_des.
        vdes = _clamp(_slew(raw, self._vdes, step), lo_vx, hi_vx)
        vx = _clamp(vdes + self._lag_compensation(vdes, telemetry), lo_vx if vdes < 0.0 else 0.0, hi_vx)
        # Conditional integration: no wind-up while a speed or slew limit holds the output back.
        saturated = (vdes < raw and err > 0.0) or (vdes > raw and err < 0.0)
        if not saturated and dt > 0.0:
            self._integral = _clamp(self._integral + err * dt, -c.integral_limit, c.integral_limit)
        vz = self._vz(gov, telemetry, step)
        reason = "follow" if track.status == "tracking" else "coasting: predict"
        if vx == envelope and envelope < c.max_speed:
            reason += " (braking envelope)"
        out = self._emit(VelocityCommand(vx, 0.0, vz, yaw, t=t, reason=reason))
        self._vdes = vdes
        return out

    @staticmethod
    def _held_distance(d: float, gov: float, rate: float) -> tuple[float, float]:
        """(distance the hold follows, its rate): the nearest source when it reads well below the fused d."""
        d_hold = min(d, gov + NEAREST_TRUST_M)
        if d_hold < d:
            # The sources disagree: the fused rate may be the box sources drifting (a VIP bending),
            # not the VIP walking away, so it must not pull the drone forward.
            rate = min(rate, 0.0)
        return d_hold, rate

    def _speed_limits(self, d_hold: float, gov: float, v_vip: float, reaction_s: float) -> tuple[float, float, float]:
        """(lowest, highest forward speed, braking envelope) while following: the envelopes of the module
        docstring cap the forward speed; the reverse deadband forbids backing on noise."""
        c = self.config
        envelope = min(math.sqrt(2.0 * c.max_accel * max(0.0, gov - c.d_min - ENVELOPE_MARGIN_M)),
                       self.stop_envelope(gov, reaction_s))
        hi_vx = min(c.max_speed, envelope)
        lo_vx = -c.backoff_speed
        if d_hold >= c.d_target - REVERSE_DEADBAND_M and v_vip > APPROACH_SPEED_MPS:
            lo_vx = 0.0
        return lo_vx, hi_vx, envelope

    def _status_hold(self, track: VipTrack, t: float) -> VelocityCommand | None:
        """The hold command of a lost track, or of one coasting beyond coast_grace_s; None: fly on."""
        if track.status == "lost" or not math.isfinite(track.distance):
            self._coasting_since = None
            return self._emit(VelocityCommand.zero(t, reason="lost: hold"), hard_stop=True)
        if track.status == "coasting":
            if self._coasting_since is None:
                self._coasting_since = t
            if t - self._coasting_since > self.config.coast_grace_s:
                self._integral = 0.0
                return self._emit(VelocityCommand.zero(t, reason="coasting: hold"), hard_stop=True)
        else:
            self._coasting_since = None
        return None

    def _backoff(self, t: float, gov: float, band_empty: bool, yaw: float, step: float,
                 telemetry: Telemetry | None) -> VelocityCommand:
        """Governing distance below d_min, or no admissible height: retreat at <= backoff_speed until
        backoff_max_m of retreat is used up, then hold (never a forward component)."""
        c = self.config
        self._integral = 0.0
        why = (f"FoV band empty at {gov:.2f} m" if band_empty
               else f"nearest {gov:.2f} m < d_min {c.d_min:.2f} m")
        remaining = c.backoff_max_m - self._retreat_m
        if remaining <= 1e-9:
            vx = 0.0
            reason = f"backoff limit: retreated {self._retreat_m:.2f} m, hold ({why})"
        else:
            speed = c.backoff_speed
            if self._last_dt > 0.0:
                # Do not let the next interval overrun the retreat budget.
                speed = min(speed, remaining / self._last_dt)
            vx = _slew(-speed, min(self._last.vx, 0.0), step)
            if self._last_dt > 0.0:
                # the retreat bound is a hard rule: it beats the slew limit
                vx = max(vx, -remaining / self._last_dt)
            reason = f"backoff: {why}"
        vz = 0.0 if band_empty else self._vz(gov, telemetry, step)
        vx = _clamp(vx, -c.backoff_speed, 0.0)
        return self._emit(VelocityCommand(vx, 0.0, vz, yaw, t=t, reason=reason))

    # ------------------------------------------------------------------ envelope

    def stop_envelope(self, d_gov: float, reaction_s: float) -> float:
        """Largest forward speed from which the drone stops before d_min (controllers/envelope.py)."""
        v = self.vehicle
        return envelope_speed(d_gov - self.config.d_min, reaction_s, v.velocity_tau_s, v.max_decel_mps2)

    def target_distance(self, v_vip: float, reaction_s: float) -> float:
        """d_target, moved back as far as following at the VIP's speed v_vip needs (at most d_max - margin)."""
        c, v = self.config, self.vehicle
        if not math.isfinite(v_vip) or v_vip <= 0.0:
            return c.d_target
        need = c.d_min + required_room(v_vip, reaction_s, v.velocity_tau_s, v.max_decel_mps2)
        return max(c.d_target, min(need, c.d_max - TARGET_BAND_MARGIN_M))

    def _lag_compensation(self, vdes: float, telemetry: Telemetry | None) -> float:
        """LAG_GAIN x (v_des - measured forward speed), at most tau x max_accel either way; 0 without telemetry.

        A first-order velocity loop of time constant tau driven by v_des + K (v_des - v) responds with
        tau / (1 + K); the bound is the command a lag of tau needs to accelerate at max_accel.
        """
        v = self._measured_forward_speed(telemetry)
        if v is None:
            return 0.0
        bound = self.vehicle.velocity_tau_s * self.config.max_accel
        return _clamp(LAG_GAIN * (vdes - v), -bound, bound)

    # ------------------------------------------------------------------ parts

    def _yaw(self, bearing_rad: float) -> float:
        if not math.isfinite(bearing_rad):
            return 0.0
        m = self.config.max_yaw_rate
        return _clamp(self.config.yaw_kp * bearing_rad, -m, m)

    def _vz(self, d_gov: float, telemetry: Telemetry | None, step: float) -> float:
        """Down-positive speed towards the target height; 0 without a usable altitude."""
        if telemetry is None or not math.isfinite(telemetry.altitude):
            return 0.0
        c = self.config
        up_error = self.target_altitude(d_gov) - telemetry.altitude
        vz = _clamp(-c.kp_alt * up_error, -c.max_vz, c.max_vz)
        return _clamp(_slew(vz, self._last.vz, step), -c.max_vz, c.max_vz)

    def _forward_speed(self, telemetry: Telemetry | None) -> float:
        """The drone's forward (body x) speed: telemetry's NED velocity rotated by yaw, else the last command."""
        v = self._measured_forward_speed(telemetry)
        return self._last.vx if v is None else v

    @staticmethod
    def _measured_forward_speed(telemetry: Telemetry | None) -> float | None:
        if telemetry is not None:
            vn, ve = telemetry.velocity[0], telemetry.velocity[1]
            yaw = telemetry.yaw
            if math.isfinite(vn) and math.isfinite(ve) and math.isfinite(yaw):
                return vn * math.cos(yaw) + ve * math.sin(yaw)
        return None

    def _emit(self, cmd: VelocityCommand, hard_stop: bool = False) -> VelocityCommand:
        if hard_stop:
            self._integral = 0.0
        self._last = cmd
        self._vdes = cmd.vx
        return cmd
