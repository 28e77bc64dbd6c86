"""The world at one instant: renderable bodies, the VIP, obstacles and the lighting (frozen dataclasses).

Frame: world NED, metres. `World.at(t)` (sim_sitl.world) builds these; `sim_sitl.world` re-exports them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

__all__ = ["Body", "VipState", "ObstacleState", "LightingState", "WorldState"]


@dataclass(frozen=True)
class Body:
    """A renderable upright box on the ground (world NED): what the renderer draws and z-buffers."""

    object_id: str
    kind: str
    class_name: str
    is_vip: bool
    #: Footprint centre [north, east], m.
    center: tuple[float, float]
    yaw: float
    length: float
    width: float
    height: float
    shape: str
    bgr: tuple[int, int, int]
    reflective: bool = False
    #: (bottom, top) height above ground of the hi-vis vest band, m; None = no vest.
    vest: tuple[float, float] | None = None
    vest_width: float = 0.0
    posture: str = "stand"
    #: The instance's true standing height (Geometric*), m.
    true_height: float = 0.0


@dataclass(frozen=True)
class VipState:
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    heading: float
    speed: float
    posture: str
    #: Current top-of-head height above ground, m (lower while bending or sitting).
    height_now: float
    vest: tuple[float, float]
    body: Body


@dataclass(frozen=True)
class ObstacleState:
    object_id: str
    kind: str
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw: float
    body: Body


@dataclass(frozen=True)
class LightingState:
    """The lighting at one time: the dominant scene and blend weights of every scene."""

    scene: str
    weights: Mapping[str, float]
    brightness: float
    tint: tuple[float, float, float]
    sky_bgr: tuple[float, float, float]
    backdrop_bgr: tuple[float, float, float]
    ground_bgr: tuple[float, float, float]
    backdrop_m: float
    texture_contrast: float


@dataclass(frozen=True)
class WorldState:
    t: float
    vip: VipState
    obstacles: tuple[ObstacleState, ...]
    lighting: LightingState

    def bodies(self) -> list[Body]:
        """Every renderable body: the VIP first, then the obstacles present now."""
        return [self.vip.body] + [o.body for o in self.obstacles]
