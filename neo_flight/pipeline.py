"""Frame -> SceneEstimate: the per-frame perception stage, composed of parts handed in.

`Perception.process(frame)` is synchronous and deterministic (lockstep runs use it);
`submit(frame)` + `latest()` run the same work in a worker thread so a slow network never stalls
the control loop (the newest pending frame wins; replaced frames are counted as dropped).

Perception builds no networks: the wiring (`neo_flight.app.wiring.make_perception`) builds the
detector, the depth model, the vest detector and re-ID from the config and hands them in; a part
not handed in is absent. The seams: identity `pipeline_identity`, reliability `pipeline_reliability`,
scene estimation `pipeline_scene` (+ `pipeline_regions`), the worker thread `pipeline_worker`.

Decisions (see the issue note): distances are forward depth z along the optical axis (what the
pinhole model and depth networks give); `SceneEstimate.vip` is the VIP's person box (vest box when
no person box) with is_vip=True; Regression and Geometric use the vest box, Neo the person box.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter
from typing import Any, Callable

import cv2
import numpy as np

from neo_flight.config import FlightConfig
from neo_flight.errors import InvalidInputError, NeoFlightError
from neo_flight.estimation.ground_contact import feet_references, ground_contact_estimates
from neo_flight.geometry import camera_intrinsics
from neo_flight.perception.depth_rate import DepthSchedule
from neo_flight.perception.resize_cache import frame_scope
from neo_flight.perception.vest import VEST_CLASS
from neo_flight.pipeline_identity import PERSON_CLASSES, TRACK_TIMEOUT_S, VipIdentity, VipTrack
from neo_flight.pipeline_regions import VIP_MASK_MARGIN, _grown, unoccluded_part  # noqa: F401 (re-exported)
from neo_flight.pipeline_reliability import is_blurred, reference_check
from neo_flight.pipeline_scene import SceneEstimators, load_calibration, object_estimate
from neo_flight.pipeline_worker import PerceptionWorker
from neo_flight.types import (
    Box,
    CameraIntrinsics,
    Clock,
    DepthMap,
    Detection,
    Frame,
    MonotonicClock,
    SceneEstimate,
)

__all__ = ["Perception", "VEST_CLASS", "PERSON_CLASSES"]

log = logging.getLogger(__name__)

#: Re-exported for the tests and older imports (the identity module holds it now).
_TRACK_TIMEOUT_S = TRACK_TIMEOUT_S


class Perception(PerceptionWorker):
    """The per-frame perception and estimation stage (see module doc)."""

    def __init__(self, config: FlightConfig | None = None, *, detector: Any = None, vip_detector: Any = None,
                 depth_model: Any = None, intrinsics: CameraIntrinsics | None = None, calibration: Any = None,
                 clock: Clock | None = None, reid: Any = None) -> None:
        """`vip_detector` None: with `models.vip_detector: detector` the detector finds the VIP class
        itself; with `vest` no vest detector runs (the wiring hands in the configured one)."""
        self.config = config or FlightConfig()
        m = self.config.models
        self.clock = clock or MonotonicClock()
        self.detector = detector
        if vip_detector is None and m.vip_detector == "detector":
            vip_detector = detector  # the detector has a VIP class
        self.vip_detector = vip_detector
        self.depth_model = depth_model
        self.depth_schedule = None if depth_model is None else \
            DepthSchedule(depth_model, m.depth_interval_s, threaded=m.depth_thread)
        self.identity = VipIdentity(m, reid)
        self._intrinsics = intrinsics
        self._intr_cache: dict[tuple[int, int], CameraIntrinsics] = {}
        self.calibration = load_calibration(self.config, calibration)
        self.estimators = SceneEstimators(self.config, self.calibration)
        self._init_worker()

    # ------------------------------------------------------------------ the parts' faces
    @property
    def reid(self) -> Any:
        return self.identity.reid

    @property
    def reid_embedding(self) -> np.ndarray | None:
        return self.identity.reid_embedding

    @property
    def _track(self) -> VipTrack | None:
        return self.identity.track

    @property
    def regression(self) -> Any:
        return self.estimators.regression

    @property
    def neo(self) -> Any:
        return self.estimators.neo

    @property
    def recalibrator(self) -> Any:
        return self.estimators.recalibrator

    @property
    def focal_px(self) -> float | None:
        return self.estimators.focal_px

    @property
    def vest_height_m(self) -> float:
        return self.estimators.vest_height_m

    def enroll(self, frame: Frame | np.ndarray, box: Box) -> np.ndarray:
        """Store the VIP's re-ID embedding from their person box in a calibration frame."""
        return self.identity.enroll(frame, box)

    def _neo_score(self, depth: DepthMap, box: Box) -> float:
        return self.estimators.neo_score(depth, box)

    # ------------------------------------------------------------------ helpers
    def intrinsics_for(self, frame: Frame) -> CameraIntrinsics:
        """The camera intrinsics at this frame's size (given, the frame's own, or the config's, scaled)."""
        w, h = frame.width, frame.height
        base = self._intrinsics or frame.intrinsics
        if base is not None and (base.width, base.height) == (w, h):
            return base
        key = (w, h)
        if key not in self._intr_cache:
            src = base or camera_intrinsics(self.config.camera)
            self._intr_cache[key] = src if (src.width, src.height) == key else src.scaled_to(w, h)
        return self._intr_cache[key]

    @staticmethod
    def _timed(name: str, fn: Callable[[], Any], timings: dict[str, float], rejected: Counter) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        except (NeoFlightError, ValueError, RuntimeError, cv2.error) as exc:  # never crash the flight loop
            rejected[f"{name}_error"] += 1
            log.warning("%s failed on a frame: %s", name, exc)
            return None
        finally:
            timings[name] = time.perf_counter() - t0

    # ------------------------------------------------------------------ per frame
    def process(self, frame: Frame) -> SceneEstimate:
        """Everything about one frame, synchronously (deterministic for a deterministic input)."""
        if not isinstance(frame, Frame):
            raise InvalidInputError(f"process() takes a Frame, got {type(frame).__name__}")
        with frame_scope():  # one resize per size, shared by the detectors and the depth network
            return self._process(frame)

    def _process(self, frame: Frame) -> SceneEstimate:
        timings: dict[str, float] = {}
        rejected: Counter = Counter()
        dets = []
        if self.detector is not None:
            dets = self._timed("detector", lambda: self.detector.detect(frame), timings, rejected) or []
        vip_dets = []
        if self.vip_detector is not None and self.vip_detector is not self.detector:
            vip_dets = self._timed("vip_detector", lambda: self.vip_detector.detect(frame), timings, rejected) or []
        else:
            timings["vip_detector"] = 0.0
        depth, depth_age = self._depth_for(frame, timings, rejected)
        # the networks' own inference inside those stages (the rest is the pipeline's overhead)
        inf = (getattr(self.detector, "last_timings", None) or {}).get("inference")
        if isinstance(inf, float):
            timings["detector.inference"] = inf
        if self.depth_schedule is not None and self.depth_schedule.last_run_s > 0:
            timings["depth.inference"] = float((getattr(self.depth_model, "last_timings", None) or {})
                                               .get("inference", 0.0))
        t0 = time.perf_counter()
        scene = self._estimate_scene(frame, list(dets) + list(vip_dets), depth, rejected, depth_age)
        timings["estimation"] = time.perf_counter() - t0
        return dataclasses.replace(scene, timings=timings, rejected=dict(rejected), depth_age_s=depth_age,
                                   latency=max(0.0, self.clock.now() - frame.t), dropped_frames=self.dropped_frames)

    def _depth_for(self, frame: Frame, timings: dict[str, float], rejected: Counter
                   ) -> tuple[DepthMap | None, float | None]:
        """The depth map for this frame (see `DepthSchedule`) and its age, s."""
        if self.depth_schedule is None:
            return None, None
        got = self._timed("depth", lambda: self.depth_schedule.get(frame), timings, rejected)
        if not got or got[0] is None:
            return None, None
        return got[0], max(0.0, float(frame.t) - float(got[1]))

    def _estimate_scene(self, frame: Frame, dets: list[Detection], depth: DepthMap | None,
                        rejected: Counter, depth_age: float | None = None) -> SceneEstimate:
        """Identity -> reliability -> the VIP track -> the VIP's and the obstacles' estimates."""
        intr = self.intrinsics_for(frame)
        W, H = intr.width, intr.height
        vests, persons, others = self.identity.split(dets)
        who = self.identity.identify(frame, vests, persons)
        vest, person = who.vest, who.person
        vip_det = None
        vip_estimates, measurements = (), ()
        reliable, blurred, recalibrated = True, False, False
        if vest is not None:
            shape_det = person or vest
            check = reference_check(vest.box, person.box if person else None, W, H,
                                    self.identity.track, self.config.estimation.reference_jump)
            reliable = check.reliable
            if check.why:
                log.debug("reference unreliable: %s", check.why)
            if not who.ambiguous:  # an unconfirmed candidate must not become the VIP's track
                self.identity.update_track(frame.t, vest.box, person.box if person else None, reliable, W, H)
            blurred = is_blurred(frame, shape_det.box, self.config.estimation.blur_threshold)
            vip_det = dataclasses.replace(shape_det, is_vip=True, track_id=0)
            vest_det = dataclasses.replace(vest, is_vip=True, track_id=0)
            got = self.estimators.vip(frame, vest_det, vip_det, depth, depth_age, intr, reliable=reliable,
                                      blurred=blurred, rejected=rejected, may_read_far=check.may_read_far)
            vip_estimates, measurements, recalibrated = got.estimates, got.measurements, got.recalibrated
        others = others + [d for i, d in enumerate(persons) if i not in who.withheld]
        obstacles = self.estimators.obstacles(others, vip_det.box if vip_det is not None else None, depth,
                                              depth_age, intr, rejected)
        # issue 14: each obstacle's ground contact against the VIP's feet, a third estimator for the fusion
        # (while the VIP bends or sits, scaled from the vest width, not the height sources that then read far;
        # the doubt `nearest` uses, pipeline_scene: after the reference check rebased on a sit it passes again)
        heights_far = any(bool(m.may_read_far) for m in measurements)  # one flag per frame (pipeline_scene)
        feet = feet_references(vip_estimates, heights_may_read_far=heights_far) if vest is not None else ()
        obstacles += ground_contact_estimates(obstacles, person.box if vest is not None and person else None,
                                              feet, intr, self.config.camera.pitch_rad,
                                              make=lambda d, m, z: object_estimate(d, m, z, intr))
        neo = self.estimators.neo
        return SceneEstimate(
            t=frame.t, frame_index=frame.index, vip=vip_det, vip_measurements=tuple(measurements),
            vip_estimates=tuple(vip_estimates), obstacles=tuple(obstacles), identity_ambiguous=who.ambiguous,
            identity_reason=who.reason, blurred=blurred, reference_reliable=reliable,
            heights_may_read_far=heights_far if vest is not None else None, recalibrated=recalibrated,
            neo_coefficients=(neo.m, neo.s) if neo is not None else None,
        )
