"""Frame -> SceneEstimate: detectors, depth network, VIP identity, every estimator, recalibration.

`Perception.process(frame)` is synchronous and deterministic (lockstep runs use it);
`submit(frame)` + `latest()` run the same work in a worker thread so a slow network never stalls
the control loop (the newest pending frame wins; replaced frames are counted as dropped).

Decisions (see the issue note): distances are forward depth z along the optical axis (what the
pinhole model and depth networks give), so positions are (z*(u-cx)/fx, z*(v-cy)/fy, z) for the box
centre (u, v); `SceneEstimate.vip` is the VIP's person box (vest box when no person box) with
is_vip=True; Regression and Geometric use the vest box, Neo the person box.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from neo_flight.config import FlightConfig
from neo_flight.errors import EstimationError, InvalidInputError, NeoFlightError
from neo_flight.estimation import GeometricEstimator, NeoEstimator, Recalibrator, RegressionEstimator, canonical_class
from neo_flight.geometry import camera_intrinsics
from neo_flight.perception.vest import VEST_CLASS
from neo_flight.perception.depth_rate import DepthSchedule
from neo_flight.perception.from_config import depth_from_config, detector_from_config, reid_from_config
from neo_flight.perception.resize_cache import frame_scope
from neo_flight.pipeline_identity import dominant_vest
from neo_flight.pipeline_regions import VIP_MASK_MARGIN, _grown, unoccluded_part  # noqa: F401 (re-exported)
from neo_flight.pipeline_worker import PerceptionWorker
from neo_flight.types import (
    Box,
    CameraIntrinsics,
    Clock,
    DepthMap,
    Detection,
    Frame,
    MonotonicClock,
    ObjectEstimate,
    SceneEstimate,
    VipMeasurement,
)

__all__ = ["Perception", "VEST_CLASS", "PERSON_CLASSES"]

log = logging.getLogger(__name__)

#: Detector classes that are people (a VIP candidate when they hold the vest).
PERSON_CLASSES = ("person", "pedestrian", "bystander", "vip person")
#: A person box holds a vest when at least this share of the vest box lies inside it.
_CONTAIN_FRAC = 0.8
#: Candidates whose identity costs differ by less than this are ambiguous.
#: Track cost (centre shift in box heights + |log size ratio|) beyond which a vest is not the VIP.
_JUMP_COST = 1.0
_AMBIGUITY_MARGIN = 0.35
#: The VIP track is forgotten after this long unseen, s.
_TRACK_TIMEOUT_S = 2.0
#: After this long continuously unreliable, the posture baseline is rebuilt, s.
_REBASE_S = 5.0


@dataclass
class _VipTrack:
    vest: Box
    person: Box | None
    t: float
    #: Recent reliable aspects (h/w) of the vest box and of the untruncated person box.
    vest_aspects: deque = field(default_factory=lambda: deque(maxlen=15))
    person_aspects: deque = field(default_factory=lambda: deque(maxlen=15))
    unreliable_since: float | None = None


class Perception(PerceptionWorker):
    """The per-frame perception and estimation stage (see module doc)."""

    def __init__(self, config: FlightConfig | None = None, *, detector: Any = None, vip_detector: Any = None,
                 depth_model: Any = None, intrinsics: CameraIntrinsics | None = None, calibration: Any = None,
                 clock: Clock | None = None, reid: Any = None) -> None:
        self.config = config or FlightConfig()
        m = self.config.models
        self.clock = clock or MonotonicClock()
        self.detector = detector if detector is not None else self._detector_from_config()
        if vip_detector is None:
            if m.vip_detector == "vest":
                from neo_flight.perception.vest import VestDetector

                vip_detector = VestDetector(self.config.vest)
            else:
                vip_detector = self.detector  # the detector has a VIP class
        self.vip_detector = vip_detector
        self.depth_model = depth_model if depth_model is not None else self._depth_from_config()
        self.depth_schedule = None if self.depth_model is None else \
            DepthSchedule(self.depth_model, m.depth_interval_s, threaded=m.depth_thread)
        self.reid = reid if reid is not None else self._reid_from_config()
        self.reid_embedding: np.ndarray | None = None
        self._intrinsics = intrinsics
        self._intr_cache: dict[tuple[int, int], CameraIntrinsics] = {}
        self._vip_classes = {canonical_class(VEST_CLASS), canonical_class(m.vip_class)}
        self._person_classes = {canonical_class(c) for c in PERSON_CLASSES}
        self.calibration = self._load_calibration(calibration)
        self._setup_estimators()
        self._track: _VipTrack | None = None
        #: Whether a VIP track ever existed (before it, `dominant_vest` picks the VIP among several vests).
        self._ever_tracked = False
        self._geo_cache: dict[float, GeometricEstimator] = {}
        self._init_worker()

    # ------------------------------------------------------------------ construction
    def _detector_from_config(self) -> Any:
        return detector_from_config(self.config.models)

    def _depth_from_config(self) -> Any:
        return depth_from_config(self.config.models)

    def _reid_from_config(self) -> Any:
        return reid_from_config(self.config.models)

    def _load_calibration(self, calibration: Any) -> Any:
        if calibration is None and self.config.estimation.calibration_file:
            calibration = self.config.estimation.calibration_file
        if isinstance(calibration, (str, Path)):
            from neo_flight.calibration_file import read_calibration

            return read_calibration(calibration)
        return calibration

    def _setup_estimators(self) -> None:
        est, cal = self.config.estimation, self.calibration
        self.vest_height_m = float(getattr(cal, "vest_height_m", None) or self.config.vest.vest_height_m)
        self.regression: RegressionEstimator | None = None
        reg = getattr(cal, "regression", None)
        if reg is not None:
            self.regression = reg.estimator()
        elif est.regression:
            r = est.regression
            self.regression = RegressionEstimator(r.get("a", 0.0), r.get("b", 0.0), r.get("c", 0.0),
                                                  r.get("intercept", 0.0), features=est.regression_features)
        focal = getattr(cal, "focal", None)
        self.focal_px: float | None = focal.focal_px if focal is not None else est.focal_px
        self.neo: NeoEstimator | None = None
        self.recalibrator: Recalibrator | None = None
        neo = getattr(cal, "neo", None)
        kw = {"percentile": est.percentile, "stride": est.stride}
        if neo is not None:
            self.neo = neo.estimator()
            rc = est.recalibration
            if rc.enabled and len(neo.scores) >= 2 and self.regression is not None:
                self.recalibrator = neo.recalibrator(rc)
        elif est.neo_m is not None and est.neo_s is not None:
            self.neo = NeoEstimator(est.neo_m, est.neo_s, est.normalization, **kw)

    def enroll(self, frame: Frame | np.ndarray, box: Box) -> np.ndarray:
        """Store the VIP's re-ID embedding from their person box in a calibration frame."""
        if self.reid is None:
            raise InvalidInputError("no re-ID model configured (models.reid): nothing to enroll")
        self.reid_embedding = self.reid.embed(frame, box)
        return self.reid_embedding

    # ------------------------------------------------------------------ helpers
    def intrinsics_for(self, frame: Frame) -> CameraIntrinsics:
        w, h = frame.width, frame.height
        base = self._intrinsics or frame.intrinsics
        if base is not None and (base.width, base.height) == (w, h):
            return base
        key = (w, h)
        if key not in self._intr_cache:
            src = base or camera_intrinsics(self.config.camera)
            self._intr_cache[key] = src if (src.width, src.height) == key else src.scaled_to(w, h)
        return self._intr_cache[key]

    def _geometric(self, intr: CameraIntrinsics) -> GeometricEstimator:
        f = self.focal_px or intr.fy
        g = self._geo_cache.get(f)
        if g is None:
            g = self._geo_cache[f] = GeometricEstimator(f, self.config.estimation.class_heights)
        return g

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

    # ------------------------------------------------------------------ identity
    def _split(self, dets: list[Detection]) -> tuple[list[Detection], list[Detection], list[Detection]]:
        vests, persons, others = [], [], []
        for d in dets:
            c = canonical_class(d.class_name)
            if d.is_vip or c in self._vip_classes:
                vests.append(d)
            elif c in self._person_classes:
                persons.append(d)
            else:
                others.append(d)
        # The same vest from two detectors: keep the better one.
        vests.sort(key=lambda d: -d.score)
        unique: list[Detection] = []
        for v in vests:
            if all(v.box.iou(u.box) < 0.6 for u in unique):
                unique.append(v)
        return unique, persons, others

    @staticmethod
    def _holder(vest: Box, persons: list[Detection]) -> int | None:
        """Index of the person box holding the vest (tightest horizontally centred), or None."""
        best, best_cost = None, math.inf
        for i, p in enumerate(persons):
            ix = max(0.0, min(vest.x2, p.box.x2) - max(vest.x1, p.box.x1))
            iy = max(0.0, min(vest.y2, p.box.y2) - max(vest.y1, p.box.y1))
            if ix * iy < _CONTAIN_FRAC * vest.area:
                continue
            cost = abs(vest.center[0] - p.box.center[0]) / p.box.width + p.box.area / max(vest.area, 1.0) * 1e-3
            if cost < best_cost:
                best, best_cost = i, cost
        return best

    def _identify(self, frame: Frame, vests: list[Detection], persons: list[Detection]
                  ) -> tuple[Detection | None, Detection | None, set[int], bool, str]:
        """(vest, person, person indices that are not obstacles, ambiguous, reason)."""
        track = self._track
        if track is not None and frame.t - track.t > _TRACK_TIMEOUT_S:
            track = self._track = None
        if not vests:
            # The vest is hidden but the person at the VIP's last box is still the VIP, not an obstacle.
            withheld = set()
            if track is not None and track.person is not None:
                withheld = {i for i, p in enumerate(persons) if p.box.iou(track.person) >= 0.5}
            return None, None, withheld, False, ""
        cands = []
        for v in vests:
            hi = self._holder(v.box, persons)
            cands.append((v, hi))
        reason = ""
        if len(cands) == 1 and self.reid_embedding is None and track is None:
            v, hi = cands[0]
            return v, persons[hi] if hi is not None else None, {hi} if hi is not None else set(), False, ""
        costs = []
        sims = []
        for v, hi in cands:
            cost = 0.0
            if track is not None:
                shape = persons[hi].box if hi is not None and track.person is not None else v.box
                ref = track.person if hi is not None and track.person is not None else track.vest
                (cx, cy), (rx, ry) = shape.center, ref.center
                cost += math.hypot(cx - rx, cy - ry) / ref.height + abs(math.log(shape.height / ref.height))
            sim = None
            if self.reid_embedding is not None and self.reid is not None and frame.image is not None:
                box = persons[hi].box if hi is not None else v.box
                try:
                    sim = float(np.dot(self.reid.embed(frame, box), self.reid_embedding))
                    cost += 2.0 * (1.0 - sim)
                except (NeoFlightError, ValueError, cv2.error) as exc:
                    log.debug("re-ID failed: %s", exc)
            costs.append(cost)
            sims.append(sim)
        order = sorted(range(len(cands)), key=lambda i: costs[i])
        best = order[0]
        ambiguous = False
        thr = self.config.models.reid_threshold
        if sims[best] is not None and sims[best] < thr:
            ambiguous, reason = True, f"re-ID similarity {sims[best]:.2f} of the best VIP candidate is below {thr:.2f}"
        elif track is not None and costs[best] > _JUMP_COST:
            # the only (or best) vest is far from where the VIP just was: a stranger in a vest, or the
            # VIP reappearing elsewhere; hold until the track times out rather than follow a stranger
            ambiguous, reason = True, (f"the best vest candidate jumps from the VIP's track (cost {costs[best]:.2f} "
                                       f"> {_JUMP_COST})")
        elif len(cands) > 1:
            have_cue = track is not None or any(s is not None for s in sims)
            dom = None if have_cue or self._ever_tracked else dominant_vest(cands)
            if dom is not None:
                best = dom  # issue 14: before the first track, the VIP is the one standing in front
            elif not have_cue:
                ambiguous, reason = True, f"{len(cands)} vest candidates and no VIP track or re-ID to choose between them"
            elif costs[order[1]] - costs[best] < _AMBIGUITY_MARGIN:
                ambiguous, reason = True, (f"{len(cands)} vest candidates fit the VIP track almost equally "
                                           f"(costs {costs[best]:.2f} vs {costs[order[1]]:.2f})")
        v, hi = cands[best]
        # When ambiguous, no vest holder is reported as an obstacle: the supervisor holds instead.
        withheld = {h for _, h in cands if h is not None} if ambiguous else ({hi} if hi is not None else set())
        return v, persons[hi] if hi is not None else None, withheld, ambiguous, reason

    def _reliability(self, vest: Box, person: Box | None, w: int, h: int) -> tuple[bool, str]:
        """Whether the VIP looks standing and whole (paper §5.6): the vest box (the reference's
        input) must not touch the frame edge, and neither the vest box nor the (untruncated) person
        box may jump in aspect or height against the track."""
        jump = self.config.estimation.reference_jump
        track = self._track
        reasons = []
        if vest.touches_edge(w, h, margin=2.0):
            reasons.append("vest box truncated at the frame edge")
        if track is not None:
            pairs = [("vest", vest, track.vest, track.vest_aspects)]
            if person is not None and track.person is not None and not person.touches_edge(w, h, 2.0) \
                    and not track.person.touches_edge(w, h, 2.0):
                pairs.append(("person", person, track.person, track.person_aspects))
            for name, box, prev, aspects in pairs:
                if aspects:
                    base = float(np.median(aspects))
                    if abs(box.aspect / base - 1.0) > jump:
                        reasons.append(f"{name} box aspect {box.aspect:.2f} vs {base:.2f} (bending or sitting)")
                if abs(box.height / prev.height - 1.0) > jump:
                    reasons.append(f"{name} box height jumped {prev.height:.0f} -> {box.height:.0f} px")
        return not reasons, "; ".join(reasons)

    def _update_track(self, t: float, vest: Box, person: Box | None, reliable: bool, w: int, h: int) -> None:
        track = self._track
        if track is None:
            track = self._track = _VipTrack(vest, person, t)
            self._ever_tracked = True
        track.vest, track.person, track.t = vest, person, t
        if reliable:
            track.vest_aspects.append(vest.aspect)
            if person is not None and not person.touches_edge(w, h, 2.0):
                track.person_aspects.append(person.aspect)
            track.unreliable_since = None
        elif track.unreliable_since is None:
            track.unreliable_since = t
        elif t - track.unreliable_since > _REBASE_S:
            # A long new posture: rebuild the baseline from here rather than flag it forever.
            track.vest_aspects.clear()
            track.person_aspects.clear()
            track.unreliable_since = None

    def _blurred(self, frame: Frame, box: Box) -> bool:
        img = frame.image
        if img is None:
            return False
        b = box.clipped(img.shape[1], img.shape[0])
        if b is None:
            return False
        crop = img[int(b.y1):int(math.ceil(b.y2)), int(b.x1):int(math.ceil(b.x2))]
        if crop.shape[0] < 3 or crop.shape[1] < 3:
            return False
        grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY) if crop.ndim == 3 else crop
        _, std = cv2.meanStdDev(cv2.Laplacian(grey, cv2.CV_64F))  # the variance of the Laplacian, in C
        return float(std[0, 0]) ** 2 < self.config.estimation.blur_threshold

    # ------------------------------------------------------------------ estimation
    @staticmethod
    def _estimate(det: Detection, method: str, distance: float, intr: CameraIntrinsics, *,
                  extrapolated: bool = False, score: float | None = None) -> ObjectEstimate:
        u, v = det.box.center
        z = float(distance)
        # Camera frame (x right, y down, z forward); distance is forward depth.
        pos = (z * (u - intr.cx) / intr.fx, z * (v - intr.cy) / intr.fy, z)
        span = (z * (det.box.x1 - intr.cx) / intr.fx, z * (det.box.x2 - intr.cx) / intr.fx)  # issue 14: extent
        return ObjectEstimate(det, method, z, intr.bearing(u), pos, extrapolated, score, span_x=span,
                              truncated=det.box.touches_edge(intr.width, intr.height, margin=2.0))

    def _neo_score(self, depth: DepthMap, box: Box) -> float:
        mb = depth.to_map(box).clipped(depth.width, depth.height)
        if mb is None:
            raise EstimationError(f"box {box.as_tuple()} lies outside the depth map")
        return self.neo.score(depth.scores, mb)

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
        est = self.config.estimation
        intr = self.intrinsics_for(frame)
        W, H = intr.width, intr.height
        vests, persons, others = self._split(dets)
        vest, person, withheld, ambiguous, reason = self._identify(frame, vests, persons)
        geo = self._geometric(intr)
        vip_estimates: list[ObjectEstimate] = []
        measurements: list[VipMeasurement] = []
        vip_det = None
        reliable, blurred, recalibrated = True, False, False
        if vest is not None:
            shape_det = person or vest
            shape = shape_det.box
            reliable, why = self._reliability(vest.box, person.box if person else None, W, H)
            if why:
                log.debug("reference unreliable: %s", why)
            if not ambiguous:  # an unconfirmed candidate must not become the VIP's track
                self._update_track(frame.t, vest.box, person.box if person else None, reliable, W, H)
            blurred = self._blurred(frame, shape)
            vip_det = dataclasses.replace(shape_det, is_vip=True, track_id=0)
            vest_det = dataclasses.replace(vest, is_vip=True, track_id=0)
            methods = est.vip_methods
            reg_d = None
            if "regression" in methods and self.regression is not None:
                try:
                    reg_d = self.regression.distance(vest.box)
                    vip_estimates.append(self._estimate(vest_det, "regression", reg_d, intr,
                                                        extrapolated=self.regression.is_extrapolated(vest.box)))
                except (EstimationError, InvalidInputError) as exc:
                    rejected["regression_error"] += 1
                    log.debug("regression: %s", exc)
            if "neo" in methods and self.neo is not None and depth is not None:
                try:
                    score = self._neo_score(depth, shape)
                    if self.recalibrator is not None and reg_d is not None:
                        m, s, recalibrated = self.recalibrator.update(frame.t, score, reg_d,
                                                                      reliable=reliable and not blurred)
                        self.neo.set_coefficients(m, s)
                    vip_estimates.append(dataclasses.replace(self._estimate(
                        vip_det, "neo", self.neo.distance_from_score(score), intr, score=score), depth_age_s=depth_age))
                except (EstimationError, InvalidInputError) as exc:
                    rejected["neo_error"] += 1
                    log.debug("neo: %s", exc)
            if "geometric" in methods:
                try:
                    d = geo.distance(vest.box, VEST_CLASS, true_height=self.vest_height_m)
                    vip_estimates.append(self._estimate(vest_det, "geometric", d, intr))
                except (EstimationError, InvalidInputError) as exc:
                    rejected["geometric_error"] += 1
                    log.debug("geometric: %s", exc)
            for e in vip_estimates:
                ok = not blurred and (reliable or e.method == "neo")
                measurements.append(VipMeasurement(frame.t, e.distance, e.method, e.bearing, None, ok,
                                                   depth_age_s=(e.depth_age_s or 0.0)))
        obstacles: list[ObjectEstimate] = []
        for i, d in enumerate(persons):
            if i not in withheld:
                others.append(d)
        for d in others:
            for method in est.obstacle_methods:
                try:
                    if method == "neo" and self.neo is not None and depth is not None:
                        region = unoccluded_part(d.box, _grown(vip_det.box)) if vip_det is not None else d.box
                        if region is None:
                            # the VIP covers most of this box: LT would measure the VIP (paper §4.2's
                            # nearer-object failure); Geometric still places the obstacle
                            rejected["neo_occluded_by_vip"] += 1
                            continue
                        score = self._neo_score(depth, region)
                        obstacles.append(dataclasses.replace(self._estimate(
                            d, "neo", self.neo.distance_from_score(score), intr, score=score), depth_age_s=depth_age))
                    elif method == "geometric":
                        obstacles.append(self._estimate(d, "geometric", geo.distance(d.box, d.class_name), intr))
                except (EstimationError, InvalidInputError) as exc:
                    rejected[f"{method}_error"] += 1
                    log.debug("%s on %s: %s", method, d.class_name, exc)
        return SceneEstimate(
            t=frame.t, frame_index=frame.index, vip=vip_det, vip_measurements=tuple(measurements),
            vip_estimates=tuple(vip_estimates), obstacles=tuple(obstacles), identity_ambiguous=ambiguous,
            identity_reason=reason, blurred=blurred, reference_reliable=reliable, recalibrated=recalibrated,
            neo_coefficients=(self.neo.m, self.neo.s) if self.neo is not None else None,
        )
