"""What a scenario's world is made of: obstacle kinds, lighting scenes, the VIP, their script, obstacles.

Typed specs (`F` fields: defaults and ranges checked when a scenario loads) and their cross-field
check `world_spec_problems`. Frame: world NED, metres; yaw/heading 0 = north, positive clockwise.
`sim_sitl.world` re-exports every name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from neo_flight.config import F

__all__ = ["POSTURES", "LEG_KINDS", "OBSTACLE_KINDS", "SCENES", "SceneLook", "ObstacleKind", "VipSpec", "PathLeg",
           "ObstacleSpec", "LightingKey", "WorldSpec", "world_spec_problems"]

POSTURES = ("stand", "bend", "sit")
LEG_KINDS = ("walk", "turn", "stop", "bend", "sit")


@dataclass(frozen=True)
class ObstacleKind:
    """A class of obstacle: the detector's (COCO) class name, default size, look."""

    class_name: str
    #: length (along its heading), width, height, m.
    size: tuple[float, float, float]
    shape: str  # "car" | "bicycle" | "scooter" | "person": the silhouette pattern
    bgr: tuple[int, int, int]
    reflective: bool = False


#: Default sizes: the paper's instances (§5.4: bystanders 1.75/1.76 m, scooters 1.14/1.25 m,
#: bicycles 0.95/1.18 m, cars 1.56/1.38 m); a scenario sets each instance's own height.
OBSTACLE_KINDS: Mapping[str, ObstacleKind] = {
    "car": ObstacleKind("car", (4.2, 1.8, 1.45), "car", (150, 60, 40), reflective=True),
    "bicycle": ObstacleKind("bicycle", (1.75, 0.55, 1.05), "bicycle", (40, 40, 170)),
    "scooter": ObstacleKind("motorcycle", (1.8, 0.7, 1.2), "scooter", (60, 60, 60)),
    "bystander": ObstacleKind("person", (0.28, 0.45, 1.75), "person", (90, 70, 60)),
}


@dataclass(frozen=True)
class SceneLook:
    """How a lighting scene looks (renderer) and how far its background is (depth)."""

    sky_bgr: tuple[int, int, int]
    backdrop_bgr: tuple[int, int, int]
    ground_bgr: tuple[int, int, int]
    brightness: float
    #: Colour gain per BGR channel (evening light is warmer).
    tint: tuple[float, float, float]
    #: Horizontal distance of the background (wall / foliage) in front of the camera, m.
    backdrop_m: float
    texture_contrast: float


#: The paper's three scene settings (§5.2.1, Fig. scenes-description): a plain light background in
#: the morning, green foliage in the morning (bright sun), green foliage in the evening.
SCENES: Mapping[str, SceneLook] = {
    "AM_Simple": SceneLook((235, 225, 215), (205, 205, 200), (135, 140, 145), 1.0, (1.0, 1.0, 1.0), 25.0, 0.10),
    "AM_Complex": SceneLook((240, 215, 170), (50, 120, 45), (110, 125, 130), 1.12, (1.0, 1.0, 1.0), 9.0, 0.25),
    "PM_Complex": SceneLook((170, 150, 140), (40, 90, 40), (95, 100, 110), 0.72, (0.85, 0.95, 1.1), 9.0, 0.20),
}


@dataclass(frozen=True)
class VipSpec:
    """The visually impaired person: body size, vest, start pose, posture geometry."""

    height_m: float = F(1.70, lo=0.5, hi=2.5)
    width_m: float = F(0.45, lo=0.1, hi=1.5, doc="shoulder width")
    depth_m: float = F(0.28, lo=0.1, hi=1.0, doc="front-to-back thickness")
    #: The paper's hazard vest is 0.63 m tall (§3.2).
    vest_height_m: float = F(0.63, lo=0.05, hi=1.5)
    vest_width_m: float = F(0.42, lo=0.05, hi=1.5)
    #: Vest top (shoulder line) below the head top, m.
    vest_top_below_head_m: float = F(0.25, lo=0.0, hi=1.0)
    #: [north, east] of the start, m.
    start: list[float] = F(factory=lambda: [0.0, 0.0])
    heading_deg: float = 0.0
    #: Gait speed fluctuation (fraction of the leg's speed, seeded, smooth).
    speed_jitter_frac: float = F(0.05, lo=0.0, hi=0.5)
    max_accel: float = F(1.0, lo=0.0, lo_open=True, doc="walking acceleration limit, m/s^2")
    #: Posture geometry (Fig. adversarial): a bent VIP stands 0.72 of their height, a seated one
    #: 0.62; seen from behind the bent torso foreshortens the vest to 0.85, sitting bunches it to 0.9.
    bend_height_frac: float = F(0.72, lo=0.2, hi=1.0)
    sit_height_frac: float = F(0.62, lo=0.2, hi=1.0)
    bend_vest_frac: float = F(0.85, lo=0.2, hi=1.0)
    sit_vest_frac: float = F(0.90, lo=0.2, hi=1.0)
    posture_transition_s: float = F(0.8, lo=0.0)


