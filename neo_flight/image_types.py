"""What a camera and the networks produce: pixel boxes, intrinsics, frames, detections, depth maps.

Part of the shared vocabulary (`neo_flight.types` re-exports every name; leaf module). Units are pixels
unless a name says otherwise; camera frame x right, y down, z forward (OpenCV).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from neo_flight.errors import InvalidInputError
from neo_flight.finite import finite_number

__all__ = ["Box", "CameraIntrinsics", "Frame", "Detection", "DepthMap", "SIDE_CUT_FRAC"]


#: A detector's box edges move by about this share of the object's width from frame to frame: YOLOX-nano's
#: edge error on the shared KITTI frames has a sigma of 8.4 % of the width (23 objects matched at IoU >= 0.5,
#: `python -m sim_sitl.realistic.fit_yolox`). A box cut by the frame's side keeps an edge within it of the side.
SIDE_CUT_FRAC = 0.08


@dataclass(frozen=True)
class Box:
    """Axis-aligned pixel box (x1, y1, x2, y2), top-left origin, x2 > x1 and y2 > y1."""

    x1: float
    y1: float
    x2: float
    y2: float

    def __post_init__(self) -> None:
        x1, y1, x2, y2 = self.x1, self.y1, self.x2, self.y2  # plain finite floats (fast path) stay as they are
        if not (type(x1) is type(y1) is type(x2) is type(y2) is float and math.isfinite(x1 + y1 + x2 + y2)):
            for name in ("x1", "y1", "x2", "y2"):
                object.__setattr__(self, name, finite_number(f"Box.{name}", getattr(self, name)))
        if not (self.x2 > self.x1 and self.y2 > self.y1):
            raise InvalidInputError(
                f"Box needs x2 > x1 and y2 > y1, got ({self.x1}, {self.y1}, {self.x2}, {self.y2})"
            )

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1

    @property
    def area(self) -> float:
        return self.width * self.height

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x1 + self.x2), 0.5 * (self.y1 + self.y2))

    @property
    def aspect(self) -> float:
        """Height over width."""
        return self.height / self.width

    def scaled(self, sx: float, sy: float) -> "Box":
        """This box with x scaled by sx and y by sy (frame <-> map coordinates)."""
        return Box(self.x1 * sx, self.y1 * sy, self.x2 * sx, self.y2 * sy)

    def clipped(self, width: float, height: float) -> "Box | None":
        """This box clipped to [0, width] x [0, height]; None when nothing is left."""
        x1, y1 = max(0.0, self.x1), max(0.0, self.y1)
        x2, y2 = min(float(width), self.x2), min(float(height), self.y2)
        if x2 <= x1 or y2 <= y1:
            return None
        return Box(x1, y1, x2, y2)

    def iou(self, other: "Box") -> float:
        """Intersection over union with another box."""
        ix = max(0.0, min(self.x2, other.x2) - max(self.x1, other.x1))
        iy = max(0.0, min(self.y2, other.y2) - max(self.y1, other.y1))
        inter = ix * iy
        union = self.area + other.area - inter
        return inter / union if union > 0 else 0.0

    def contains_point(self, x: float, y: float) -> bool:
        return self.x1 <= x <= self.x2 and self.y1 <= y <= self.y2

    def touches_edge(self, width: float, height: float, margin: float = 1.0) -> bool:
        """True when the box reaches within `margin` px of a frame edge (a truncated object)."""
        return (
            self.x1 <= margin
            or self.y1 <= margin
            or self.x2 >= width - margin
            or self.y2 >= height - margin
        )

    def reaches_side(self, width: float, frac: float = SIDE_CUT_FRAC) -> bool:
        """True when the box reaches the frame's left or right side within its edge noise (`frac` of its width,
        plus 2 px): the object goes on beyond the frame there."""
        margin = 2.0 + frac * max(0.0, self.x2 - self.x1)
        return self.x1 <= margin or self.x2 >= width - margin

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x1, self.y1, self.x2, self.y2)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for a `width` x `height` image."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InvalidInputError(f"camera size must be positive, got {self.width}x{self.height}")
        for name in ("fx", "fy", "cx", "cy"):
            finite_number(f"CameraIntrinsics.{name}", getattr(self, name))
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(
        cls, width: int, height: int, fov_deg: float, axis: str = "diagonal"
    ) -> "CameraIntrinsics":
        """Square-pixel intrinsics from a field of view along `axis` (diagonal, horizontal, vertical)."""
        fov = math.radians(finite_number("fov_deg", fov_deg))
        if not 0.0 < fov < math.pi:
            raise InvalidInputError(f"fov_deg must be in (0, 180), got {fov_deg}")
        size = {
            "diagonal": math.hypot(width, height),
            "horizontal": float(width),
            "vertical": float(height),
        }.get(axis)
        if size is None:
            raise InvalidInputError(f"fov axis must be diagonal, horizontal or vertical, got {axis!r}")
        f = 0.5 * size / math.tan(0.5 * fov)
        return cls(int(width), int(height), f, f, 0.5 * width, 0.5 * height)

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan(0.5 * self.width / self.fx)

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    def bearing(self, u: float) -> float:
        """Horizontal bearing (rad, positive right) of pixel column u."""
        return math.atan2(u - self.cx, self.fx)

    def elevation(self, v: float) -> float:
        """Angle (rad, positive down) of pixel row v below the optical axis."""
        return math.atan2(v - self.cy, self.fy)

    def scaled_to(self, width: int, height: int) -> "CameraIntrinsics":
        """The same camera at another image size."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)


