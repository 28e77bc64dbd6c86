"""`neo-flight sim dataset --protocol paper`: the paper's evaluation protocol (§5.2) rendered by the simulator.

Writes a labelled dataset (`neo_flight.evaluation.dataset` format) whose frames come from the
simulator's world, renderer and simulated perception: labels carry the simulated detector's boxes
(jitter, size bias, truncation, misses) and the true distance/height from the renderer; depth maps
are the simulated Monodepth2-like network's depth-like scores.

Protocol (frame counts configurable; the defaults keep a run to about a minute):
- static VIP: 3 VIPs of different heights x AM_Simple / AM_Complex / PM_Complex x 2-4 m in 0.5 m
  steps, drone hovering 1.5 m high behind the VIP; static clips keep every `video_stride`-th frame of
  a 30 FPS video (the detector's frame-to-frame wobble runs on between kept frames), as the paper
  samples frames from 10 s videos;
- static obstacles: bystander, bicycle, scooter, car, two instances each with the paper's heights
  (§5.4), 2-4 m in 0.5 m steps, vehicles seen side-on;
- dynamic runs: the drone follows the VIP at 2.5 m past stationary obstacles; VIP labelled at 30 FPS,
  obstacles at 1 FPS (Table 'video-dataset-summary'); the second run's light changes from AM_Simple to
  PM_Complex half-way, with the depth network's scale dropping by `sunset_scale_drop` (a sunset the
  static calibration has not seen: what dynamic recalibration is for);
- adversarial: the VIP bends, the VIP sits, a bystander truncated at the frame edge (Fig. adversarial).
"""
from __future__ import annotations

import logging
import math
import zlib
from dataclasses import replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from neo_flight.evaluation.dataset import DatasetWriter, FrameLabel, ObjectLabel
from neo_flight.types import CameraIntrinsics
from sim_sitl.render import DronePose, Renderer, RenderResult
from sim_sitl.sim_perception import (
    VIP_VEST_CLASS,
    DepthParams,
    DetectorParams,
    SimDepthModel,
    SimDetector,
)
from sim_sitl.world import OBSTACLE_KINDS, LightingKey, ObstacleSpec, PathLeg, VipSpec, World, WorldSpec

__all__ = ["PAPER_VIP_HEIGHTS", "PAPER_OBSTACLE_HEIGHTS", "generate_paper_dataset"]

log = logging.getLogger(__name__)

#: Three VIP proxies of different heights (the paper does not give them; typical adults).
PAPER_VIP_HEIGHTS = (1.62, 1.72, 1.84)
#: §5.4: bystanders 1.75/1.76 m, scooters 1.14/1.25 m, bicycles 0.95/1.18 m, cars 1.56/1.38 m.
PAPER_OBSTACLE_HEIGHTS = {"bystander": (1.75, 1.76), "scooter": (1.14, 1.25), "bicycle": (0.95, 1.18),
                          "car": (1.56, 1.38)}
DISTANCES = (2.0, 2.5, 3.0, 3.5, 4.0)
SCENES = ("AM_Simple", "AM_Complex", "PM_Complex")
FLIGHT_HEIGHT_M = 1.5
FOLLOW_DISTANCE_M = 2.5

Progress = Callable[[int, int, str], None]


