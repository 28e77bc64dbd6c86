"""The composition root: the VIP-following mission loop.

camera -> Perception -> VipFilter -> FollowController -> Supervisor.guard -> FlightLink,
and obstacles -> HazardZones -> CuePolicy -> sinks. The supervisor's state machine
drives takeoff, acquire, follow, hold and land; this module only carries out its
decisions. `step(frame)` runs one frame (lockstep); `run()` runs in real time.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

from controllers.envelope import LatencyStats, blackout_hold_s
from controllers.follow import FollowController
from controllers.kalman import VipFilter
from controllers.own_motion import own_speed
from drivers.link import FlightLink
from neo_flight.app.zone_walk import zone_walk_speed
from neo_flight.config import FlightConfig
from neo_flight.estimation.fusion import fuse_per_detection
from neo_flight.errors import LinkError, NeoFlightError
from neo_flight.geometry import camera_intrinsics
from neo_flight.interrupt import ExitReport, land_before_exit
from neo_flight.recorder import FlightRecorder
from neo_flight.types import (
    Clock, Cue, Frame, MonotonicClock, ObjectEstimate, SceneEstimate, Telemetry, VelocityCommand, VipTrack,
)
from safety.cues import CuePolicy
from safety.supervisor import Supervisor
from safety.zone_reference import vest_reference_reliable
from safety.zones import HazardZones

__all__ = ["FollowMission", "StepResult", "MissionSummary"]

log = logging.getLogger(__name__)

#: Supervisor states in which the mission is over.
FINAL_STATES = ("landed",)


@dataclass
class StepResult:
    """What one frame of the mission did."""

    t: float
    state: str
    reason: str
    action: str
    scene: SceneEstimate | None
    track: VipTrack | None
    command: VelocityCommand | None
    guarded: VelocityCommand | None
    hazards: list = field(default_factory=list)
    cues: list[Cue] = field(default_factory=list)
    telemetry: Telemetry | None = None
    errors: list[str] = field(default_factory=list)
    #: When the decision was taken and the command sent (the track is predicted to this time).
    command_t: float | None = None


@dataclass
class MissionSummary:
    frames: int
    final_state: str
    transitions: list[dict]
    errors: dict[str, int]
    cues: int
    commands_sent: int


class FollowMission:
    """One VIP-following flight: wire the parts, step them per frame, carry out the supervisor's decisions."""

    def __init__(
        self,
        config: FlightConfig,
        *,
        perception: Any,
        link: FlightLink,
        camera: Any = None,
        clock: Clock | None = None,
        recorder: FlightRecorder | None = None,
        cue_sinks: Sequence[Callable[[Cue], None]] = (),
        stop_input: Any = None,
        lockstep: bool = False,
        dry_run: bool = False,
        truth_hook: Callable[[Frame], dict] | None = None,
        frame_saver: Any = None,
        publisher: Callable[[Frame | None, StepResult, float], None] | None = None,
    ) -> None:
        self.config = config
        self.perception = perception
        self.link = link
        self.camera = camera
        self.clock = clock or MonotonicClock()
        self.recorder = recorder
        #: The VIP's walk the zones were given this step (`zone_walk_speed`), logged for replay.
        self._zone_walk: float | None = None
        self.cue_sinks = list(cue_sinks)
        self.stop_input = stop_input
        self.lockstep = lockstep
        self.dry_run = dry_run
        self.truth_hook = truth_hook
        #: Saves each camera image beside the log (recorder.save_frames) for `replay --video`.
        self.frame_saver = frame_saver
        #: Gets (frame, result, step seconds) after every frame (the ground view's feed); must not block.
        self.publisher = publisher
        intr = camera_intrinsics(config.camera)
        self.filter = VipFilter(config.filter)
        self.controller = FollowController(config.follow, vfov_rad=intr.vfov_rad, pitch_rad=config.camera.pitch_rad,
                                           vehicle=config.vehicle)
        #: Running p95 of capture -> command latency: the stopping envelope's reaction time (controllers/envelope.py).
        self.latency = LatencyStats()
        self.zones = HazardZones(config.safety.zones)
        zc = config.safety.zones
        self.cue_policy = CuePolicy(config.safety.cues, bands_m=(zc.imminent_m, zc.caution_m))
        self.supervisor = Supervisor(config.safety.supervisor, config.follow, config.perception)
        self.frames = 0
        self.commands_sent = 0
        self.cues_sent = 0
        self.errors: dict[str, int] = {}
        self._stop_requested = False
        # The Ctrl-C rule (neo_flight/interrupt.py): presses seen, what the exit path did, and what advances time
        # while an exit waits for LAND to show (the simulator's lockstep pump; None: clock.sleep).
        self.interrupts = 0
        self.exit_report: ExitReport | None = None
        self.exit_pump: Callable[[float], None] | None = None
        self._landing_sent = False
        self._disarm_sent = False
        self._last_takeoff_try = -math.inf
        self._home: tuple[float, float, float] | None = None
        self._last_scene: SceneEstimate | None = None
        self.state = "preflight"

    # ------------------------------------------------------------------ inputs
    def request_stop(self, reason: str = "operator stop") -> None:
        """Ask the mission to land and end (Ctrl-C, a stop button)."""
        if not self._stop_requested:
            log.warning("stop requested: %s", reason)
        self._stop_requested = True

    def on_interrupt(self) -> bool:
        """A Ctrl-C: the first asks for the mission's own landing (False); a later one means land now (True)."""
        self.interrupts += 1
        if self.interrupts == 1:
            log.warning("Ctrl-C: landing the way the mission lands (Ctrl-C again lands at once, where it is)")
            self.request_stop("Ctrl-C")
            return False
        return True

    def land_before_exit(self, reason: str) -> ExitReport:
        """LAND now unless on the ground, a pilot override or the autopilot's failsafe; never raises."""
        self.request_stop(reason)
        self.exit_report = land_before_exit(self, reason, pump=self.exit_pump)
        log.warning("exit: %s", self.exit_report.describe())
        return self.exit_report

    def _count(self, key: str, exc: BaseException | None = None) -> str:
        self.errors[key] = self.errors.get(key, 0) + 1
        msg = f"{key}: {exc}" if exc is not None else key
        log.error("mission error %s", msg, exc_info=exc is not None and not isinstance(exc, NeoFlightError))
        return msg

    # ------------------------------------------------------------------ one frame
    def step(self, frame: Frame | None) -> StepResult:
        """Run one frame through perception, filter, controller, safety and the link."""
        wall0 = time.perf_counter()
        t = self.clock.now()
        errs: list[str] = []
        scene = self._perceive(frame, errs)
        command_t = self.clock.now()  # decisions are taken on the state predicted to this moment
        if scene is not None:
            self.latency.add(command_t - scene.t)
        telemetry = self._telemetry(errs)
        own_speed(self.filter, telemetry)  # the drone's own motion is a known input of the VIP filter
        track = self._filter(command_t, scene, errs)
        # the zones run before the supervisor decides: the state this step starts in is the one flown since the
        # last frame
        self._zone_walk = zone_walk_speed(track, telemetry, following=self.state == "follow")
        hazards, zone_update = self._zones(t, scene, self._zone_walk, errs)
        stop = self._stop_requested or self._poll_stop()
        decision = self.supervisor.update(
            t,
            track=track,
            telemetry=telemetry,
            hazards=hazards,
            identity_ambiguous=bool(scene.identity_ambiguous) if scene is not None else False,
            stop_requested=stop,
            home=self._home or (0.0, 0.0, 0.0),
            estimate_age=(command_t - self._last_scene.t) if self._last_scene is not None else None,
        )
        self.state = decision.state
        cues: list[Cue] = []
        if decision.changed:
            cues += self.cue_policy.on_state(t, decision.state, decision.reason)
            if self.recorder is not None:
                self.recorder.sync()
        if zone_update is not None:
            cues += self.cue_policy.on_zones(t, zone_update)
        command, guarded = self._act(t, decision, track, scene, telemetry, errs)
        cues = self._emit_cues(t, cues, errs)
        result = StepResult(
            t, decision.state, decision.reason, decision.action, scene, track, command, guarded,
            list(hazards), cues, telemetry, errs, command_t,
        )
        self.frames += 1
        self._record(frame, result)
        if self.publisher is not None:
            try:
                self.publisher(frame, result, time.perf_counter() - wall0)
            except Exception as exc:  # the view is a by-product, never a reason to stop flying
                self._count("publisher", exc)
        return result

    def _perceive(self, frame: Frame | None, errs: list[str]) -> SceneEstimate | None:
        if frame is None:
            return None
        try:
            if self.lockstep or not hasattr(self.perception, "submit"):
                scene = self.perception.process(frame)
            else:
                self.perception.submit(frame)
                scene = self.perception.latest()
                if scene is not None and self._last_scene is not None and scene.frame_index == self._last_scene.frame_index:
                    scene = None  # nothing new finished: predict only
        except Exception as exc:  # a bad frame never kills the loop
            errs.append(self._count("perception", exc))
            return None
        if scene is not None:
            self._last_scene = scene
        return scene

    def _filter(self, t: float, scene: SceneEstimate | None, errs: list[str]) -> VipTrack | None:
        """Fold in the scene's measurements (at its capture time), return the track predicted to t
        (the command time) with the filter's own model and covariance; the filter state stays put."""
        try:
            if scene is not None and scene.vip_measurements and not scene.identity_ambiguous:
                self.filter.update_measurements(scene.t, scene.vip_measurements)
            return self.filter.track(t)
        except Exception as exc:
            errs.append(self._count("filter", exc))
            return None

    def _telemetry(self, errs: list[str]) -> Telemetry | None:
        try:
            tel = self.link.telemetry()
        except Exception as exc:
            errs.append(self._count("telemetry", exc))
            return None
        if self._home is None and tel is not None and tel.armed is False and tel.link_ok:
            self._home = tuple(tel.position)  # type: ignore[assignment]
        return tel

    def _zones(self, t: float, scene: SceneEstimate | None, walk_mps: float | None, errs: list[str]):
        if scene is None:
            return list(self.zones.current()) if hasattr(self.zones, "current") else [], None
        method = self.config.safety.zones.method
        obstacles = fuse_per_detection(scene.obstacles, method)  # Neo/Geometric/ground fusion (issue 14)
        try:
            # the zones pick the VIP reference among all the VIP's estimates (safety.zone_reference), and move
            # their tracks by the VIP's walk between captures (`zone_walk_speed`)
            update = self.zones.update(t, scene.vip_estimates, obstacles, vip_reliable=vest_reference_reliable(
                getattr(scene, "heights_may_read_far", None), getattr(scene, "reference_reliable", True)),
                capture_t=scene.t, vip_speed_mps=walk_mps)
        except Exception as exc:
            errs.append(self._count("zones", exc))
            return [], None
        return list(update.hazards), update

    def _poll_stop(self) -> bool:
        if self.stop_input is None:
            return False
        try:
            return bool(self.stop_input.poll())
        except Exception as exc:
            self._count("stop_input", exc)
            return False

    # ------------------------------------------------------------------ acting
    def _act(self, t, decision, track, scene, telemetry, errs):
        action = decision.action
        command: VelocityCommand | None = None
        guarded: VelocityCommand | None = None
        try:
            if action == "arm_takeoff":
                self._takeoff(t, errs)
            elif action in ("follow", "backoff"):
                bearing = track.bearing if track is not None else 0.0
                reaction = self.reaction_s(track)
                if track is not None:
                    command = self.controller.update(track, bearing, telemetry, reaction_s=reaction)
                else:
                    command = VelocityCommand.zero(t, "no track")
                limit = (self.controller.stop_envelope(track.governing_distance, reaction)
                         if track is not None and math.isfinite(track.governing_distance) else None)
                guarded = self.supervisor.guard(command, decision.state, track, forward_limit=limit)
                self._send(guarded)
            elif action == "hold":
                command = VelocityCommand.zero(t, f"hold: {decision.reason}")
                guarded = self.supervisor.guard(command, decision.state, track)
                self._send(guarded)
            elif action == "land":
                if not self._landing_sent and not self.dry_run:
                    self.link.land()
                    self._landing_sent = True
            elif action == "disarm":
                if not self._disarm_sent and not self.dry_run and telemetry is not None and telemetry.armed:
                    self.link.disarm()
                    self._disarm_sent = True
            # "release" (pilot override) and "none": send nothing
        except LinkError as exc:
            errs.append(self._count("link", exc))
        except Exception as exc:
            errs.append(self._count("act", exc))
        return command, guarded

    def reaction_s(self, track: VipTrack | None = None) -> float:
        """Capture -> command latency p95 plus one frame interval (a stop just after a capture is seen a
        frame later), plus the autopilot's hold on our last setpoint through an uplink blackout (equation
        1' in controllers/envelope.py): the reaction time the stopping envelope counts.

        With a `track`, never less than its age (the time since the capture of the newest measurement it
        accepted) plus the frame interval and the hold: through a run of missed detections the drone has
        been flying blind since that capture, and a VIP who stopped just after it is seen no sooner
        (controllers/envelope.py, "stale track")."""
        link_cfg = self.config.link
        hold = blackout_hold_s(self.link, link_cfg.guided_timeout_s if link_cfg.kind == "mavlink" else None)
        frame = 1.0 / max(self.config.camera.fps, 1.0)
        reaction = self.latency.value + frame + hold
        age = getattr(track, "age", None)
        if isinstance(age, (int, float)) and math.isfinite(age) and age > 0.0:
            reaction = max(reaction, age + frame + hold)
        return reaction

    def _takeoff(self, t: float, errs: list[str]) -> None:
        if t - self._last_takeoff_try < 2.0:
            return
        self._last_takeoff_try = t
        if self.dry_run:
            log.info("dry run: would arm and take off to %.1f m", self.config.safety.supervisor.takeoff_altitude_m)
            return
        tel = self.link.telemetry()
        if tel.armed and tel.altitude > 0.3:
            return  # already climbing: a second NAV_TAKEOFF would be refused
        try:
            if not tel.armed:
                self.link.arm(timeout=self.config.link.arm_timeout_s)
            self.link.takeoff(self.config.safety.supervisor.takeoff_altitude_m)
        finally:
            # arming can take seconds (pre-arm checks): the retry interval counts from its end
            self._last_takeoff_try = self.clock.now()

    def _send(self, cmd: VelocityCommand) -> None:
        if self.dry_run:
            log.info("dry run: would send %s", cmd)
            return
        self.link.send_velocity(cmd)
        self.commands_sent += 1

    def _emit_cues(self, t: float, cues: list[Cue], errs: list[str]) -> list[Cue]:
        nxt = getattr(self.cue_policy, "next", None)
        out = list(cues)
        if nxt is not None:
            out = []
            while True:
                c = nxt(t)
                if c is None:
                    break
                out.append(c)
        for cue in out:
            for sink in self.cue_sinks:
                try:
                    sink(cue)
                except Exception as exc:
                    errs.append(self._count("cue_sink", exc))
        self.cues_sent += len(out)
        return out

    def _record(self, frame: Frame | None, r: StepResult) -> None:
        if self.recorder is None:
            return
        scene = r.scene
        rec: dict[str, Any] = {
            "type": "frame",
            "t": r.t,
            "frame": frame.index if frame is not None else None,
            "capture_t": scene.t if scene is not None else (frame.t if frame is not None else None),
            "command_t": r.command_t,
            "state": r.state,
            "reason": r.reason,
            "action": r.action,
            "track": r.track,
            "command": r.command,
            "guarded": r.guarded,
            "hazards": r.hazards,
            "cues": r.cues,
            "telemetry": r.telemetry,
            "errors": r.errors,
        }
        if scene is not None:
            rec["estimates"] = {
                "vip": [_est(e) for e in scene.vip_estimates],
                "obstacles": [_est(e) for e in scene.obstacles],
            }
            rec["timings"] = scene.timings
            rec["latency"] = scene.latency
            rec["result_t"] = scene.t + scene.latency
            rec["scene_frame"] = scene.frame_index  # the frame these estimates were captured from
            rec["reaction_s"] = self.reaction_s(r.track)  # the one the envelope counted, staleness included
            rec["identity_ambiguous"] = scene.identity_ambiguous
            rec["recalibrated"] = scene.recalibrated
            rec["neo_coefficients"] = scene.neo_coefficients
            rec["reference_reliable"] = scene.reference_reliable
            rec["heights_may_read_far"] = getattr(scene, "heights_may_read_far", None)
            rec["vip_walk_mps"] = self._zone_walk  # what the zones moved their tracks by
        if self.truth_hook is not None and frame is not None:
            rec["truth"] = self.truth_hook(frame)
        if self.frame_saver is not None and frame is not None and frame.image is not None:
            self.frame_saver.save_frame(frame)
        try:
            self.recorder.write(rec)
        except Exception as exc:
            self._count("recorder", exc)

    # ------------------------------------------------------------------ real time
    def run(self, frames: Iterable[Frame | None] | None = None, *, max_seconds: float | None = None,
            on_step: Callable[[StepResult], None] | None = None) -> MissionSummary:
        """Fly until landed, a stop, or `max_seconds`. Ctrl-C follows neo_flight/interrupt.py's rule; any error
        lands the drone first."""
        start = self.clock.now()
        period = 1.0 / max(self.config.camera.fps, 1.0)
        source = iter(frames) if frames is not None else None
        while True:
            try:
                t0 = self.clock.now()
                if max_seconds is not None and t0 - start > max_seconds:
                    self.request_stop("mission time limit")
                frame = next(source, None) if source is not None else self._read_camera()
                result = self.step(frame)
                if on_step is not None:
                    on_step(result)
                if result.state in FINAL_STATES:
                    break
                if frames is None:
                    self.clock.sleep(max(0.0, period - (self.clock.now() - t0)) if frame is None else 0.0)
            except KeyboardInterrupt:
                if self.on_interrupt():
                    self.land_before_exit("second Ctrl-C: landing now")
                    raise
            except BaseException as exc:
                log.exception("mission loop failed: landing")
                self.land_before_exit(f"loop failure: {exc}")
                raise
        self.land_before_exit("the mission ended")  # on the ground this sends nothing; it records the truth
        return self.summary()

    def _read_camera(self) -> Frame | None:
        if self.camera is None:
            return None
        try:
            return self.camera.read(self.config.camera.read_timeout_s)
        except Exception as exc:
            self._count("camera", exc)
            return None

    def summary(self) -> MissionSummary:
        trans = [
            {"t": tr.t, "from": tr.previous_state, "to": tr.state, "reason": tr.reason}
            for tr in getattr(self.supervisor, "transitions", [])
        ]
        return MissionSummary(self.frames, self.state, trans, dict(self.errors), self.cues_sent, self.commands_sent)


def _est(e: ObjectEstimate) -> dict:
    d = e.detection
    return {
        "method": e.method,
        "class": d.class_name,
        "distance": e.distance,
        "bearing": e.bearing,
        "position": e.position,
        "box": d.box.as_tuple(),
        "score": e.score,
        "track_id": d.track_id,
        "is_vip": d.is_vip,
        "extrapolated": e.extrapolated,
        # what the hazard zones use, so a log can be replayed through them (issue 14)
        "det_score": d.score,
        "span_x": e.span_x,
        "span_at_edge_depth": e.span_at_edge_depth,
        "truncated": e.truncated,
        "side_cut": e.side_cut,
        "depth_age_s": e.depth_age_s,
    }
