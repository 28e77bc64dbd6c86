"""The closed-loop simulator: world + renderer + simulated perception + vehicle + the real mission.

Lockstep (default): one `SimClock`; the vehicle, the link's heartbeat/streamer/reader and every
frame are driven from it, and blocking link calls pump the vehicle through `idle`, so the same
seed gives the same numbers. Real time (`realtime=True`): the vehicle runs in its own thread and
the mission paces itself on the wall clock.

Scenario time starts when the VIP is told "following" (the mission's first `follow` state): until
then the VIP stands where the script starts, as a person waiting for the drone would. Scenario
faults and the scenario's duration count in scenario time; the run also covers take-off before it
and the landing after it (the runner asks the mission to stop when the scenario ends).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from neo_flight.app import FollowMission
from neo_flight.app import wiring
from neo_flight.config import FlightConfig
from neo_flight.errors import ScenarioError
from neo_flight.geometry import camera_intrinsics
from neo_flight.recorder import FlightRecorder, read_log
from neo_flight.types import Frame, MonotonicClock, SimClock
from sim_sitl.dynamics import MulticopterModel
from sim_sitl.autopilot_clock import AutopilotClock
from sim_sitl.external_vehicle import ExternalVehicle
from sim_sitl.metrics import compute_metrics
from sim_sitl.latency import with_latency
from sim_sitl.render import DronePose, Renderer, RenderResult
from sim_sitl.scenario import Scenario, load_scenario
from sim_sitl.vehicle_tuning import with_response
from sim_sitl.sim_calibration import calibrate_in_sim
from sim_sitl.sim_perception import SimDetector
from sim_sitl.realistic.profile import make_sim_perception
from sim_sitl.run_truth import TruthRecorder
from sim_sitl.world import World, WorldState

__all__ = ["RunOptions", "SimRunner", "Progress", "run_scenario"]

log = logging.getLogger(__name__)

#: Physics / link step in lockstep, s.
PHYSICS_DT = 0.01
#: After the scenario ends, the mission has this long to land before the run is cut.
LAND_GRACE_S = 45.0
#: Without acquisition for this long the run gives up (the mission is stopped and lands).
ACQUIRE_GIVE_UP_S = 60.0
#: How long an external autopilot may take to have a position after connecting (real EKF boot: ~40 s), s.
EXTERNAL_POSITION_TIMEOUT_S = 180.0
#: The camera sits this far above the drone's ground contact point (Tello-like), m: on the
#: ground it still looks across the ground plane, not along it.
CAMERA_MOUNT_M = 0.08


@dataclass
class RunOptions:
    """How to run one scenario (the `neo-flight sim` options)."""

    scenario: str | Path | Scenario = "default"
    seed: int | None = None
    out_dir: Path | None = None
    realtime: bool = False
    vehicle: str = "builtin"  # builtin | tello | external
    link_url: str | None = None
    #: External vehicle: auto | ardupilot | px4 (None: the config's link.autopilot).
    autopilot: str | None = None
    perception: str = "sim"  # sim | onnx | vest
    #: Simulated perception error profile, realistic | ideal (None: the scenario's perception.errors).
    errors: str | None = None
    duration: float | None = None
    #: Mean perception latency, s, in lockstep (None: the scenario's perception.latency_s).
    latency: float | None = None
    video: bool = False
    #: Render the RGB frame even when no consumer needs it (to benchmark the renderer).
    rgb: bool = False
    plots: bool = True
    config: FlightConfig | None = None
    progress: Callable[["Progress"], None] | None = None
    #: The flight's stop input (`poll()`); the ground view's STOP goes through it.
    stop_input: Any = None
    #: Called by the mission after every frame with (frame, result, step seconds): the ground view's feed.
    publisher: Callable[..., None] | None = None


@dataclass
class Progress:
    """Live status for a progress bar."""

    sim_t: float
    scenario_t: float
    duration: float
    state: str
    vip_distance: float | None
    true_distance: float | None
    hazards: int
    reason: str


@dataclass
class _FaultState:
    applied: set = field(default_factory=set)
    frozen: Frame | None = None


class SimRunner(TruthRecorder):
    """Runs one scenario end to end and returns its metrics."""

    def __init__(self, options: RunOptions) -> None:
        self.opts = options
        sc = options.scenario
        self.scenario: Scenario = sc if isinstance(sc, Scenario) else load_scenario(sc)
        if options.vehicle not in ("builtin", "tello", "external"):
            raise ScenarioError(f"--vehicle must be builtin, tello or external, got {options.vehicle!r}")
        if options.perception not in ("sim", "onnx", "vest"):
            raise ScenarioError(f"--perception must be sim, onnx or vest, got {options.perception!r}")
        if options.vehicle == "external" and not (options.link_url or options.config):
            raise ScenarioError("--vehicle external needs --link URL (e.g. tcp:127.0.0.1:5760) or a --config "
                                "whose link section names the autopilot")
        if options.vehicle != "builtin" and not options.realtime:
            log.info("vehicle %s runs in real time", options.vehicle)
            self.opts = dataclasses.replace(options, realtime=True)
        self.seed = self.scenario.seed if options.seed is None else int(options.seed)
        self.duration = float(options.duration or self.scenario.duration_s)
        self.cfg = self._flight_config()
        self.intrinsics = camera_intrinsics(self.cfg.camera)
        depth_size = tuple(self.scenario.perception.depth.size)
        self.renderer = Renderer(self.intrinsics, depth_size=depth_size)  # type: ignore[arg-type]
        self.world: World = self.scenario.world_model(self.seed)
        self.need_rgb = options.perception in ("onnx", "vest") or options.video or options.rgb
        self.clock: Any = MonotonicClock() if self.opts.realtime else SimClock()
        self.external: ExternalVehicle | None = None
        if options.vehicle == "external":  # world, frames, timeline and timers on the autopilot's clock
            self.clock = AutopilotClock(lambda: self.external.link.autopilot_time_s if self.external else None)
        self._faults = _FaultState()
        self._t_script: float | None = None
        self._world_state: WorldState | None = None
        self._last_render: RenderResult | None = None
        self.vehicle: Any = None
        self.link: Any = None
        self.mission: FollowMission | None = None

    # ------------------------------------------------------------------ set-up
    def _flight_config(self) -> FlightConfig:
        base = self.opts.config or FlightConfig()
        models = dataclasses.replace(base.models, worker=bool(self.opts.realtime))
        if self.opts.perception == "vest":
            models = dataclasses.replace(models, vip_detector="vest")
        return dataclasses.replace(base, camera=self.scenario.camera, models=models)

    def _perception_parts(self) -> tuple[Any, Any, Any]:
        """(detector, vip_detector, depth_model) for the chosen perception mode."""
        p = self.scenario.perception
        sim_det, sim_depth = make_sim_perception(p, self.seed, self.opts.errors)  # issue 14: error profile
        if self.opts.perception == "sim":
            return sim_det, sim_det, sim_depth
        # the real parts come from the wiring, as in a flight (neo_flight/app/wiring.py)
        vest = wiring.make_vest_detector(self.cfg.vest)
        if self.opts.perception == "vest":
            return _NoVest(sim_det), vest, sim_depth
        m = self.cfg.models
        if not m.detector:
            raise ScenarioError("--perception onnx needs models.detector in the flight config (--config FILE)")
        depth = wiring.make_depth_model(m)  # None without models.depth: the simulated depth model stands in
        return wiring.make_detector(m), vest, (depth if depth is not None else sim_depth)

    def _make_vehicle_and_link(self, tlog: Path | None) -> None:
        n0, e0, yaw0 = self.scenario.drone_start()
        if self.opts.vehicle == "external":  # sim_sitl/external_vehicle.py: the link section, the anchoring
            self.external = ExternalVehicle(self.cfg.link, url=self.opts.link_url, autopilot=self.opts.autopilot,
                                            clock=self.clock, tlog=str(tlog) if tlog else None, start=(n0, e0, yaw0),
                                            relay=any(f.kind in ("link_blackout", "packet_loss")
                                                      for f in self.scenario.faults),
                                            battery=ExternalVehicle.battery_plan(self.scenario, self.cfg))
            self.link = self.external.link
            return
        if self.opts.vehicle == "tello":
            from sim_sitl.tello_vehicle import TelloVehicle

            self.vehicle = TelloVehicle("127.0.0.1", 0, 0, auto_land_s=15.0)
            self._place_model(n0, e0, yaw0)
            # the config's link section (timers, expiry) with the emulator's address
            self.link = wiring.make_link(dataclasses.replace(
                self.cfg.link, kind="tello", tello_host="127.0.0.1", tello_command_port=self.vehicle.command_port,
                tello_state_port=0, tello_bind_host="127.0.0.1"), clock=self.clock)
            self.vehicle.state_port = self.link.state_port  # the emulator sends state to the link's port
            self.vehicle.start()
            self._origin = (0.0, 0.0, 0.0)
            return
        from sim_sitl.mavlink_vehicle import MavlinkVehicle
        from sim_sitl.vehicle_tuning import airframe

        realtime = self.opts.realtime
        # The airframe measured on the real ArduCopter firmware (sim_sitl/vehicle_tuning.py), not the quicker
        # generic one: a simulator quicker than the autopilot is optimistic about the 2 m rule.
        self.vehicle = MavlinkVehicle("udpin:127.0.0.1:0", clock=None if not realtime else self.clock,
                                      time_to_ready=2.0, realtime=False, **airframe("arducopter"))
        self._place_model(n0, e0, yaw0)
        link_cfg = dataclasses.replace(self.cfg.link, kind="mavlink")
        url, tlog_path = f"udpout:127.0.0.1:{self.vehicle.port}", str(tlog) if tlog else None
        if realtime:
            self.vehicle.start()
            self.link = wiring.make_link(link_cfg, url=url, clock=self.clock, tlog=tlog_path)
        else:
            self.link = wiring.make_link(link_cfg, url=url, clock=self.clock, lockstep=True, idle=self._idle,
                                         tlog=tlog_path)
        self._origin = (0.0, 0.0, 0.0)

    def _place_model(self, n0: float, e0: float, yaw0: float) -> None:
        d = self.scenario.drone
        params = dataclasses.replace(self.vehicle.model.params, battery_start_pct=d.battery_pct)
        params = with_response(params, d.velocity_tau_s)
        if d.drain_scale != 1.0:
            params = dataclasses.replace(
                params,
                **{f.name: getattr(params, f.name) * d.drain_scale for f in dataclasses.fields(params)
                   if "drain" in f.name and isinstance(getattr(params, f.name), float)},
            )
        self.vehicle.model = MulticopterModel(params, home=(n0, e0, 0.0), yaw=yaw0)

    def _idle(self, dt: float) -> None:
        """Lockstep pump: the vehicle and the clock advance together."""
        self.vehicle.step(dt)
        self.clock.advance(dt)

    def _advance_to(self, t_target: float) -> None:
        if self.opts.realtime:
            wait = t_target - self.clock.now()
            if self.external is not None and self._t_script is not None and self._scenario_t() <= self.duration:
                self.external.frame_late(-wait, 1.0 / self.scenario.fps)
            if wait > 0:
                self.clock.sleep(wait)
            return
        while self.clock.now() < t_target - 1e-9:
            self.link.service()
            self._idle(min(PHYSICS_DT, t_target - self.clock.now()))
        self.link.service()

    # ------------------------------------------------------------------ the drone's true pose
    def _drone_pose(self) -> tuple[tuple[float, float, float], float]:
        if self.vehicle is not None:
            st = self.vehicle.model.state
            return tuple(st.position), float(st.yaw)  # type: ignore[return-value]
        return self.external.pose()

    def _waiting_progress(self, state: str, waited: float) -> None:
        if self.opts.progress is not None:
            self.opts.progress(Progress(waited, 0.0, self.duration, state, None, None, 0, state))

    # ------------------------------------------------------------------ faults
    def _apply_faults(self, ts: float, frame: Frame) -> Frame:
        hidden = set()
        for i, f in enumerate(self.scenario.faults):
            if not f.active(ts):
                if f.kind == "wind_gust" and self.vehicle is not None and i in self._faults.applied:
                    self.vehicle.model.wind = (0.0, 0.0, 0.0)
                    self._faults.applied.discard(i)
                continue
            first = i not in self._faults.applied
            self._faults.applied.add(i)
            faulty = self.vehicle if self.vehicle is not None else getattr(self.external, "relay", None)
            if f.kind == "link_blackout" and first and faulty is not None:
                faulty.inject_fault("blackout", f.duration_s or 0.0)
                log.warning("fault: link blackout for %.1f s at scenario t=%.1f", f.duration_s, ts)
            elif f.kind == "packet_loss" and first and hasattr(faulty, "inject_fault"):
                faulty.inject_fault("packet_loss", f.duration_s or 0.0, rate=f.rate or 0.0,
                                          direction=f.direction, seed=self.seed + i)
            elif f.kind == "battery_sag" and (self.vehicle is not None or self.external is not None):
                dur = f.duration_s or 0.0
                done = getattr(self, "_sag_done", {}).get(i, 0.0)
                frac = 1.0 if dur <= 0 else min(1.0, (ts - f.start_s) / dur)
                step = (f.drop_pct or 0.0) * frac - done
                if step > 0:
                    (self.vehicle.model if self.vehicle is not None else self.external).sag_battery(step)
                    self.__dict__.setdefault("_sag_done", {})[i] = done + step
            elif f.kind == "wind_gust" and self.vehicle is not None:
                ramp = max(f.ramp_s, 1e-6)
                k = min(1.0, (ts - f.start_s) / ramp, (f.end_s - ts) / ramp)
                v = f.velocity_ned or [0.0, 0.0, 0.0]
                self.vehicle.model.wind = tuple(k * x for x in v)
            elif f.kind == "vip_occlusion":
                hidden.add("vip")
            elif f.kind == "camera_freeze":
                if self._faults.frozen is None:
                    self._faults.frozen = frame
                return self._faults.frozen
        if not any(f.kind == "camera_freeze" and f.active(ts) for f in self.scenario.faults):
            self._faults.frozen = None
        if hidden:
            frame = dataclasses.replace(frame, meta={**frame.meta, "hidden": frozenset(hidden)})
        return frame

    def _scenario_t(self) -> float:
        return 0.0 if self._t_script is None else max(0.0, self.clock.now() - self._t_script)

    # ------------------------------------------------------------------ the run
    def run(self) -> dict:
        """Fly the scenario; write the outputs under out_dir (when given); return the metrics."""
        out = Path(self.opts.out_dir) if self.opts.out_dir else None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        wall0 = time.perf_counter()
        detector, vip_detector, depth_model = self._perception_parts()
        calib = calibrate_in_sim(self.scenario.world, self.renderer,
                                 *make_sim_perception(self.scenario.perception, self.seed + 1000, self.opts.errors),
                                 estimation=self.cfg.estimation)
        perception = wiring.make_perception(self.cfg, detector=detector, vip_detector=vip_detector,
                                            depth_model=depth_model, intrinsics=self.intrinsics, calibration=calib,
                                            clock=self.clock)
        if not self.opts.realtime:  # real time has real delays; lockstep gets simulated ones (sim_sitl/latency.py)
            perception = with_latency(perception, self.clock, self.scenario.perception, self.seed, self.opts.latency)
        log_path = (out / "flight.jsonl") if out else Path(_tmpdir()) / "flight.jsonl"
        recorder = FlightRecorder(log_path, header={"scenario": self.scenario.name, "seed": self.seed,
                                                    "duration_s": self.duration, "vehicle": self.opts.vehicle,
                                                    "perception": self.opts.perception})
        self._make_vehicle_and_link(out / "flight.tlog" if out else None)
        cues: list = []
        from safety.cues import CallableSink, LogSink

        sinks = [LogSink(), cues.append]
        if hasattr(self.link, "send_text"):
            sinks.append(CallableSink(self.link.send_text))
        video = self._video_writer(out) if self.opts.video else None
        try:
            self.link.connect(timeout=20.0)
            if self.opts.vehicle == "external":  # before the mission: its timers count from vehicle-ready
                self.external.wait_for_pose(EXTERNAL_POSITION_TIMEOUT_S, self._waiting_progress)
            self.mission = wiring.make_mission(self.cfg, perception=perception, link=self.link, clock=self.clock,
                                               recorder=recorder, cue_sinks=sinks, lockstep=not self.opts.realtime,
                                               truth_hook=self._truth, stop_input=self.opts.stop_input,
                                               publisher=self.opts.publisher)
            self.mission.exit_pump = None if self.opts.realtime else (lambda dt: self._advance_to(self.clock.now() + dt))
            self._loop(video)
        finally:
            if self.mission is not None and self.mission.exit_report is None:
                self.mission.land_before_exit("the simulator run ended")  # nothing is sent on the ground
            recorder.close()
            if video is not None:
                video.close()
            for part in (perception, self.link, self.vehicle, self.external):
                try:
                    if part is not None:
                        part.close()
                except Exception:  # noqa: BLE001 - shutting down
                    log.debug("close failed", exc_info=True)
        wall = time.perf_counter() - wall0
        records = list(read_log(log_path))
        metrics = compute_metrics(
            records, scenario=self.scenario.name, seed=self.seed, sim_seconds=self._sim_seconds,
            wall_seconds=wall, d_band=(self.cfg.follow.d_min, self.cfg.follow.d_max),
            bands=(self.cfg.safety.zones.imminent_m, self.cfg.safety.zones.caution_m),
            extra=self._extra(records),
        )
        if out is not None:
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=_json_default))
            plots = []
            if self.opts.plots:
                from neo_flight.flight_plots import write_flight_plots

                plots = write_flight_plots(records, out, (self.cfg.follow.d_min, self.cfg.follow.d_max))
            from sim_sitl.sim_report import write_report

            write_report(out / "report.md", metrics, plots, self.scenario)
        self.records = records
        if self.external is not None:
            self.external.check_kept_up()  # after the outputs are written: they show what went wrong
        return metrics

    def _loop(self, video: Any) -> None:
        mission = self.mission
        assert mission is not None
        fps = self.scenario.fps
        t0 = self.clock.now()
        i = 0
        stop_asked, stop_at = False, 0.0
        landed_since: float | None = None
        disarm_heard = False
        while True:
            try:
                done = self._tick(i, t0, fps, video)
            except KeyboardInterrupt:  # the Ctrl-C rule: neo_flight/interrupt.py
                if mission.on_interrupt():
                    mission.land_before_exit("second Ctrl-C: landing now")
                    raise
                stop_asked, stop_at = True, self.clock.now()
                continue
            i += 1
            now = self.clock.now()
            ts = self._scenario_t()
            if done:
                landed_since = landed_since if landed_since is not None else now
                if now - landed_since > 1.0 and not self._armed():
                    if disarm_heard or self.vehicle is not None:
                        break
                    # An external vehicle's link hears the disarm between a frame's record and this check: one more
                    # frame, so the log's last record (the run's outcome, sim_sitl/metrics.py) shows it. Real
                    # ArduCopter, `low_battery`: the outcome read `landed` with the vehicle disarmed at exit.
                    disarm_heard = True
            if not stop_asked and ((self._t_script is not None and ts >= self.duration)
                                   or (self._t_script is None and now - t0 > ACQUIRE_GIVE_UP_S)):
                mission.request_stop("scenario complete" if self._t_script is not None else "VIP never acquired")
                stop_asked = True
                stop_at = now
            if stop_asked and now - stop_at > LAND_GRACE_S:
                log.error("the mission did not land within %.0f s of the scenario's end", LAND_GRACE_S)
                break
            if self._t_script is not None and ts > self.duration + LAND_GRACE_S + 5:
                break
        self._sim_seconds = self.clock.now() - t0

    def _tick(self, i: int, t0: float, fps: float, video: Any) -> bool:
        """One frame: advance the world and vehicle, render, step the mission; True once landed."""
        mission = self.mission
        assert mission is not None
        self._advance_to(t0 + (i + 1) / fps)
        now = self.clock.now()
        if self._t_script is None and mission.state == "follow":
            self._t_script = now
            log.info("VIP told 'following' at t=%.2f s: scenario time starts", now)
        ts = self._scenario_t()
        # the VIP stands still before "following" and after the end ("stopping, landing")
        self._world_state = self.world.at(min(ts, self.duration))
        pos, yaw = self._drone_pose()
        cam = (pos[0], pos[1], pos[2] - CAMERA_MOUNT_M)
        render = self.renderer.render(now, DronePose(cam, yaw, self.cfg.camera.pitch_rad), self._world_state,
                                      rgb=self.need_rgb)
        frame = render.to_frame(i)
        if self._t_script is not None:
            frame = self._apply_faults(ts, frame)
        result = mission.step(frame)
        if video is not None and render.image is not None and mission.recorder is not None:
            video.add(render.image, result)
        if self.opts.progress is not None and i % max(1, int(fps // 4)) == 0:
            self.opts.progress(Progress(now - t0, ts, self.duration, result.state,
                                        result.track.distance if result.track else None,
                                        math.hypot(self._world_state.vip.position[0] - pos[0],
                                                   self._world_state.vip.position[1] - pos[1]),
                                        len(result.hazards), result.reason))
        return result.state == "landed"

    def _armed(self) -> bool:
        if self.vehicle is not None:
            return bool(self.vehicle.model.state.armed)
        try:
            return bool(self.link.telemetry().armed)
        except Exception:  # noqa: BLE001
            return False

    def _video_writer(self, out: Path | None) -> Any:
        if out is None:
            raise ScenarioError("--video needs --out DIR")
        from neo_flight.video import MissionVideo

        return MissionVideo(out / "camera.mp4", self.scenario.fps, (self.intrinsics.width, self.intrinsics.height))


class _NoVest:
    """Wraps the simulated detector for `--perception vest`: obstacles and persons from it, vests
    only from the real colour detector on the rendered frame."""

    def __init__(self, inner: SimDetector) -> None:
        self.inner = inner

    def detect(self, frame: Frame):
        return [d for d in self.inner.detect(frame) if not d.is_vip]


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


def _tmpdir() -> str:
    import tempfile

    return tempfile.mkdtemp(prefix="neo-flight-sim-")


def run_scenario(scenario: str | Path | Scenario = "default", **kw: Any) -> dict:
    """Convenience: run one scenario with `RunOptions(**kw)` and return its metrics."""
    return SimRunner(RunOptions(scenario=scenario, **kw)).run()