class _Gen:
    def __init__(self, out_dir: Path, seed: int, intrinsics: CameraIntrinsics, depth_size: tuple[int, int],
                 hover_jitter_m: float, store_images: bool, progress: Progress | None, total: int) -> None:
        self.K = intrinsics
        self.depth_size = depth_size
        self.renderer = Renderer(intrinsics, depth_size=depth_size)
        self.seed = seed
        self.rng = np.random.default_rng([seed, 7])
        self.hover = hover_jitter_m
        self.images = store_images
        self.writer = DatasetWriter(out_dir, {
            "generator": "sim_sitl.dataset.generate_paper_dataset", "protocol": "paper", "seed": seed,
            "depth_score": "simulated Monodepth2-like depth (disp_to_depth of a sigmoid disparity)",
            "depth_size": list(depth_size),
        })
        self.index = 0
        self.progress, self.total = progress, total
        self.counts: dict[str, int] = {}
        self.missed = 0

    def perception(self, tag: str, depth_params: DepthParams | None = None) -> tuple[SimDetector, SimDepthModel]:
        # Per-setting streams (crc32 is stable across processes, unlike hash()): settings do not shift each other.
        sub = zlib.crc32(f"{self.seed}:{tag}".encode())
        dp = depth_params or DepthParams(size=list(self.depth_size))
        return SimDetector(DetectorParams(fp_rate=0.0), seed=sub), SimDepthModel(dp, seed=sub)

    def emit(self, rr: RenderResult, detector: SimDetector, depth_model: SimDepthModel, *, kind: str, sequence: str,
             label_obstacles: bool = True, vip_id: str | None = "vip1", skipped: int = 0) -> None:
        frame = rr.to_frame(self.index)
        for _ in range(skipped):  # video frames between two kept ones: the detector's wobble moves on
            detector.detect_with_truth(frame)
        objs: list[ObjectLabel] = []
        seen: set[str] = set()
        index_of = {o.object_id: i for i, o in enumerate(rr.objects)}
        dh, dw = rr.ids.shape
        for det, truth in detector.detect_with_truth(frame):
            if truth is None:
                continue
            # Which body the box centre sees (the paper's bicycle case: centre on the background).
            cu, cv = det.box.center
            r = min(dh - 1, int(cv * dh / self.K.height))
            c = min(dw - 1, int(cu * dw / self.K.width))
            me = index_of[truth.object_id]
            hit = int(rr.ids[r, c])  # -1 ground, -2 background, else the index of the body seen
            tags = ("centre_on_background",) if hit < 0 else (("centre_on_other_object",) if hit != me else ())
            # A nearer body inside the box is what makes LT fail (the KITTI cyclist case).
            b = det.box
            region = rr.ids[int(b.y1 * dh / self.K.height):max(1, int(math.ceil(b.y2 * dh / self.K.height))),
                            int(b.x1 * dw / self.K.width):max(1, int(math.ceil(b.x2 * dw / self.K.width)))]
            others = [int(i) for i in np.unique(region) if i >= 0 and i != me]
            if any(rr.objects[i].distance < truth.distance - 0.3 for i in others):
                tags += ("nearer_object_in_box",)
            if truth.is_vip:
                if det.class_name != VIP_VEST_CLASS:
                    continue  # the VIP's person box: the vest box is the VIP's measurement (paper §3)
                adv = tuple(p for p in (truth.posture,) if p in ("bend", "sit"))
                objs.append(ObjectLabel(VIP_VEST_CLASS, det.box, truth.distance, True,
                                        self.vip_vest_height, vip_id, adv, tags=tags))
            else:
                if not label_obstacles:
                    continue
                adv = ("truncated",) if truth.truncated else ()
                objs.append(ObjectLabel(det.class_name, det.box, truth.distance, False, truth.true_height,
                                        truth.object_id, adv, occluded=int(round(3 * truth.occluded_fraction)),
                                        tags=tags))
            seen.add(truth.object_id)
        self.missed += sum(1 for o in rr.objects if o.visible and o.object_id not in seen
                           and (label_obstacles or o.is_vip))
        depth = depth_model.infer(frame)
        label = FrameLabel(index=self.index, t=round(rr.t, 4), intrinsics=self.K, objects=tuple(objs),
                           sequence=sequence, kind=kind, scene=rr.scene)
        self.writer.add(label, depth=depth.scores, image=rr.image if self.images else None)
        self.index += 1
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.progress is not None and (self.index % 50 == 0 or self.index == self.total):
            self.progress(self.index, self.total, sequence)

    vip_vest_height = VipSpec().vest_height_m

    def pose(self, north: float, east: float, yaw: float = 0.0, jitter: bool = True) -> DronePose:
        j = self.rng.normal(0.0, self.hover, 3) if jitter and self.hover > 0 else np.zeros(3)
        return DronePose((north + j[0], east + j[1], -FLIGHT_HEIGHT_M + j[2]), yaw)


