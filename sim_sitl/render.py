"""Renderer: what the drone's camera sees of the world, as ground truth (boxes, depth) and optionally RGB.

Frame meta contract (the simulator's camera, the runner and simulated perception rely on it):

    Frame(image=None | BGR uint8 (H, W, 3), t, index, intrinsics=<frame CameraIntrinsics>,
          meta={"truth": RenderResult, "hidden": frozenset[str] (optional)})

- `meta["truth"]` is the `RenderResult` below; `meta["hidden"]` (optional, set by the runner's
  fault injection, e.g. VIP occlusion) names object ids perception must not see.
- `RenderResult.objects`: one `GroundTruthObject` per body in the world (the VIP first, id "vip"),
  also when out of view (then `box` is None):
    object_id, class_name (COCO: person, car, bicycle, motorcycle), kind (vip, bystander, car,
    bicycle, scooter), is_vip, box (visible box: clipped at the frame edge and shrunk by occlusion,
    frame pixels, None = not visible), full_box (unclipped, unoccluded projection), truncated (the
    full box crosses a frame edge), occluded_fraction (0..1 of its in-frame pixels hidden by nearer
    bodies), distance (m: the paper's distance, horizontal, along the camera's forward direction,
    from the camera to the object's nearest surface point = camera z of that point for a level
    camera; also KITTI-like), range_m (horizontal Euclidean distance to the nearest surface point),
    center_distance (forward horizontal distance to the footprint centre), true_height (standing
    height, for Geometric*), height_now (current top height: lower when the VIP bends or sits),
    position_cam (x right, y down, z forward of the body centre, m), bearing (rad, positive right),
    posture, hi_vis_vest, vest_box / vest_full_box / vest_truncated / vest_occluded_fraction (the
    hazard vest, for bodies wearing one).
- `RenderResult.depth`: float32 (depth_h, depth_w) true camera z-depth, m, capped at `max_depth_m`,
  at the renderer's depth resolution (mapped to frame pixels by scaling, like every depth map);
  `ids`: int16 index into `objects` of the frontmost body per depth pixel (-1 ground, -2 background);
  `vest_mask`: bool, depth pixels showing a hi-vis vest.
- `RenderResult.lighting` is the world's `LightingState` (`scene` names AM_Simple / AM_Complex /
  PM_Complex); `image` is the BGR frame when rendered with rgb=True.

Method: each body is a few upright boxes (legs, torso, head; car body and cabin; wheels as rings) in
its own frame. Depth and occlusion: per body part, rays are intersected (slab test, vectorised)
only over the part's projected rectangle, into a z-buffer over the analytic ground/background
depth (a function of the image row only). Boxes come from the projected 3D extents (exact), and
the z-buffer shrinks a side only where occlusion actually moved it. RGB: textured ground and
background at half resolution, upscaled, then parts painted far to near with OpenCV polygons.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from neo_flight.errors import InvalidInputError
from neo_flight.types import Box, CameraIntrinsics, Frame
from sim_sitl.world import Body, LightingState, WorldState
from sim_sitl.render_geometry import BodyGeometry
from sim_sitl.render_zbuffer import NEAR as _NEAR, BodyRays, cast_body, part_rects, project, rects_overlap, union_rect

__all__ = ["DronePose", "GroundTruthObject", "RenderResult", "Renderer", "VEST_BGR", "body_parts"]

#: Fluorescent yellow-green of a hazard vest (BGR); OpenCV HSV hue 36, S 255, V 255.
VEST_BGR = (0, 255, 204)
#: A visible-box side moves to the z-buffer's edge only when occlusion moved it by more than this
#: many depth pixels (below it, the exact projected edge is kept).
_SHRINK_TOL_PX = 1.5


@dataclass(frozen=True)
class DronePose:
    """The camera's pose: drone position (world NED, m), yaw (rad) and camera pitch (rad, down positive)."""

    position: tuple[float, float, float]
    yaw: float
    camera_pitch: float = 0.0

    @classmethod
    def from_telemetry(cls, telemetry: Any, camera_pitch: float = 0.0) -> "DronePose":
        """From a `Telemetry` (position NED, attitude yaw)."""
        return cls(tuple(float(v) for v in telemetry.position), float(telemetry.yaw), camera_pitch)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class GroundTruthObject:
    object_id: str
    class_name: str
    kind: str
    is_vip: bool
    box: Box | None
    full_box: Box | None
    truncated: bool
    occluded_fraction: float
    distance: float
    range_m: float
    center_distance: float
    true_height: float
    height_now: float
    position_cam: tuple[float, float, float]
    bearing: float
    posture: str = "stand"
    hi_vis_vest: bool = False
    vest_box: Box | None = None
    vest_full_box: Box | None = None
    vest_truncated: bool = False
    vest_occluded_fraction: float = 0.0
    #: Depth pixels showing this body (after occlusion).
    visible_px: int = 0

    @property
    def visible(self) -> bool:
        return self.box is not None


