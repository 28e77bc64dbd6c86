"""The shared vocabulary: the only types the top-level packages pass to each other.

Units are SI (metres, seconds, radians) unless a name says otherwise. Frames:
camera x right, y down, z forward (OpenCV); vehicle body FRD; world NED.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol

import numpy as np

from neo_flight.errors import InvalidInputError

__all__ = [
    "Box",
    "Frame",
    "Detection",
    "DepthMap",
    "CameraIntrinsics",
    "ObjectEstimate",
    "VipMeasurement",
    "SceneEstimate",
    "VipTrack",
    "VelocityCommand",
    "Telemetry",
    "Hazard",
    "Cue",
    "Clock",
    "MonotonicClock",
    "SimClock",
    "TRACK_STATUSES",
    "finite_number",
    "VIP_SOURCES",
    "HAZARD_LEVELS",
]

#: Status values a `VipTrack` can carry.
TRACK_STATUSES = ("tracking", "coasting", "lost")
#: Estimator names that produce VIP distance measurements.
VIP_SOURCES = ("regression", "neo", "geometric")
#: Hazard levels, most severe first.
HAZARD_LEVELS = ("imminent", "caution")


def finite_number(name: str, value: float) -> float:
    """`value` as a finite float, or `InvalidInputError` naming `name`."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {value!r}")
    return v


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


@dataclass(frozen=True)
class ObjectEstimate:
    """One estimator's distance to one detected object."""

    detection: Detection
    method: str
    distance: float
    #: Horizontal bearing of the box centre, rad, positive right.
    bearing: float
    #: Position in the camera frame (x right, y down, z forward), metres.
    position: tuple[float, float, float]
    extrapolated: bool = False
    #: The representative depth score (Neo) when the method used one.
    score: float | None = None
    #: Age (s) of the depth map the estimate used: frame time minus the map's frame time (Neo).
    depth_age_s: float | None = None
    #: Lateral x (m) of the box's left and right edges at this depth: the object's ground extent.
    span_x: tuple[float, float] | None = None
    #: The box touches the frame edge (cut off: its height under-states the object's).
    truncated: bool = False
    #: Fused estimates: whether Neo and Geometric agreed within their error models (None: one method).
    consistent: bool | None = None


@dataclass(frozen=True)
class VipMeasurement:
    """One VIP distance measurement for the filter."""

    t: float
    distance: float
    source: str
    bearing: float
    variance: float | None = None
    #: False when the box looks bent, seated, truncated or blurred (paper §5.6).
    reliable: bool = True
    #: Age (s) of the depth map behind a Neo reading (0 = computed on this frame).
    depth_age_s: float = 0.0


@dataclass(frozen=True)
class SceneEstimate:
    """Everything perception and estimation concluded about one frame."""

    t: float
    frame_index: int
    vip: Detection | None = None
    vip_measurements: tuple[VipMeasurement, ...] = ()
    vip_estimates: tuple[ObjectEstimate, ...] = ()
    obstacles: tuple[ObjectEstimate, ...] = ()
    #: True when several candidates could be the VIP: hold, do not follow a stranger.
    identity_ambiguous: bool = False
    identity_reason: str = ""
    #: Capture-to-result latency, s.
    latency: float = 0.0
    #: Stage timings, s, e.g. {"detector": .., "depth": .., "estimation": ..}.
    timings: Mapping[str, float] = field(default_factory=dict)
    blurred: bool = False
    reference_reliable: bool = True
    recalibrated: bool = False
    #: Current Neo coefficients (m, s), when Neo runs.
    neo_coefficients: tuple[float, float] | None = None
    dropped_frames: int = 0
    #: Bad inputs dropped while producing this estimate (reason -> count).
    rejected: Mapping[str, int] = field(default_factory=dict)
    #: Age (s) of the depth map used for this frame; None when no depth map was used.
    depth_age_s: float | None = None

    def vip_distance(self, source: str) -> float | None:
        for m in self.vip_measurements:
            if m.source == source:
                return m.distance
        return None