@dataclass(frozen=True)
class PathLeg:
    """One piece of the VIP's script.

    walk: straight at `speed_mps` for `duration_s` or `distance_m`; turn: change heading by
    `angle_deg` (positive = clockwise seen from above) over `duration_s` while walking at `speed_mps`
    (0 = on the spot); stop / bend / sit: stand still in that posture for `duration_s`.
    """

    kind: str = F("walk", choices=LEG_KINDS)
    duration_s: float | None = F(None, lo=0.0, lo_open=True)
    distance_m: float | None = F(None, lo=0.0, lo_open=True)
    speed_mps: float = F(1.0, lo=0.0, hi=3.0)
    angle_deg: float = 0.0


@dataclass(frozen=True)
class ObstacleSpec:
    """An obstacle instance: kind, placement, true size, optional motion and hi-vis vest."""

    id: str = ""
    kind: str = F("bystander", choices=tuple(OBSTACLE_KINDS))
    #: [north, east] of the footprint centre, m.
    position: list[float] = F(factory=lambda: [5.0, 0.0])
    yaw_deg: float = 0.0
    #: [length, width, height] m; None = the kind's default size.
    size: list[float] | None = None
    #: Overrides only the height (the paper's per-instance heights).
    height_m: float | None = F(None, lo=0.1, hi=5.0)
    #: A second person in a high-visibility vest (second_vest scenario).
    hi_vis_vest: bool = False
    #: Piecewise-linear motion [[t_s, north, east], ...]; clamped before the first / after the last.
    waypoints: list[list[float]] = F(factory=list)
    appear_s: float = 0.0
    vanish_s: float | None = None
    bgr: list[int] | None = None


@dataclass(frozen=True)
class LightingKey:
    """From `t_s` on the scene is `scene`, blended in from the previous one over `transition_s`."""

    t_s: float = F(0.0, lo=0.0)
    scene: str = F("AM_Simple", choices=tuple(SCENES))
    transition_s: float = F(0.0, lo=0.0)


@dataclass(frozen=True)
class WorldSpec:
    """Everything in the world: the VIP, their script, obstacles, lighting over time."""

    vip: VipSpec = F(factory=VipSpec)
    path: list[PathLeg] = F(factory=list)
    obstacles: list[ObstacleSpec] = F(factory=list)
    lighting: list[LightingKey] = F(factory=lambda: [LightingKey()])


def world_spec_problems(spec: WorldSpec, prefix: str = "world") -> list[str]:
    """Cross-field problems of a world spec (empty when valid)."""
    out = []
    for i, leg in enumerate(spec.path):
        p = f"{prefix}.path[{i}]"
        if leg.kind == "walk" and leg.duration_s is None and leg.distance_m is None:
            out.append(f"{p}: a walk needs duration_s or distance_m")
        if leg.kind == "walk" and leg.distance_m is not None and leg.speed_mps <= 0:
            out.append(f"{p}: a walk by distance needs speed_mps > 0")
        if leg.kind != "walk" and leg.duration_s is None:
            out.append(f"{p}: a {leg.kind} leg needs duration_s")
        if leg.kind != "walk" and leg.distance_m is not None:
            out.append(f"{p}: distance_m applies only to walk legs")
    if len(spec.vip.start) != 2:
        out.append(f"{prefix}.vip.start: expected [north, east], got {spec.vip.start!r}")
    if spec.vip.vest_height_m + spec.vip.vest_top_below_head_m > spec.vip.height_m:
        out.append(f"{prefix}.vip: vest ({spec.vip.vest_height_m} m below {spec.vip.vest_top_below_head_m} m) "
                   f"does not fit a {spec.vip.height_m} m person")
    ids = set()
    for i, ob in enumerate(spec.obstacles):
        p = f"{prefix}.obstacles[{i}]"
        if ob.id in ids or ob.id == "vip":
            out.append(f"{p}.id: {ob.id!r} is not unique (and 'vip' is reserved)")
        ids.add(ob.id)
        if len(ob.position) != 2:
            out.append(f"{p}.position: expected [north, east], got {ob.position!r}")
        if ob.size is not None and (len(ob.size) != 3 or min(ob.size) <= 0):
            out.append(f"{p}.size: expected [length, width, height] > 0, got {ob.size!r}")
        last = -math.inf
        for j, w in enumerate(ob.waypoints):
            if len(w) != 3:
                out.append(f"{p}.waypoints[{j}]: expected [t_s, north, east], got {w!r}")
            elif w[0] <= last:
                out.append(f"{p}.waypoints[{j}]: times must increase, got {w[0]} after {last}")
            else:
                last = w[0]
        if ob.bgr is not None and len(ob.bgr) != 3:
            out.append(f"{p}.bgr: expected [b, g, r], got {ob.bgr!r}")
        if ob.vanish_s is not None and ob.vanish_s <= ob.appear_s:
            out.append(f"{p}.vanish_s: must be after appear_s ({ob.appear_s})")
    if not spec.lighting:
        out.append(f"{prefix}.lighting: needs at least one key")
    for i in range(1, len(spec.lighting)):
        if spec.lighting[i].t_s < spec.lighting[i - 1].t_s:
            out.append(f"{prefix}.lighting[{i}].t_s: keys must be in time order")
    return out