@dataclass(frozen=True, eq=False)
class RenderResult:
    t: float
    objects: tuple[GroundTruthObject, ...]
    depth: np.ndarray
    ids: np.ndarray
    vest_mask: np.ndarray
    intrinsics: CameraIntrinsics
    depth_intrinsics: CameraIntrinsics
    lighting: LightingState
    drone_pose: DronePose
    image: np.ndarray | None = None

    @property
    def scene(self) -> str:
        return self.lighting.scene

    def vip(self) -> GroundTruthObject | None:
        for o in self.objects:
            if o.is_vip:
                return o
        return None

    def get(self, object_id: str) -> GroundTruthObject | None:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        return None

    def to_frame(self, index: int, **extra_meta: Any) -> Frame:
        """The camera `Frame` carrying this result in `meta["truth"]`."""
        return Frame(self.image, self.t, int(index), self.intrinsics, {"truth": self, **extra_meta})


# --------------------------------------------------------------------------- body parts

# A part: (a0, a1, b0, b1, h0, h1, ring, colour, vest_region) in the body frame: a along the body's
# heading, b to its right, h up from the ground, metres.
_Part = tuple[float, float, float, float, float, float, bool, tuple[int, int, int], bool]


def body_parts(body: Body) -> list[_Part]:
    """The boxes a body is made of (see `_Part`)."""
    L, W, H = body.length, body.width, body.height
    c = body.bgr
    dark = (40, 40, 40)
    if body.shape == "person":
        skin = (120, 150, 190)
        legs = (60, 50, 45)
        gap = 0.07 * W
        leg_w = 0.36 * W
        hip = 0.47 * H
        neck = 0.87 * H
        return [
            (-0.4 * L, 0.4 * L, -gap - leg_w, -gap, 0.0, hip, False, legs, False),
            (-0.4 * L, 0.4 * L, gap, gap + leg_w, 0.0, hip, False, legs, False),
            (-0.5 * L, 0.5 * L, -0.5 * W, 0.5 * W, hip, neck, False, c, True),
            (-0.4 * L, 0.4 * L, -0.22 * W, 0.22 * W, neck, H, False, skin, False),
        ]
    if body.shape == "car":
        wheel = 0.19 * H
        return [
            (-0.5 * L, 0.5 * L, -0.5 * W, 0.5 * W, 0.12 * H, 0.58 * H, False, c, False),
            (-0.32 * L, 0.22 * L, -0.44 * W, 0.44 * W, 0.58 * H, H, False, c, False),
            (0.22 * L, 0.40 * L, -0.48 * W, 0.48 * W, 0.0, 2 * wheel, True, dark, False),
            (-0.40 * L, -0.22 * L, -0.48 * W, 0.48 * W, 0.0, 2 * wheel, True, dark, False),
        ]
    if body.shape == "bicycle":
        r = min(0.34 * H, 0.24 * L)
        tyre = 0.05
        return [
            (0.5 * L - 2 * r, 0.5 * L, -tyre, tyre, 0.0, 2 * r, True, dark, False),
            (-0.5 * L, -0.5 * L + 2 * r, -tyre, tyre, 0.0, 2 * r, True, dark, False),
            (-0.5 * L + r, 0.5 * L - r, -0.03, 0.03, r, 0.78 * H, False, c, False),
            (0.5 * L - r - 0.08, 0.5 * L - r + 0.02, -0.5 * W, 0.5 * W, 0.9 * H, H, False, dark, False),
            (-0.5 * L + r - 0.05, -0.5 * L + r + 0.2, -0.08, 0.08, 0.82 * H, 0.9 * H, False, dark, False),
        ]
    if body.shape == "scooter":
        r = 0.2 * H
        return [
            (0.5 * L - 2 * r, 0.5 * L, -0.06, 0.06, 0.0, 2 * r, True, dark, False),
            (-0.5 * L, -0.5 * L + 2 * r, -0.06, 0.06, 0.0, 2 * r, True, dark, False),
            (-0.35 * L, 0.3 * L, -0.35 * W, 0.35 * W, 0.25 * H, 0.62 * H, False, c, False),
            (0.28 * L, 0.4 * L, -0.5 * W, 0.5 * W, 0.4 * H, H, False, c, False),
        ]
    return [(-0.5 * L, 0.5 * L, -0.5 * W, 0.5 * W, 0.0, H, False, c, False)]