@dataclass(frozen=True)
class VipTrack:
    """The filtered VIP distance: state, uncertainty and status."""

    t: float
    distance: float
    rate: float
    variance: float
    status: str
    #: Seconds since the last accepted measurement.
    age: float
    #: Smallest credible recent distance among the sources: governs every d_min rule.
    nearest: float | None = None
    bearing: float = 0.0
    rejected: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in TRACK_STATUSES:
            raise InvalidInputError(f"track status must be one of {TRACK_STATUSES}, got {self.status!r}")

    @property
    def governing_distance(self) -> float:
        """The distance every d_min rule uses: `nearest` when known, else the fused one."""
        if self.nearest is None:
            return self.distance
        return min(self.nearest, self.distance)


@dataclass(frozen=True)
class VelocityCommand:
    """Velocity setpoint in body FRD (m/s) and yaw rate (rad/s, positive clockwise seen from above)."""

    vx: float
    vy: float
    vz: float
    yaw_rate: float
    #: Time the command was made (Clock time), for expiry; None = unstamped.
    t: float | None = None
    reason: str = ""

    def __post_init__(self) -> None:
        for name in ("vx", "vy", "vz", "yaw_rate"):
            object.__setattr__(self, name, finite_number(f"VelocityCommand.{name}", getattr(self, name)))

    @classmethod
    def zero(cls, t: float | None = None, reason: str = "hold") -> "VelocityCommand":
        return cls(0.0, 0.0, 0.0, 0.0, t=t, reason=reason)

    @property
    def horizontal_speed(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True)
class Telemetry:
    """The vehicle's latest state as the link knows it."""

    t: float
    armed: bool
    mode: str
    #: NED position relative to home, m.
    position: tuple[float, float, float]
    #: Altitude above home, m (positive up).
    altitude: float
    #: NED velocity, m/s.
    velocity: tuple[float, float, float]
    #: (roll, pitch, yaw), rad.
    attitude: tuple[float, float, float]
    #: Battery remaining, percent (0-100); NaN when unknown.
    battery: float
    heartbeat_age: float
    link_ok: bool
    #: True once a mode change we did not ask for has been seen.
    pilot_override: bool = False
    last_status_text: str = ""
    landed: bool = False

    @property
    def yaw(self) -> float:
        return self.attitude[2]


@dataclass(frozen=True)
class Hazard:
    """An obstacle near the VIP's path."""

    id: int
    class_name: str
    level: str
    distance_to_vip: float
    side: str
    first_seen: float
    last_seen: float
    #: Lateral offset from the VIP's path, m (positive right).
    lateral: float = 0.0
    #: Ahead of the VIP along their heading, m (negative = behind).
    ahead: float = 0.0
    in_corridor: bool = True
    #: The zone track this hazard is (the same number as `id`; logged so a scorer can follow it).
    track_id: int | None = None
    #: The detection box (frame pixels x1, y1, x2, y2) that last updated the track; None if unknown.
    box: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class Cue:
    """Something to tell the VIP: a hazard or a change of system state."""

    t: float
    text: str
    kind: str  # "hazard" | "state"
    level: str = "info"  # "imminent" | "caution" | "info" | "warning"
    hazard_id: int | None = None


class Clock(Protocol):
    """Source of time: real or simulated."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    """Real time from `time.monotonic`."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Simulated time: advances only when told to (lockstep)."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._t += seconds

    def advance(self, seconds: float) -> float:
        if seconds < 0:
            raise InvalidInputError(f"cannot move simulated time backwards by {seconds} s")
        self._t += seconds
        return self._t

    def set(self, t: float) -> None:
        if t < self._t:
            raise InvalidInputError(f"cannot move simulated time back from {self._t} to {t}")
        self._t = float(t)