def _far_vip(height: float = 1.72) -> VipSpec:
    """A VIP standing behind the camera (static-obstacle scenes have no VIP in view)."""
    return VipSpec(height_m=height, start=[-60.0, 0.0])


def _depth_extent(kind: str, yaw_deg: float) -> float:
    length, width, _ = OBSTACLE_KINDS[kind].size
    return 0.5 * (width if abs(math.sin(math.radians(yaw_deg))) > 0.5 else length)


def generate_paper_dataset(
    out_dir: str | Path,
    seed: int = 0,
    frames_per_setting: int = 12,
    obstacle_frames_per_setting: int = 4,
    dynamic_seconds: float = 24.0,
    adversarial_frames: int = 30,
    intrinsics: CameraIntrinsics | None = None,
    depth_size: tuple[int, int] = (256, 80),
    sunset_scale_drop: float = 0.15,
    hover_jitter_m: float = 0.01,
    video_stride: int = 5,
    store_images: bool = False,
    vip_heights: Sequence[float] = PAPER_VIP_HEIGHTS,
    progress: Progress | None = None,
) -> dict:
    """Render the paper's protocol into `out_dir`; returns a summary (frame counts per kind, misses)."""
    K = intrinsics or CameraIntrinsics.from_fov(1280, 720, 82.6)  # the Tello: 720p, 82.6 deg diagonal
    if frames_per_setting < 1 or obstacle_frames_per_setting < 1 or video_stride < 1:
        raise ValueError("frames per setting and video_stride must be >= 1")
    n_dyn = int(round(dynamic_seconds * 30))
    total = (len(vip_heights) * len(SCENES) * len(DISTANCES) * frames_per_setting
             + 4 * 2 * len(DISTANCES) * obstacle_frames_per_setting + 2 * n_dyn + 3 * adversarial_frames)
    g = _Gen(Path(out_dir), seed, K, depth_size, hover_jitter_m, store_images, progress, total)
    dt = 1.0 / 30.0
    # The world precomputes the VIP's script at 50 Hz: keep each static script just long enough.
    hold = (max(frames_per_setting, obstacle_frames_per_setting) * video_stride + adversarial_frames + 30) * dt + 2.0
    try:
        # ---- static VIP
        for v, h in enumerate(vip_heights):
            vip = VipSpec(height_m=h)
            for scene in SCENES:
                world = World(WorldSpec(vip=vip, path=[PathLeg(kind="stop", duration_s=hold)],
                                        lighting=[LightingKey(0.0, scene)]), seed=seed)
                for d in DISTANCES:
                    det, dm = g.perception(f"vip{v}{scene}{d}")
                    for k in range(frames_per_setting):
                        t = k * video_stride * dt
                        rr = g.renderer.render(t, g.pose(-vip.depth_m / 2 - d, 0.0), world.at(t))
                        g.emit(rr, det, dm, kind="static_vip", sequence=f"vip{v + 1}_{scene}_{d:g}m",
                               skipped=video_stride - 1,
                               vip_id=f"vip{v + 1}")
        # ---- static obstacles
        for kind, heights in PAPER_OBSTACLE_HEIGHTS.items():
            for i, h in enumerate(heights):
                scene = SCENES[1 + i % 2]
                yaw = 0.0 if kind == "bystander" else 90.0
                for d in DISTANCES:
                    north = d + _depth_extent(kind, yaw)
                    spec = WorldSpec(vip=_far_vip(), path=[PathLeg(kind="stop", duration_s=hold)],
                                     obstacles=[ObstacleSpec(id=f"{kind}{i + 1}", kind=kind, position=[north, 0.0],
                                                             yaw_deg=yaw, height_m=h)],
                                     lighting=[LightingKey(0.0, scene)])
                    world = World(spec, seed=seed)
                    det, dm = g.perception(f"obs{kind}{i}{d}")
                    for k in range(obstacle_frames_per_setting):
                        t = k * video_stride * dt
                        rr = g.renderer.render(t, g.pose(0.0, 0.0), world.at(t))
                        g.emit(rr, det, dm, kind="static_obstacle", sequence=f"{kind}{i + 1}_{d:g}m",
                               skipped=video_stride - 1)
        # ---- dynamic runs: follow at 2.5 m past stationary obstacles
        obstacles = [
            ObstacleSpec(id="bystander_d1", kind="bystander", position=[7.0, 1.3], height_m=1.76),
            ObstacleSpec(id="bicycle_d1", kind="bicycle", position=[12.0, -1.6], yaw_deg=10.0, height_m=1.18),
            ObstacleSpec(id="scooter_d1", kind="scooter", position=[16.5, 1.5], yaw_deg=-15.0, height_m=1.14),
            ObstacleSpec(id="car_d1", kind="car", position=[21.0, -3.0], height_m=1.56),
            ObstacleSpec(id="bystander_d2", kind="bystander", position=[24.0, 1.1], height_m=1.75),
        ]
        for run in (1, 2):
            half = dynamic_seconds / 2
            lighting = [LightingKey(0.0, "AM_Simple")] + ([LightingKey(half, "PM_Complex", 2.0)] if run == 2 else [])
            vip = VipSpec(height_m=vip_heights[1])
            spec = WorldSpec(vip=vip, path=[PathLeg(kind="walk", speed_mps=1.0, duration_s=dynamic_seconds + 5)],
                             obstacles=obstacles, lighting=lighting)
            world = World(spec, seed=seed + run)
            dp = DepthParams(size=list(depth_size))
            if run == 2:  # the evening of this run is a sunset the calibration never saw
                pm = dp.scenes["PM_Complex"]
                dp = replace(dp, scenes={**dp.scenes, "PM_Complex": replace(
                    pm, scale=pm.scale * (1.0 - sunset_scale_drop))})
            det, dm = g.perception(f"dyn{run}", dp)
            for k in range(n_dyn):
                t = k * dt
                ws = world.at(t)
                n, e, _ = ws.vip.position
                hd = ws.vip.heading
                back = FOLLOW_DISTANCE_M + vip.depth_m / 2
                pose = g.pose(n - back * math.cos(hd), e - back * math.sin(hd), hd, jitter=False)
                rr = g.renderer.render(t, pose, ws)
                g.emit(rr, det, dm, kind="dynamic", sequence=f"dynamic_run{run}",
                       label_obstacles=(k % 30 == 0), vip_id="vip2")
        # ---- adversarial: bend, sit, truncated bystander
        for posture in ("bend", "sit"):
            vip = VipSpec(height_m=vip_heights[1])
            world = World(WorldSpec(vip=vip, path=[PathLeg(kind=posture, duration_s=hold)],
                                    lighting=[LightingKey(0.0, "AM_Complex")]), seed=seed)
            det, dm = g.perception(f"adv{posture}")
            for k in range(adversarial_frames):
                t = 2.0 + k * dt  # after the posture transition
                rr = g.renderer.render(t, g.pose(-vip.depth_m / 2 - FOLLOW_DISTANCE_M, 0.0), world.at(t))
                g.emit(rr, det, dm, kind="adversarial", sequence=f"adv_vip_{posture}", vip_id="vip2")
        vip = VipSpec(height_m=vip_heights[1], start=[0.0, 0.5])
        half_w = FOLLOW_DISTANCE_M * (K.cx / K.fx)  # lateral half-width of the view at 2.5 m
        world = World(WorldSpec(vip=vip, path=[PathLeg(kind="stop", duration_s=hold)],
                                obstacles=[ObstacleSpec(id="bystander_trunc", kind="bystander",
                                                        position=[0.14, -half_w], height_m=1.76)],
                                lighting=[LightingKey(0.0, "AM_Complex")]), seed=seed)
        det, dm = g.perception("advtrunc")
        for k in range(adversarial_frames):
            t = k * dt
            rr = g.renderer.render(t, g.pose(-vip.depth_m / 2 - FOLLOW_DISTANCE_M, 0.0), world.at(t))
            g.emit(rr, det, dm, kind="adversarial", sequence="adv_bystander_truncated", vip_id="vip2")
    finally:
        g.writer.close()
    summary = {"frames": g.index, "by_kind": dict(g.counts), "missed_detections": g.missed,
               "out_dir": str(out_dir), "seed": seed}
    log.info("paper-protocol dataset: %s", summary)
    return summary