@dataclass(frozen=True)
class Frame:
    """One camera frame: BGR image (None in pure simulated-perception runs), capture time, index."""

    image: np.ndarray | None
    t: float
    index: int
    intrinsics: CameraIntrinsics | None = None
    #: Free-form extras a producer attaches (the simulator puts ground truth here).
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def width(self) -> int:
        if self.image is not None:
            return int(self.image.shape[1])
        if self.intrinsics is not None:
            return self.intrinsics.width
        raise InvalidInputError("frame has neither an image nor intrinsics: its size is unknown")

    @property
    def height(self) -> int:
        if self.image is not None:
            return int(self.image.shape[0])
        if self.intrinsics is not None:
            return self.intrinsics.height
        raise InvalidInputError("frame has neither an image nor intrinsics: its size is unknown")


@dataclass(frozen=True)
class Detection:
    """A detected object: a box in frame pixels, its class and confidence."""

    box: Box
    class_name: str
    score: float
    is_vip: bool = False
    #: Track id given by perception's identity keeping, when known.
    track_id: int | None = None
    #: Optional re-identification embedding (unit vector).
    embedding: np.ndarray | None = field(default=None, compare=False)


@dataclass(frozen=True)
class DepthMap:
    """A depth network's output at its own resolution, with the frame size it maps to.

    `scores` is the depth-like score the paper calibrates (larger = farther);
    `raw` is the network's own output (e.g. Monodepth2 disparity).
    """

    scores: np.ndarray
    raw: np.ndarray
    frame_width: int
    frame_height: int

    def __post_init__(self) -> None:
        if self.scores.ndim != 2:
            raise InvalidInputError(f"depth scores must be a 2-D array, got shape {self.scores.shape}")
        if self.frame_width <= 0 or self.frame_height <= 0:
            raise InvalidInputError(
                f"depth map frame size must be positive, got {self.frame_width}x{self.frame_height}"
            )

    @property
    def width(self) -> int:
        return int(self.scores.shape[1])

    @property
    def height(self) -> int:
        return int(self.scores.shape[0])

    def to_map(self, box: Box) -> Box:
        """A frame-pixel box in this map's pixel coordinates."""
        return box.scaled(self.width / self.frame_width, self.height / self.frame_height)

    def to_frame(self, box: Box) -> Box:
        """A map-pixel box in frame pixel coordinates."""
        return box.scaled(self.frame_width / self.width, self.frame_height / self.height)
