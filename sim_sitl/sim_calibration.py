"""Pre-flight calibration in the simulator, the way the paper calibrates (§3.1, §4.3):

the VIP stands still in AM_Simple light at 2, 2.5, ... 4 m in front of the hovering drone;
10 frames per distance through simulated perception give the vest boxes (Regression) and
LT depth scores of the VIP box (Neo's best pair); the focal length is the camera's own.
"""
from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np

from neo_flight.calibration_file import Calibration, FocalCalibration, NeoCalibration, RegressionCalibration
from neo_flight.config import EstimationConfig
from neo_flight.errors import CalibrationError
from neo_flight.estimation import RegressionEstimator, normalize_score, select_calibration_pair
from neo_flight.types import Box, CameraIntrinsics
from sim_sitl.render import DronePose, Renderer
from sim_sitl.world import LightingKey, PathLeg, World, WorldSpec

__all__ = ["calibrate_in_sim", "CALIBRATION_DISTANCES"]

log = logging.getLogger(__name__)

#: The paper's calibration distances (§4.3): 2-4 m in 0.5 m steps.
CALIBRATION_DISTANCES = (2.0, 2.5, 3.0, 3.5, 4.0)


def calibrate_in_sim(
    world_spec: WorldSpec,
    renderer: Renderer,
    detector: Any,
    depth_model: Any,
    *,
    estimation: EstimationConfig | None = None,
    frames_per_distance: int = 10,
    flight_height_m: float = 1.5,
    distances: tuple[float, ...] = CALIBRATION_DISTANCES,
) -> Calibration:
    """A `Calibration` (Regression, focal length, Neo best pair + n_o samples) from simulated frames."""
    est = estimation or EstimationConfig()
    vip = dataclasses.replace(world_spec.vip, start=[0.0, 0.0], heading_deg=0.0)
    spec = dataclasses.replace(
        world_spec,
        vip=vip,
        path=[PathLeg(kind="stop", duration_s=5.0)],
        obstacles=[],
        lighting=[LightingKey(t_s=0.0, scene="AM_Simple")],
    )
    world = World(spec, seed=0)
    state = world.at(0.0)
    vest_boxes: list[Box] = []
    vest_dists: list[float] = []
    samples: dict[float, list[float]] = {}
    all_scores: list[float] = []
    all_dists: list[float] = []
    index = 0
    for d in distances:
        # the camera's nearest-surface distance is d: stand the drone d + half the VIP's depth behind
        pose = DronePose((-(d + 0.5 * vip.depth_m), 0.0, -flight_height_m), 0.0, 0.0)
        for k in range(frames_per_distance):
            t = index / 30.0
            render = renderer.render(t, pose, state, rgb=False)
            frame = render.to_frame(index)
            index += 1
            truth = render.vip()
            if truth is None or truth.box is None:
                continue
            dets = detector.detect(frame)
            vest = next((x for x in dets if x.is_vip), None)
            person = next((x for x in dets if x.class_name == "person" and vest is not None
                           and x.box.contains_point(*vest.box.center)), None)
            if vest is not None:
                vest_boxes.append(vest.box)
                vest_dists.append(truth.distance)
            if depth_model is not None and (person is not None or vest is not None):
                depth = depth_model.infer(frame)
                box = depth.to_map((person or vest).box)
                score = normalize_score(depth.scores, box, est.normalization, percentile=est.percentile,
                                        stride=est.stride)
                samples.setdefault(round(d, 3), []).append(score)
                all_scores.append(score)
                all_dists.append(truth.distance)
    if len(vest_boxes) < 6:
        raise CalibrationError(
            f"simulated calibration saw the vest in only {len(vest_boxes)} frames: check the scenario's VIP"
        )
    reg = RegressionEstimator.fit(vest_boxes, vest_dists, features=tuple(est.regression_features))
    fr = reg.fit_range
    regression = RegressionCalibration(reg.a, reg.b, reg.c, reg.intercept, tuple(reg.features), fr, reg.monotonic)
    intr: CameraIntrinsics = renderer.intrinsics
    focal = FocalCalibration(focal_px=intr.fy, q1=intr.fy, q3=intr.fy, n=0)
    neo = None
    if samples:
        pair, m, s, table = select_calibration_pair(samples, min_separation=1.0)
        chosen = [i for i, dist in enumerate(all_dists) if any(abs(dist - p) < 0.2 for p in pair)]
        neo = NeoCalibration(
            m=m, s=s, method=est.normalization, percentile=est.percentile, stride=est.stride, pair=tuple(pair),
            scores=tuple(float(all_scores[i]) for i in chosen), distances=tuple(float(all_dists[i]) for i in chosen),
        )
        log.info("sim calibration: regression %s, neo pair %s m=%.3f s=%.3f", reg, pair, m, s)
    return Calibration(regression=regression, focal=focal, neo=neo, vest_height_m=vip.vest_height_m,
                       source="simulated calibration (paper §4.3 protocol)",
                       notes=(f"{len(vest_boxes)} vest frames, distances {list(distances)}",))


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")
