"""Scene estimation: distances and positions for the VIP and the obstacles, by every configured method.

`SceneEstimators` holds Regression, Neo (with its online recalibration) and Geometric, built from the
calibration (or the config's `estimation` section). Distances are forward depth z along the optical
axis, so positions are (z*(u-cx)/fx, z*(v-cy)/fy, z) for the box centre (u, v); Regression and
Geometric use the vest box, Neo the person box.
"""
from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from pathlib import Path
from typing import Any

from neo_flight.config import EstimationConfig, FlightConfig
from neo_flight.errors import EstimationError, InvalidInputError
from neo_flight.estimation import GeometricEstimator, NeoEstimator, Recalibrator, RegressionEstimator
from neo_flight.estimation.fusion import neo_variance_m2
from neo_flight.estimation.lateral_extent import pixel_lateral_span
from neo_flight.estimation.vest_width import VEST_WIDTH_METHOD, VestWidthEstimator
from neo_flight.perception.vest import VEST_CLASS
from neo_flight.pipeline_regions import _grown, unoccluded_part
from neo_flight.types import Box, CameraIntrinsics, DepthMap, Detection, Frame, ObjectEstimate, VipMeasurement

__all__ = ["SceneEstimators", "VipEstimates", "load_calibration", "object_estimate"]

log = logging.getLogger("neo_flight.pipeline")


def load_calibration(config: FlightConfig, calibration: Any) -> Any:
    """The calibration object: as given, or read from its file (`estimation.calibration_file` when None)."""
    if calibration is None and config.estimation.calibration_file:
        calibration = config.estimation.calibration_file
    if isinstance(calibration, (str, Path)):
        from neo_flight.calibration_file import read_calibration

        return read_calibration(calibration)
    return calibration


def object_estimate(det: Detection, method: str, distance: float, intr: CameraIntrinsics, *,
                    extrapolated: bool = False, score: float | None = None,
                    depth_age_s: float | None = None) -> ObjectEstimate:
    """The estimate of `det` at forward depth `distance` (camera frame: x right, y down, z forward)."""
    u, v = det.box.center
    z = float(distance)
    pos = (z * (u - intr.cx) / intr.fx, z * (v - intr.cy) / intr.fy, z)
    span = (z * (det.box.x1 - intr.cx) / intr.fx, z * (det.box.x2 - intr.cx) / intr.fx)  # issue 14: extent
    return ObjectEstimate(det, method, z, intr.bearing(u), pos, extrapolated, score, depth_age_s=depth_age_s,
                          span_x=span, truncated=det.box.touches_edge(intr.width, intr.height, margin=2.0),
                          side_cut=det.box.reaches_side(intr.width))


#: Classes long enough to be seen obliquely, whose box edge nearer the path is their far end: their extent comes
#: from their own depth pixels (estimation/lateral_extent.py). Thin ones (a bicycle, a person) keep the box's,
#: where background fills most of the box and their own pixels are few.
_LONG_CLASSES = frozenset({"car", "truck", "bus"})


def _trusted(method: str, *, reliable: bool, blurred: bool, posture: str) -> bool:
    """Whether a VIP reading goes to the filter unflagged. A posture fools the height sources or the width
    source, never both: a foreshortened vest (bending, sitting) flags Regression and Geometric, a narrowed
    one (turned) the width. Flagged readings are fused at a larger variance and still count for `nearest`."""
    if blurred:
        return False
    if method == "neo":
        return True
    if method == VEST_WIDTH_METHOD:
        return posture != "narrowed"
    return reliable and posture != "foreshortened"


@dataclasses.dataclass(frozen=True)
class VipEstimates:
    """The VIP's estimates of one frame, their measurements for the filter, and whether Neo recalibrated."""

    estimates: tuple[ObjectEstimate, ...]
    measurements: tuple[VipMeasurement, ...]
    recalibrated: bool