def _rotation(pose: DronePose) -> np.ndarray:
    """World NED -> camera (x right, y down, z forward): rows are the camera axes in world NED."""
    cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
    cb, sb = math.cos(pose.camera_pitch), math.sin(pose.camera_pitch)
    return np.array(
        [
            [-sy, cy, 0.0],
            [-sb * cy, -sb * sy, cb],
            [cb * cy, cb * sy, sb],
        ]
    )


class Renderer:
    """Renders a `WorldState` through a camera: ground truth always, the BGR frame on demand."""

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        depth_size: tuple[int, int] = (1024, 320),
        max_depth_m: float = 100.0,
    ) -> None:
        if len(depth_size) != 2 or min(depth_size) <= 0:
            raise InvalidInputError(f"depth_size must be (width, height) > 0, got {depth_size!r}")
        self.intrinsics = intrinsics
        self.depth_size = (int(depth_size[0]), int(depth_size[1]))
        self.depth_intrinsics = intrinsics.scaled_to(*self.depth_size)
        self.max_depth_m = float(max_depth_m)
        # ground and backdrop are shaded at a quarter of the frame size, then upscaled: they are
        # smooth textures, and this is the RGB frame's cost (bodies and the vest are drawn at full size)
        self._half = intrinsics.scaled_to(max(1, intrinsics.width // 4), max(1, intrinsics.height // 4))
        rng = np.random.default_rng(12345)
        # A fixed foliage/wall texture for the background (camera-fixed: it is far away).
        tex = rng.random((self._half.height // 8 + 1, self._half.width // 8 + 1)).astype(np.float32)
        self._backdrop_tex = cv2.resize(tex, (self._half.width, self._half.height), interpolation=cv2.INTER_LINEAR)
        self._geometry = BodyGeometry()
        # normalised x of each depth column and y of each depth row (read-only; the same every frame)
        Kd = self.depth_intrinsics
        self._pixel_rays = ((np.arange(self.depth_size[0], dtype=np.float64) + 0.5 - Kd.cx) / Kd.fx,
                            (np.arange(self.depth_size[1], dtype=np.float64) + 0.5 - Kd.cy) / Kd.fy)
        for a in self._pixel_rays:
            a.flags.writeable = False

    # ---- rows of the ground / background (depend on the image row only when roll is zero)
    @staticmethod
    def _rows(K: CameraIntrinsics, pose: DronePose, backdrop_m: float, max_depth: float):
        y = (np.arange(K.height, dtype=np.float64) + 0.5 - K.cy) / K.fy
        cb, sb = math.cos(pose.camera_pitch), math.sin(pose.camera_pitch)
        comp_down = sb + cb * y
        comp_fwd = cb - sb * y
        alt = max(0.01, -float(pose.position[2]))
        with np.errstate(divide="ignore", invalid="ignore"):
            ground = np.where(comp_down > 1e-9, alt / comp_down, np.inf)
            back = np.where(comp_fwd > 1e-9, backdrop_m / comp_fwd, np.inf)
        is_ground = ground <= back
        depth = np.minimum(np.minimum(ground, back), max_depth)
        return depth, is_ground, ground

    def render(self, t: float, drone_pose: DronePose, world_state: WorldState, rgb: bool = False) -> RenderResult:
        """Ground truth for the camera at `drone_pose` looking at `world_state`; the BGR frame when rgb."""
        K, Kd = self.intrinsics, self.depth_intrinsics
        Wd, Hd = self.depth_size
        R = _rotation(drone_pose)
        P = np.asarray(drone_pose.position, dtype=float)
        light = world_state.lighting
        row_depth, row_ground, _ = self._rows(Kd, drone_pose, light.backdrop_m, self.max_depth_m)
        depth = np.broadcast_to(row_depth.astype(np.float32)[:, None], (Hd, Wd)).copy()
        ids = np.broadcast_to(np.where(row_ground, -1, -2).astype(np.int16)[:, None], (Hd, Wd)).copy()
        vest = np.zeros((Hd, Wd), dtype=bool)
        xs_all, ys_all = self._pixel_rays
        sx, sy = Kd.width / K.width, Kd.height / K.height
        fwd_h = np.array([math.cos(drone_pose.yaw), math.sin(drone_pose.yaw)])

        bodies = world_state.bodies()
        info = []
        vest_rect: tuple[int, int, int, int] | None = None  # (r0, r1, c0, c1) covering every vest pixel drawn
        for idx, body in enumerate(bodies):
            parts = body_parts(body)
            # Corners of every part, world -> camera.
            axes, C, world_c = self._geometry.world_corners(body, parts)
            cam_c = (world_c - P) @ R.T
            full_box, rect = None, None
            if np.any(cam_c[:, 2] > _NEAR):
                uv = project(cam_c, K)
                (x1, y1), (x2, y2) = uv.min(axis=0).tolist(), uv.max(axis=0).tolist()
                if x2 > x1 and y2 > y1:
                    full_box = Box(x1, y1, x2, y2)
            own_px, own_vest_px = 0, 0
            if full_box is not None and full_box.clipped(K.width, K.height) is not None:
                o_local = axes @ (P - C)  # camera centre in the body frame
                M = axes @ R.T  # camera ray (x, y, 1) -> body-frame direction
                prs = [(part, pr) for part, pr in zip(parts, part_rects(cam_c, len(parts), Kd)) if pr is not None]
                casts: list = []
                if prs:
                    # (r0, r1, c0, c1) covering every part's (c0, c1, r0, r1).
                    rect = (min(pr[2] for _, pr in prs), max(pr[3] for _, pr in prs),
                            min(pr[0] for _, pr in prs), max(pr[1] for _, pr in prs))
                    own = np.zeros((rect[1] - rect[0], rect[3] - rect[2]), dtype=bool)
                    own_vest = np.zeros_like(own) if body.vest is not None else None
                    rays = BodyRays(M, xs_all, ys_all, rect)
                    casts = cast_body([part for part, _ in prs], body, o_local, rays,
                                      [rays.window(*pr) for _, pr in prs])
                for (part, (c0, c1, r0, r1)), (hit, dz, vest_hit) in zip(prs, casts):
                    # (a part that hits nothing changes nothing below: its dz is inf everywhere)
                    # Coverage is a union: parts of one body overlap in the image.
                    own[r0 - rect[0]:r1 - rect[0], c0 - rect[2]:c1 - rect[2]] |= hit
                    if vest_hit is not None and own_vest is not None:
                        own_vest[r0 - rect[0]:r1 - rect[0], c0 - rect[2]:c1 - rect[2]] |= vest_hit
                    sub = depth[r0:r1, c0:c1]
                    closer = dz < sub
                    # masked copies into the z-buffer (what `a[closer] = b[closer]` does, without the gathers)
                    np.copyto(sub, dz, where=closer)
                    np.copyto(ids[r0:r1, c0:c1], np.int16(idx), where=closer)
                    if vest_hit is not None:
                        np.copyto(vest[r0:r1, c0:c1], vest_hit, where=closer)
                        vest_rect = union_rect(vest_rect, (r0, r1, c0, c1))
                    elif rects_overlap(vest_rect, r0, r1, c0, c1):  # elsewhere the vest map is all False already
                        np.copyto(vest[r0:r1, c0:c1], False, where=closer)
                if prs:
                    own_px = int(own.sum())
                    own_vest_px = int(own_vest.sum()) if own_vest is not None else 0
                    if own_px == 0:
                        rect = None
            info.append((body, axes, C, full_box, rect, own_px, own_vest_px))

        objects = []
        for idx, (body, axes, C, full_box, rect, own_px, own_vest_px) in enumerate(info):
            objects.append(self._truth(idx, body, axes, C, full_box, rect, own_px, own_vest_px,
                                       ids, vest, P, R, fwd_h, sx, sy))
        image = self._rgb(drone_pose, world_state, R, P, objects, bodies) if rgb else None
        return RenderResult(float(t), tuple(objects), depth, ids, vest, K, Kd, light, drone_pose, image)

    def frame(self, t: float, index: int, drone_pose: DronePose, world_state: WorldState, rgb: bool = False) -> Frame:
        """`render` wrapped in the camera `Frame` of the meta contract."""
        return self.render(t, drone_pose, world_state, rgb).to_frame(index)

    def _visible_box(self, full: Box | None, mask: np.ndarray | None, rect, sx: float, sy: float) -> Box | None:
        """The full box clipped to the frame, each side moved in to the z-buffer's visible edge
        where occlusion moved it by more than `_SHRINK_TOL_PX`."""
        K = self.intrinsics
        if full is None or mask is None or rect is None:
            return None
        clipped = full.clipped(K.width, K.height)
        if clipped is None:
            return None
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        if rows.size == 0:
            return None
        r0, _, c0, _ = rect[0], rect[1], rect[2], rect[3]
        vis = (c0 + cols[0], r0 + rows[0], c0 + cols[-1] + 1, r0 + rows[-1] + 1)  # depth px
        ref = (clipped.x1 * sx, clipped.y1 * sy, clipped.x2 * sx, clipped.y2 * sy)
        x1 = vis[0] / sx if vis[0] - ref[0] > _SHRINK_TOL_PX else clipped.x1
        y1 = vis[1] / sy if vis[1] - ref[1] > _SHRINK_TOL_PX else clipped.y1
        x2 = vis[2] / sx if ref[2] - vis[2] > _SHRINK_TOL_PX else clipped.x2
        y2 = vis[3] / sy if ref[3] - vis[3] > _SHRINK_TOL_PX else clipped.y2
        if x2 <= x1 or y2 <= y1:
            return None
        return Box(x1, y1, x2, y2)

    def _truth(self, idx, body: Body, axes, C, full_box, rect, own_px, own_vest_px, ids, vest, P, R, fwd_h, sx, sy):
        K = self.intrinsics
        # Distances on the ground plane (horizontal), camera forward direction.
        L, W = body.length, body.width
        foot_w, vest_w = self._geometry.footprint_and_vest(body, axes, C)
        rel = foot_w - P[:2]
        distance = float(np.min(rel @ fwd_h))
        pl = axes[:2, :2] @ (P[:2] - C[:2])  # camera in the body's (a, b)
        dx = max(abs(pl[0]) - L / 2, 0.0)
        dy = max(abs(pl[1]) - W / 2, 0.0)
        range_m = math.hypot(dx, dy)
        center_distance = float((C[:2] - P[:2]) @ fwd_h)
        pc = R @ (C + np.array([0.0, 0.0, -0.5 * body.height]) - P)
        bearing = math.atan2(pc[0], pc[2]) if pc[2] > 0 else math.copysign(math.pi / 2, pc[0])

        box, occluded, visible_px, truncated = None, 0.0, 0, False
        vest_box, vest_full, vest_trunc, vest_occ = None, None, False, 0.0
        if full_box is not None:
            truncated = (full_box.x1 < -0.5 or full_box.y1 < -0.5 or full_box.x2 > K.width + 0.5
                         or full_box.y2 > K.height + 0.5)
        mask = None
        if rect is not None:
            r0, r1, c0, c1 = rect
            mask = ids[r0:r1, c0:c1] == idx
            visible_px = int(mask.sum())
            box = self._visible_box(full_box, mask, (r0, r1, c0, c1), sx, sy)
            occluded = 1.0 - visible_px / own_px if own_px > 0 else 1.0
        elif full_box is not None and full_box.clipped(K.width, K.height) is not None:
            occluded = 1.0
        if vest_w is not None:
            cam = (vest_w - P) @ R.T
            if np.any(cam[:, 2] > _NEAR):
                z = np.maximum(cam[:, 2], _NEAR)
                u = K.fx * cam[:, 0] / z + K.cx
                v = K.fy * cam[:, 1] / z + K.cy
                vest_full = Box(float(u.min()), float(v.min()), float(u.max()), float(v.max()))
                vest_trunc = (vest_full.x1 < -0.5 or vest_full.y1 < -0.5 or vest_full.x2 > K.width + 0.5
                              or vest_full.y2 > K.height + 0.5)
                if mask is not None:
                    r0, r1, c0, c1 = rect
                    vmask = mask & vest[r0:r1, c0:c1]
                    vis_v = int(vmask.sum())
                    vest_box = self._visible_box(vest_full, vmask, (r0, r1, c0, c1), sx, sy)
                    vest_occ = 1.0 - vis_v / own_vest_px if own_vest_px > 0 else 1.0
        return GroundTruthObject(
            object_id=body.object_id, class_name=body.class_name, kind=body.kind, is_vip=body.is_vip,
            box=box, full_box=full_box, truncated=bool(truncated), occluded_fraction=float(min(1.0, max(0.0, occluded))),
            distance=distance, range_m=range_m, center_distance=center_distance,
            true_height=body.true_height, height_now=body.height,
            position_cam=(float(pc[0]), float(pc[1]), float(pc[2])), bearing=float(bearing),
            posture=body.posture, hi_vis_vest=body.vest is not None,
            vest_box=vest_box, vest_full_box=vest_full, vest_truncated=bool(vest_trunc),
            vest_occluded_fraction=float(min(1.0, max(0.0, vest_occ))), visible_px=visible_px,
        )

    # ---- RGB
    def _rgb(self, pose: DronePose, ws: WorldState, R, P, objects, bodies) -> np.ndarray:
        from sim_sitl.render_rgb import paint_rgb  # here: it imports this module's body parts

        return paint_rgb(self, pose, ws, R, P, objects, bodies)
