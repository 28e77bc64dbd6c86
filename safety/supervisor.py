"""The flight supervisor: one state machine over the mission, failsafes, and the last command filter.

    preflight -> takeoff -> acquire -> follow <-> hold -> land -> landed,   plus emergency

Every `update` returns a `Decision` whose reason reads "cause: details" (cause codes:
ready, not_ready, takeoff, airborne, takeoff_failed, vip_acquired, following, resumed,
too_close, vip_coasting, vip_stale, vip_lost, identity_ambiguous, link_lost, geofence,
battery_low, operator_stop, acquire_timeout, landing, touchdown, disarmed,
pilot_override). Actions are level-triggered: they say what the vehicle should be
doing now, so the app repeats or de-duplicates one-shot commands itself:

- "none": send nothing new (waiting: preflight, climbing, touching down).
- "arm_takeoff": arm and take off to `takeoff_altitude_m` (repeated until airborne).
- "follow": run the follow controller, pass its command through `guard`, send it.
- "backoff": as "follow", but `guard` lets through only a slow move away from the VIP.
- "hold": send zero velocity (through `guard`).
- "land": command a landing (repeated until touchdown; send it once).
- "disarm": disarm (after touchdown, while still armed).
- "release": pilot override: stop commanding at once, send nothing, never change the mode.

Failsafe order (first match wins, airborne): pilot override -> disarmed -> operator stop
-> battery (percentage, then pack voltage a cell held low for battery_low_voltage_s) -> link silent >
link_land_s -> geofence > geofence_land_s -> VIP lost or ambiguous > vip_lost_land_s -> link silent >
link_hold_s -> geofence -> ambiguous -> VIP lost / coasting past the grace -> too close (backoff) -> follow.
"""
from __future__ import annotations

import logging
import math
from typing import Sequence

from neo_flight.config import FlightConfig, FollowConfig, PerceptionConfig, SupervisorConfig, checked_section
from neo_flight.types import Hazard, Telemetry, VelocityCommand, VipTrack
from safety.guard import ZERO_STATES as _ZERO_STATES  # noqa: F401 - kept importable from here
from safety.guard import guard_command
from safety.supervisor_types import (_FAILSAFES, ACTIONS, STATES, TAKEOFF_HYSTERESIS_M, Decision, StateTransition,
                                     _Ctx, _horizontal_speed, _mode_key)

__all__ = ["Supervisor", "Decision", "StateTransition", "STATES", "ACTIONS", "TAKEOFF_HYSTERESIS_M"]

log = logging.getLogger(__name__)