class SceneEstimators:
    """Regression, Neo (+ recalibration) and Geometric for one flight (see module doc)."""

    def __init__(self, config: FlightConfig, calibration: Any) -> None:
        est, cal = config.estimation, calibration
        self.config: EstimationConfig = est
        self.vest_height_m = float(getattr(cal, "vest_height_m", None) or config.vest.vest_height_m)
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
        if neo is not None:
            self.neo = neo.estimator()
            rc = est.recalibration
            if rc.enabled and len(neo.scores) >= 2 and self.regression is not None:
                self.recalibrator = neo.recalibrator(rc)
        elif est.neo_m is not None and est.neo_s is not None:
            self.neo = NeoEstimator(est.neo_m, est.neo_s, est.normalization, percentile=est.percentile,
                                    stride=est.stride)
        self._geo_cache: dict[float, GeometricEstimator] = {}
        self.vest_width = VestWidthEstimator(est.vest_width_window, est.vest_width_min_samples,
                                             est.vest_width_aspect_tol)

    def geometric(self, intr: CameraIntrinsics) -> GeometricEstimator:
        """Geometric at the calibrated focal length (else the camera's fy), cached per focal length."""
        f = self.focal_px or intr.fy
        g = self._geo_cache.get(f)
        if g is None:
            g = self._geo_cache[f] = GeometricEstimator(f, self.config.class_heights)
        return g

    def neo_score(self, depth: DepthMap, box: Box) -> float:
        """Neo's score of `box` (frame px) on the depth map."""
        mb = depth.to_map(box).clipped(depth.width, depth.height)
        if mb is None:
            raise EstimationError(f"box {box.as_tuple()} lies outside the depth map")
        return self.neo.score(depth.scores, mb)

    def vip(self, frame: Frame, vest: Detection, shape: Detection, depth: DepthMap | None,
            depth_age: float | None, intr: CameraIntrinsics, *, reliable: bool, blurred: bool,
            rejected: Counter, may_read_far: bool | None = None) -> VipEstimates:
        """Every configured method's estimate of the VIP: Regression and Geometric from the `vest` box,
        Neo from the `shape` (person) box; an unreliable reference only trusts Neo, a blurred one none.
        `may_read_far`: the reference check failed in a way that makes the height sources read far
        (pipeline_reliability.ReferenceCheck; None: whenever it failed)."""
        methods = self.config.vip_methods
        estimates: list[ObjectEstimate] = []
        recalibrated = False
        reg_d = None
        if "regression" in methods and self.regression is not None:
            try:
                reg_d = self.regression.distance(vest.box)
                estimates.append(object_estimate(vest, "regression", reg_d, intr,
                                                 extrapolated=self.regression.is_extrapolated(vest.box)))
            except (EstimationError, InvalidInputError) as exc:
                rejected["regression_error"] += 1
                log.debug("regression: %s", exc)
        if "neo" in methods and self.neo is not None and depth is not None:
            try:
                score = self.neo_score(depth, shape.box)
                if self.recalibrator is not None and reg_d is not None:
                    # issue 14's gating: no refit sample from a posture, blur, an extrapolated reference
                    # or a stale depth map (estimation/recalibration.py)
                    gated = reliable and not blurred and not self.regression.is_extrapolated(vest.box)
                    m, s, recalibrated = self.recalibrator.update(frame.t, score, reg_d, reliable=gated,
                                                                  depth_age_s=depth_age)
                    self.neo.set_coefficients(m, s)
                estimates.append(object_estimate(shape, "neo", self.neo.distance_from_score(score), intr,
                                                 score=score, depth_age_s=depth_age))
            except (EstimationError, InvalidInputError) as exc:
                rejected["neo_error"] += 1
                log.debug("neo: %s", exc)
        geo_d = None
        if "geometric" in methods:
            try:
                geo_d = self.geometric(intr).distance(vest.box, VEST_CLASS, true_height=self.vest_height_m)
                estimates.append(object_estimate(vest, "geometric", geo_d, intr))
            except (EstimationError, InvalidInputError) as exc:
                rejected["geometric_error"] += 1
                log.debug("geometric: %s", exc)
        # the vest's posture by its aspect against its standing baseline (estimation/vest_width.py), taken
        # before this frame joins it. It needs the vest box alone, so it runs with or without the width source:
        # without it, Regression and Geometric alone let a bend's onset break the 2 m rule (1.86 m, `adversarial`
        # seed 8, realistic), because only the reference check's 25 % jump saw the bend, and later
        change = self.vest_width.aspect_change(vest.box)
        posture = self.vest_width.posture_of(change)
        # The height sources' doubt for `nearest` (controllers/height_doubt.py): only what makes them read far, and a
        # foreshortening beyond box jitter. The realistic profile's jitter puts 1 frame in 7 below -8 % (the
        # width-sample tolerance) and 1 in 16 below -12 %: its runs of five frames anchored a stopped-VIP witness on
        # a walking VIP 11 times in 30 flights (`default`, `turns`, `adversarial` seeds 0-9), and each stopped the
        # drone for about a second. Below -15 % once, while a bend (-37 %) or a sit (-44 %) is seen as early at the
        # median and 0.03 s later at worst (issue 14 note).
        doubt = blurred or (not reliable if may_read_far is None else may_read_far) \
            or change < -self.config.doubt_foreshortening
        estimates += self._vest_width(vest, (reg_d, geo_d), intr, reliable=reliable and not blurred,
                                      rejected=rejected, read=VEST_WIDTH_METHOD in methods)
        # An unreliable reference (posture, truncation) leaves Neo and the vest width trusted; a blurred crop, none.
        # Neo's readings carry Neo's own error model (real PyDNet: 25 % in log distance, estimation/fusion.py),
        # not the filter's fixed variance: weighed as a few-centimetre source, a Neo reading 20 % short held
        # the filter while it gated out the two box sources that agreed with each other (issue 14). It governs
        # the d_min rules through `nearest` when it reads near while the box sources are in doubt (controllers/kalman.py).
        measurements = tuple(
            VipMeasurement(frame.t, e.distance, e.method, e.bearing,
                           neo_variance_m2(e.distance) if e.method == "neo" else None,
                           _trusted(e.method, reliable=reliable, blurred=blurred, posture=posture),
                           depth_age_s=(e.depth_age_s or 0.0), may_read_far=doubt)
            for e in estimates)
        return VipEstimates(tuple(estimates), measurements, recalibrated)

    def _vest_width(self, vest: Detection, references: tuple[float | None, ...], intr: CameraIntrinsics, *,
                    reliable: bool, rejected: Counter, read: bool = True) -> list[ObjectEstimate]:
        """Learn the vest's width and its standing aspect from this frame's box and height-based estimates (while
        the VIP stands), then, when `read` (the width source is configured), read the distance from the box's width
        (estimation/vest_width.py)."""
        # the reference is their mean: Regression and Geometric err on opposite sides on the realistic
        # profile (+5..+20 %, -3..-9 %), and a width learned from either alone inherited its bias
        refs = [d for d in references if d is not None]
        self.vest_width.observe(vest.box, sum(refs) / len(refs) if refs else None, intr.width, reliable=reliable)
        if not read or self.vest_width.width_times_focal is None:  # still learning: no reading yet, nothing wrong
            return []
        try:
            return [object_estimate(vest, VEST_WIDTH_METHOD, self.vest_width.distance(vest.box, intr.width), intr)]
        except EstimationError as exc:
            rejected["vest_width_error"] += 1
            log.debug("vest_width: %s", exc)
            return []

    def _pixel_span(self, depth: DepthMap, region: Box, intr: CameraIntrinsics) -> tuple[float, float] | None:
        """The object's lateral extent in `region` (frame px) from its own Neo depths, or None."""
        return pixel_lateral_span(depth.scores, depth.to_map(region), self.neo.m, self.neo.s,
                                  px_per_map_px=depth.frame_width / depth.width, cx=intr.cx, fx=intr.fx,
                                  stride=self.config.stride)

    def obstacles(self, dets: list[Detection], vip_box: Box | None, depth: DepthMap | None,
                  depth_age: float | None, intr: CameraIntrinsics, rejected: Counter) -> list[ObjectEstimate]:
        """Every configured method's estimate of each obstacle; Neo reads only the part of a box the VIP
        (`vip_box`, grown by its jitter) does not cover."""
        out: list[ObjectEstimate] = []
        geo = self.geometric(intr)
        for d in dets:
            for method in self.config.obstacle_methods:
                try:
                    if method == "neo" and self.neo is not None and depth is not None:
                        region = unoccluded_part(d.box, _grown(vip_box)) if vip_box is not None else d.box
                        if region is None:
                            # the VIP covers most of this box: LT would measure the VIP (paper §4.2's
                            # nearer-object failure); Geometric still places the obstacle
                            rejected["neo_occluded_by_vip"] += 1
                            continue
                        score = self.neo_score(depth, region)
                        est = object_estimate(d, "neo", self.neo.distance_from_score(score), intr,
                                              score=score, depth_age_s=depth_age)
                        span = self._pixel_span(depth, region, intr) if d.class_name in _LONG_CLASSES else None
                        if span is not None:
                            est = dataclasses.replace(est, span_x=span, span_at_edge_depth=True)
                        out.append(est)
                    elif method == "geometric":
                        out.append(object_estimate(d, "geometric", geo.distance(d.box, d.class_name), intr))
                except (EstimationError, InvalidInputError) as exc:
                    rejected[f"{method}_error"] += 1
                    log.debug("%s on %s: %s", method, d.class_name, exc)
        return out
