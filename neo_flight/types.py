"""The shared vocabulary: the only types the top-level packages pass to each other.

Units are SI (metres, seconds, radians) unless a name says otherwise. Frames:
camera x right, y down, z forward (OpenCV); vehicle body FRD; world NED.
Pixel types live in `image_types`, clocks in `clock`, `finite_number` in `finite` (leaf modules);
this module re-exports them, so `from neo_flight.types import Box, Clock` keeps working.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from neo_flight.clock import Clock, MonotonicClock, SimClock
from neo_flight.errors import InvalidInputError
from neo_flight.finite import finite_number
from neo_flight.image_types import Box, CameraIntrinsics, DepthMap, Detection, Frame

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
    #: `span_x` holds the object's own lateral extent, each edge from the depth of the pixels there, not
    #: both box edges at the near depth.
    span_at_edge_depth: bool = False
    #: The box reaches the frame's left or right side (`Box.reaches_side`): the object goes on beyond the frame,
    #: so the box's centre is not the object's, and its near depth belongs to the cut side.
    side_cut: bool = False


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
    #: True when this frame's vest box may make the height sources read *farther* than the VIP is (a
    #: foreshortened or cut box, a blurred crop): the filter's `nearest` then has them in doubt. None: `not reliable`.
    may_read_far: bool | None = None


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
    #: Whether this frame's vest box may make the height sources read far (its measurements' `may_read_far`):
    #: what the hazard zones' VIP reference asks (safety.zone_reference). None: `not reference_reliable`.
    heights_may_read_far: bool | None = None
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
    #: The VIP's own ground speed along the line of sight, m/s (forward positive; NaN when unknown): the
    #: filter's second state (controllers/kalman.py), `rate` plus the drone's own forward speed.
    ground_speed: float = math.nan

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
    #: Pack voltage, V (the whole pack, not a cell); NaN when unknown (Tello; an autopilot without a monitor).
    battery_voltage: float = math.nan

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