class Supervisor:
    """Mission state machine with failsafes and interlocks; `guard` filters every velocity command."""

    def __init__(self, config: SupervisorConfig | None = None, follow: FollowConfig | None = None,
                 perception: PerceptionConfig | None = None) -> None:
        self.config = checked_section(config or SupervisorConfig(), "safety.supervisor")
        self.follow = checked_section(follow or FollowConfig(), "follow")
        self.perception = checked_section(perception or PerceptionConfig(), "perception")
        self._aborted_t = -math.inf  # last time a takeoff was called off (re-cue hold-off)
        self._modes = {_mode_key(m) for m in self.config.commanded_modes}
        self._state = "preflight"
        self._entered = None  # time the current state was entered
        self.transitions: list[StateTransition] = []
        self._last: Decision | None = None
        self._last_track: VipTrack | None = None
        self._vip_ok_t: float | None = None
        self._link_ok_t: float | None = None
        self._outside_since: float | None = None
        self._in_our_mode = False
        self._stop = False
        self._takeoff_t: float | None = None
        self._land_t: float | None = None
        self._disarm_ok = False
        self._volt_low_since: float | None = None  # first of the unbroken run of low pack-voltage readings
        self._volt_cells_warned = False

    @classmethod
    def from_config(cls, cfg: FlightConfig) -> "Supervisor":
        """The supervisor of a flight: its `safety.supervisor`, `follow` and `perception` sections."""
        return cls(cfg.safety.supervisor, cfg.follow, cfg.perception)

    # ------------------------------------------------------------------ public
    @property
    def state(self) -> str:
        return self._state

    @property
    def last_decision(self) -> Decision | None:
        return self._last

    def update(
        self,
        t: float,
        *,
        track: VipTrack | None,
        telemetry: Telemetry | None,
        hazards: Sequence[Hazard] = (),
        identity_ambiguous: bool = False,
        stop_requested: bool = False,
        home: Sequence[float] = (0.0, 0.0, 0.0),
        estimate_age: float | None = None,
    ) -> Decision:
        """Advance the state machine with this frame's inputs; never raises on odd inputs.

        `track` is predicted to the decision time; `estimate_age` is how old the newest perception
        result is (capture to now): above perception.max_latency_s it is not acted on (hold + cue).
        """
        if self._entered is None:
            self._entered = t
        if self._link_ok_t is None:
            self._link_ok_t = t
        if self._vip_ok_t is None:
            self._vip_ok_t = t
        if track is not None:
            self._last_track = track
        if stop_requested:
            self._stop = True  # latched: a stop is never undone by a later frame
        stale = estimate_age is not None and not (estimate_age <= self.perception.max_latency_s)
        vip_tracking = track is not None and track.status == "tracking" and not stale
        if vip_tracking and not identity_ambiguous:
            self._vip_ok_t = t
        tel = telemetry
        self._track_voltage(t, tel)
        # The link's heartbeat age is authoritative when it reports one; without telemetry we count ourselves.
        if tel is not None and math.isfinite(tel.heartbeat_age):
            age = max(0.0, tel.heartbeat_age)
            if tel.link_ok:
                self._link_ok_t = t - age
                silent = age
            else:
                silent = max(age, t - self._link_ok_t)
        else:
            silent = t - self._link_ok_t
        ctx = _Ctx(t, track, tel, hazards, identity_ambiguous, home, silent, self._geofence(t, tel, home),
                   estimate_age if stale else None)
        handler = getattr(self, f"_in_{self._state}")
        state, action, reason = handler(ctx)
        prev = self._state
        changed = state != prev
        if changed:
            self._enter(t, prev, state, reason)
        d = Decision(state, prev, changed, action, reason, t)
        last = self._last
        if last is None or last.action != action or last.cause != d.cause:
            level = logging.WARNING if d.cause in _FAILSAFES else logging.INFO
            log.log(level, "supervisor %s: action %s (%s)", state, action, reason)
        elif log.isEnabledFor(logging.DEBUG):
            log.debug("supervisor %s: action %s (%s)", state, action, reason)
        self._last = d
        return d

    def guard(self, command: VelocityCommand, state: str | None = None, track: VipTrack | None = None,
              forward_limit: float | None = None) -> VelocityCommand:
        """The last filter on every velocity command (safety/guard.py): clamp, zero or restrict it.

        `track` is the track predicted to the command time; no track or a NaN distance zeroes the
        command; `forward_limit` (the stopping envelope, m/s) caps the component towards the VIP;
        below d_min no component towards the VIP survives. Same object when nothing had to change.
        """
        action = self._last.action if self._last is not None else "none"
        return guard_command(command, state or self._state, track, self.follow, action, forward_limit)

    # ------------------------------------------------------------------ states
    def _in_preflight(self, c: "_Ctx"):
        if self._stop:
            return "landed", "none", "operator_stop: stop requested before takeoff; mission aborted"
        problem = self._takeoff_problem(c, TAKEOFF_HYSTERESIS_M)
        if problem is None and c.t - self._aborted_t < self.config.cue_lead_s:
            problem = "not_ready: takeoff just called off; waiting before cueing again"
        if problem:
            return "preflight", "none", problem
        return "takeoff", "none", f"ready: VIP {c.track.governing_distance:.1f} m ahead, nothing imminent; cue, then take off"

    def _in_takeoff(self, c: "_Ctx"):
        cfg, tel = self.config, c.tel
        if self._takeoff_t is None:
            # Cue lead: the person hears "taking off" before the motors start; conditions must still hold.
            if self._stop:
                return "landed", "none", "operator_stop: stop requested before takeoff; mission aborted"
            problem = self._takeoff_problem(c)
            if problem:
                self._aborted_t = c.t
                return "preflight", "none", problem
            if c.t - self._entered < cfg.cue_lead_s:
                return "takeoff", "none", f"takeoff: cue given, taking off in {cfg.cue_lead_s - (c.t - self._entered):.1f} s"
            self._takeoff_t = c.t
            return "takeoff", "arm_takeoff", f"takeoff: arm and climb to {cfg.takeoff_altitude_m:g} m"
        airborne = tel is not None and tel.armed and tel.altitude > 0.2
        fs = self._airborne_failsafe(c, allow_unarmed=not airborne)
        if fs is not None:
            if fs[0] == "land" and not airborne and not (tel is not None and tel.armed):
                return "landed", "none", fs[2]  # never got off the ground
            return fs
        if tel is not None and tel.armed and tel.altitude >= 0.9 * cfg.takeoff_altitude_m:
            return "acquire", "hold", f"airborne: altitude {tel.altitude:.2f} m reached"
        if c.t - self._takeoff_t > cfg.takeoff_timeout_s:
            if airborne:
                return "land", "hold", f"takeoff_failed: {cfg.takeoff_altitude_m:g} m not reached in {cfg.takeoff_timeout_s:g} s"
            return "landed", "none", f"takeoff_failed: not airborne after {cfg.takeoff_timeout_s:g} s"
        if airborne:
            return "takeoff", "none", f"takeoff: climbing, {tel.altitude:.2f} m"
        return "takeoff", "arm_takeoff", "takeoff: waiting for arming and lift-off"

    def _in_acquire(self, c: "_Ctx"):
        fs = self._airborne_failsafe(c)
        if fs is not None:
            return fs
        if c.t - self._entered > self.config.acquire_timeout_s:
            return "land", "hold", f"acquire_timeout: VIP not found in {self.config.acquire_timeout_s:g} s"
        flw = self._vip_rules(c)
        if flw is not None:
            return ("acquire",) + flw[1:]
        return "follow", "follow", f"vip_acquired: VIP at {c.track.governing_distance:.1f} m"

    def _in_follow(self, c: "_Ctx"):
        return self._airborne(c, "following")

    def _in_hold(self, c: "_Ctx"):
        return self._airborne(c, "resumed")

    def _airborne(self, c: "_Ctx", cause: str):
        """Follow and hold share their rules: failsafes first, then the VIP's, then follow."""
        fs = self._airborne_failsafe(c)
        if fs is not None:
            return fs
        hold = self._vip_rules(c)
        if hold is not None:
            return hold
        return self._follow_or_backoff(c, "follow", cause)

    def _in_land(self, c: "_Ctx"):
        cfg, tel = self.config, c.tel
        over = self._override(tel)
        if over:
            return "emergency", "release", over
        if tel is not None and (not tel.armed or (tel.landed and self._land_t is not None)):
            action = "disarm" if tel.armed else "none"
            return "landed", action, "touchdown: on the ground" + ("" if tel.armed else ", disarmed")
        if self._land_t is not None:
            return "land", "land", "landing: descending"
        elapsed = c.t - self._entered
        tr = c.track
        too_close = tr is not None and tr.status != "lost" and tr.governing_distance < self.follow.d_min
        if too_close and elapsed < cfg.land_wait_max_s:
            return "land", "backoff", (f"landing: backing off first, VIP {tr.governing_distance:.2f} m "
                                        f"< d_min {self.follow.d_min:g} m")
        if elapsed < cfg.cue_lead_s:
            return "land", "hold", "landing: cue given, stopping"
        speed = _horizontal_speed(tel)
        if (speed is None or speed > cfg.stopped_speed_mps) and elapsed < cfg.land_wait_max_s:
            return "land", "hold", "landing: waiting to stop" + ("" if speed is None else f" ({speed:.2f} m/s)")
        self._land_t = c.t
        if too_close or speed is None or speed > cfg.stopped_speed_mps:
            why = f"forced after {cfg.land_wait_max_s:g} s" + (
                f", VIP still {tr.governing_distance:.2f} m away" if too_close else ", not confirmed stopped")
        else:
            why = "stopped, VIP clear"
        return "land", "land", f"landing: {why}"

    def _in_landed(self, c: "_Ctx"):
        tel = c.tel
        # Disarm only a vehicle we landed ourselves; after a pilot override it is the pilot's.
        if self._disarm_ok and tel is not None and tel.armed and not tel.pilot_override:
            return "landed", "disarm", "touchdown: disarm"
        return "landed", "none", "landed: mission over"

    def _in_emergency(self, c: "_Ctx"):
        tel = c.tel
        if tel is not None and (not tel.armed or tel.landed):
            return "landed", "none", "touchdown: landed under the pilot's control"
        return "emergency", "release", "pilot_override: the pilot has control; not commanding"

    # ------------------------------------------------------------------ rules
    def _takeoff_problem(self, c: "_Ctx", margin_m: float = 0.0) -> str | None:
        """Why we may not take off now (None when every interlock is satisfied); the VIP must be
        at least d_min + margin_m away."""
        tel, tr, cfg = c.tel, c.track, self.config
        if tel is None:
            return "not_ready: no telemetry yet"
        if not tel.link_ok or c.link_silent > cfg.link_hold_s:
            return f"not_ready: link silent for {c.link_silent:.1f} s"
        if tel.pilot_override:
            return "not_ready: pilot override flagged by the link; not taking off"
        if math.isfinite(tel.battery) and tel.battery < cfg.battery_reserve_pct:
            return f"not_ready: battery {tel.battery:.0f}% below reserve {cfg.battery_reserve_pct:g}%"
        low = self._low_voltage(tel)
        if low:  # at once, no debounce: a resting pack does not sag, so below the threshold it is empty
            return f"not_ready: battery {low}"
        if c.outside:
            return f"not_ready: {c.outside}"
        if c.ambiguous:
            return "not_ready: two or more vest candidates; not sure who the VIP is"
        if tr is None or tr.status != "tracking":
            return "not_ready: VIP not seen"
        if c.stale_age is not None:
            return f"not_ready: newest estimate {c.stale_age:.2f} s old"
        if not tr.governing_distance >= self.follow.d_min + margin_m:
            return (f"not_ready: VIP {tr.governing_distance:.2f} m away, needs >= {self.follow.d_min + margin_m:g} m"
                    " ahead")
        imminent = [h for h in c.hazards if h.level == "imminent"]
        if imminent:
            return f"not_ready: imminent {imminent[0].class_name} {imminent[0].distance_to_vip:.1f} m from the VIP"
        return None

    def _override(self, tel: Telemetry | None) -> str | None:
        if tel is None:
            return None
        if tel.pilot_override:
            said = f'; autopilot said "{tel.last_status_text}"' if tel.last_status_text else ""  # e.g. its failsafe
            return f"pilot_override: mode changed by someone else ({tel.mode}){said}; stopped commanding"
        if self._modes and tel.mode:
            if _mode_key(tel.mode) in self._modes:
                self._in_our_mode = True
            elif self._in_our_mode:
                # Left our modes after being in them: a pilot (or the autopilot's own failsafe) took over.
                return f"pilot_override: mode {tel.mode} is not one we command; stopped commanding"
        return None

    def _airborne_failsafe(self, c: "_Ctx", allow_unarmed: bool = False):
        """Failsafes that end in emergency, landed or land; None when none applies."""
        cfg, tel = self.config, c.tel
        over = self._override(tel)
        if over:
            return "emergency", "release", over
        if tel is not None and not tel.armed and not allow_unarmed:
            return "landed", "none", "disarmed: the vehicle disarmed without our command"
        if self._stop:
            return "land", "hold", "operator_stop: stop requested; landing"
        if tel is not None and math.isfinite(tel.battery) and tel.battery < cfg.battery_reserve_pct:
            return "land", "hold", f"battery_low: {tel.battery:.0f}% below reserve {cfg.battery_reserve_pct:g}%"
        low = self._low_voltage(tel)
        if low and self._volt_low_since is not None and c.t - self._volt_low_since >= cfg.battery_low_voltage_s:
            return "land", "hold", f"battery_low: {low} for {c.t - self._volt_low_since:.0f} s"
        if c.link_silent > cfg.link_land_s:
            return "land", "hold", f"link_lost: silent {c.link_silent:.1f} s > {cfg.link_land_s:g} s; landing"
        if c.outside and self._outside_since is not None and c.t - self._outside_since > cfg.geofence_land_s:
            return "land", "hold", f"geofence: {c.outside} for {c.t - self._outside_since:.1f} s; landing"
        if self._state in ("follow", "hold") and c.t - self._vip_ok_t > cfg.vip_lost_land_s:
            cause = "identity_ambiguous" if c.ambiguous else "vip_lost"
            return "land", "hold", f"{cause}: no confirmed VIP for {c.t - self._vip_ok_t:.1f} s; landing"
        if c.link_silent > cfg.link_hold_s:
            return "hold", "hold", f"link_lost: silent {c.link_silent:.1f} s > {cfg.link_hold_s:g} s; holding"
        if c.outside:
            return "hold", "hold", f"geofence: {c.outside}; holding"
        return None

    def _vip_rules(self, c: "_Ctx"):
        """Hold (or back off while holding) when the VIP is not confirmed; None when following may go on."""
        tr = c.track
        if c.ambiguous:
            return self._hold_or_backoff(c, "identity_ambiguous: two or more vest candidates; holding")
        if tr is None or tr.status == "lost":
            return "hold", "hold", "vip_lost: VIP not seen; holding"
        if c.stale_age is not None:
            return self._hold_or_backoff(c, f"vip_stale: newest estimate {c.stale_age:.2f} s old > "
                                            f"max_latency_s {self.perception.max_latency_s:g} s; holding")
        if tr.status == "coasting" and tr.age > self.follow.coast_grace_s:
            return self._hold_or_backoff(c, f"vip_coasting: VIP not seen for {tr.age:.1f} s; holding")
        return None

    def _hold_or_backoff(self, c: "_Ctx", reason: str):
        tr = c.track
        if tr is not None and tr.status != "lost" and tr.governing_distance < self.follow.d_min:
            return "hold", "backoff", f"too_close: VIP {tr.governing_distance:.2f} m < d_min; backing off ({reason})"
        return "hold", "hold", reason

    def _follow_or_backoff(self, c: "_Ctx", state: str, cause: str):
        tr = c.track
        d = tr.governing_distance
        if d < self.follow.d_min:
            return state, "backoff", f"too_close: VIP {d:.2f} m < d_min {self.follow.d_min:g} m; backing off"
        return state, "follow", f"{cause}: VIP at {d:.1f} m"

    def _low_voltage(self, tel: Telemetry | None) -> str:
        """"pack 10.2 V (3.40 V/cell) below 3.50 V/cell" when this reading is low; "" when it is not, is
        unknown (NaN) or the rule is off (battery_cells or battery_low_cell_v null)."""
        cfg = self.config
        if tel is None or cfg.battery_cells is None or cfg.battery_low_cell_v is None:
            return ""
        v = tel.battery_voltage
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            return ""
        per_cell = v / cfg.battery_cells
        if per_cell >= cfg.battery_low_cell_v:
            return ""
        return f"pack {v:.1f} V ({per_cell:.2f} V/cell) below {cfg.battery_low_cell_v:.2f} V/cell"

    def _track_voltage(self, t: float, tel: Telemetry | None) -> None:
        """Keep the start of the unbroken run of low readings: a reading at or above the threshold ends it; an
        unknown one (no telemetry, NaN) neither starts nor ends it, as it proves neither."""
        cfg = self.config
        if tel is None or cfg.battery_cells is None or cfg.battery_low_cell_v is None:
            return
        v = tel.battery_voltage
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            return
        if not self._volt_cells_warned and v / cfg.battery_cells > 4.5:
            # more than a full LiPo/LiHV cell: battery_cells is too small for this pack, so the rule reads high
            self._volt_cells_warned = True
            log.warning("supervisor: pack %.1f V is %.2f V a cell with battery_cells %d: more cells than "
                        "configured? The voltage rule cannot see a low pack with too few cells",
                        v, v / cfg.battery_cells, cfg.battery_cells)
        if self._low_voltage(tel):
            if self._volt_low_since is None:
                self._volt_low_since = t
        else:
            self._volt_low_since = None

    def _geofence(self, t: float, tel: Telemetry | None, home: Sequence[float]) -> str:
        """"" inside (or unknown), else what is exceeded; keeps the time we first left."""
        if tel is None:
            return ""
        cfg = self.config
        try:
            r = math.hypot(tel.position[0] - home[0], tel.position[1] - home[1])
        except (TypeError, IndexError):
            r = float("nan")
        out = ""
        if math.isfinite(r) and r > cfg.geofence_radius_m:
            out = f"{r:.1f} m from home > radius {cfg.geofence_radius_m:g} m"
        elif math.isfinite(tel.altitude) and tel.altitude > cfg.geofence_alt_m:
            out = f"altitude {tel.altitude:.1f} m > {cfg.geofence_alt_m:g} m"
        if out:
            if self._outside_since is None:
                self._outside_since = t
        else:
            self._outside_since = None
        return out

    def _enter(self, t: float, prev: str, state: str, reason: str) -> None:
        self._state = state
        self._entered = t
        if state == "land":
            self._land_t = None
        if state == "landed":
            self._disarm_ok = prev in ("land", "takeoff")
        tr = StateTransition(t, prev, state, reason)
        self.transitions.append(tr)
        level = logging.WARNING if tr.cause in _FAILSAFES else logging.INFO
        log.log(level, "supervisor %s -> %s at t=%.2f: %s", prev, state, t, reason)
