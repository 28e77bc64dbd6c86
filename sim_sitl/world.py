"""The simulated world: a VIP walking a scripted path, obstacles of true sizes, lighting over time.

Frame: world NED (north, east, down), metres, origin on the ground where the scenario puts it; the
ground is the plane down = 0. Yaw/heading is the NED yaw (0 = north, positive clockwise seen from
above). Everything is deterministic: `World(spec, seed)` precomputes the VIP trajectory once (the
only randomness, a small gait speed fluctuation, comes from the seed) and `at(t)` is a pure lookup.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from neo_flight.config import F
from neo_flight.errors import ScenarioError

__all__ = [
    "POSTURES",
    "LEG_KINDS",
    "OBSTACLE_KINDS",
    "SCENES",
    "SceneLook",
    "ObstacleKind",
    "VipSpec",
    "PathLeg",
    "ObstacleSpec",
    "LightingKey",
    "WorldSpec",
    "Body",
    "VipState",
    "ObstacleState",
    "LightingState",
    "WorldState",
    "World",
]

POSTURES = ("stand", "bend", "sit")
LEG_KINDS = ("walk", "turn", "stop", "bend", "sit")
#: Integration step of the precomputed VIP trajectory, s.
_DT = 0.02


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


# --------------------------------------------------------------------------- states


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


# --------------------------------------------------------------------------- the world


def _smooth_noise(rng: np.random.Generator, n: int, dt: float) -> np.ndarray:
    """Zero-mean, unit-ish smooth fluctuation: a sum of a few sines with random phases (gait rhythm)."""
    t = np.arange(n) * dt
    out = np.zeros(n)
    for period in (7.0, 3.1, 1.3):
        out += np.sin(2 * math.pi * t / period + rng.uniform(0, 2 * math.pi)) / math.sqrt(1.5)
    return out


class World:
    """The scripted world; `at(t)` gives every pose in world NED at time t (s)."""

    def __init__(self, spec: WorldSpec | None = None, seed: int = 0) -> None:
        self.spec = spec if spec is not None else WorldSpec()
        problems = world_spec_problems(self.spec)
        if problems:
            raise ScenarioError("invalid world:\n  - " + "\n  - ".join(problems))
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._build_vip_track()
        self._state: WorldState | None = None

    # ---- VIP trajectory, precomputed at _DT
    def _build_vip_track(self) -> None:
        vip = self.spec.vip
        # Targets per leg: (duration, target speed, yaw rate, posture).
        legs = []
        for leg in self.spec.path:
            if leg.kind == "walk":
                dur = leg.duration_s if leg.duration_s is not None else leg.distance_m / leg.speed_mps
                legs.append((dur, leg.speed_mps, 0.0, "stand"))
            elif leg.kind == "turn":
                legs.append((leg.duration_s, leg.speed_mps, math.radians(leg.angle_deg) / leg.duration_s, "stand"))
            else:
                legs.append((leg.duration_s, 0.0, 0.0, "stand" if leg.kind == "stop" else leg.kind))
        total = sum(l[0] for l in legs) + 1.0
        n = int(math.ceil(total / _DT)) + 2
        jitter = _smooth_noise(self._rng, n, _DT) * vip.speed_jitter_frac
        pos = np.zeros((n, 2))
        vel = np.zeros((n, 2))
        head = np.zeros(n)
        speed = np.zeros(n)
        posture_idx = np.zeros(n, dtype=np.int8)
        pos[0] = vip.start
        head[0] = math.radians(vip.heading_deg)
        bounds = np.cumsum([0.0] + [l[0] for l in legs])
        self._leg_bounds = bounds
        self._legs = legs
        v = 0.0
        for i in range(1, n):
            t = i * _DT
            k = int(np.searchsorted(bounds, t, side="right")) - 1
            if 0 <= k < len(legs):
                _, v_target, yaw_rate, posture = legs[k]
            else:
                v_target, yaw_rate, posture = 0.0, 0.0, "stand"
            v_target = v_target * (1.0 + jitter[i]) if v_target > 0 else 0.0
            dv = np.clip(v_target - v, -vip.max_accel * _DT, vip.max_accel * _DT)
            v = max(0.0, v + dv)
            head[i] = head[i - 1] + yaw_rate * _DT
            d = np.array([math.cos(head[i]), math.sin(head[i])])
            vel[i] = v * d
            pos[i] = pos[i - 1] + vel[i] * _DT
            speed[i] = v
            posture_idx[i] = POSTURES.index(posture)
        self._pos, self._vel, self._head, self._speed, self._posture = pos, vel, head, speed, posture_idx
        # Posture blend (0 = standing, 1 = fully in the posture), first-order in time.
        blend = np.zeros(n)
        tau = max(vip.posture_transition_s, 1e-6)
        for i in range(1, n):
            target = 0.0 if posture_idx[i] == 0 else 1.0
            blend[i] = blend[i - 1] + (target - blend[i - 1]) * min(1.0, _DT / tau * 3.0)
        # Which non-standing posture the blend refers to (held while blending back to standing).
        held = posture_idx.copy()
        for i in range(1, n):
            if held[i] == 0 and blend[i] > 1e-3:
                held[i] = held[i - 1]
        self._blend, self._held = blend, held

    @property
    def script_duration(self) -> float:
        """Seconds the VIP's script lasts (after it the VIP stands still)."""
        return float(self._leg_bounds[-1])

    def leg_at(self, t: float) -> int:
        """Index of the path leg active at t (-1 before / len(path) after the script)."""
        k = int(np.searchsorted(self._leg_bounds, t, side="right")) - 1
        return min(k, len(self._legs))

    def lighting_at(self, t: float) -> LightingState:
        keys = self.spec.lighting
        weights: dict[str, float] = {name: 0.0 for name in SCENES}
        prev = keys[0].scene
        current = keys[0].scene
        frac = 1.0
        for i, key in enumerate(keys):
            if t < key.t_s:
                break
            prev = current if i > 0 else key.scene
            current = key.scene
            frac = 1.0 if key.transition_s <= 0 else min(1.0, (t - key.t_s) / key.transition_s)
        weights[prev] += 1.0 - frac
        weights[current] += frac

        def mix(attr: str) -> tuple[float, ...] | float:
            vals = [(w, getattr(SCENES[s], attr)) for s, w in weights.items() if w > 0]
            if isinstance(vals[0][1], tuple):
                return tuple(sum(w * v[j] for w, v in vals) for j in range(len(vals[0][1])))
            return float(sum(w * v for w, v in vals))

        dominant = max(weights, key=lambda s: weights[s])
        return LightingState(
            scene=dominant,
            weights=weights,
            brightness=mix("brightness"),  # type: ignore[arg-type]
            tint=mix("tint"),  # type: ignore[arg-type]
            sky_bgr=mix("sky_bgr"),  # type: ignore[arg-type]
            backdrop_bgr=mix("backdrop_bgr"),  # type: ignore[arg-type]
            ground_bgr=mix("ground_bgr"),  # type: ignore[arg-type]
            backdrop_m=mix("backdrop_m"),  # type: ignore[arg-type]
            texture_contrast=mix("texture_contrast"),  # type: ignore[arg-type]
        )

    def _vip_state(self, t: float) -> VipState:
        vip = self.spec.vip
        x = max(0.0, t) / _DT
        i = min(int(x), len(self._pos) - 2)
        a = min(1.0, x - i)
        pos = self._pos[i] * (1 - a) + self._pos[i + 1] * a
        vel = self._vel[i + 1] if x < len(self._pos) - 1 else np.zeros(2)
        heading = float(self._head[i] * (1 - a) + self._head[i + 1] * a)
        blend = float(self._blend[i] * (1 - a) + self._blend[i + 1] * a)
        held = POSTURES[int(self._held[i + 1])]
        h_frac, v_frac = 1.0, 1.0
        if held == "bend":
            h_frac, v_frac = vip.bend_height_frac, vip.bend_vest_frac
        elif held == "sit":
            h_frac, v_frac = vip.sit_height_frac, vip.sit_vest_frac
        h_frac = 1.0 + (h_frac - 1.0) * blend
        v_frac = 1.0 + (v_frac - 1.0) * blend
        height_now = vip.height_m * h_frac
        vest_top = height_now - vip.vest_top_below_head_m * h_frac
        vest = (max(0.02, vest_top - vip.vest_height_m * v_frac), vest_top)
        posture = held if blend > 0.5 else "stand"
        body = Body(
            object_id="vip", kind="vip", class_name="person", is_vip=True,
            center=(float(pos[0]), float(pos[1])), yaw=heading,
            length=vip.depth_m, width=vip.width_m, height=height_now, shape="person",
            bgr=(70, 60, 50), vest=vest, vest_width=vip.vest_width_m, posture=posture,
            true_height=vip.height_m,
        )
        return VipState(
            position=(float(pos[0]), float(pos[1]), 0.0),
            velocity=(float(vel[0]), float(vel[1]), 0.0),
            heading=heading,
            speed=float(math.hypot(vel[0], vel[1])),
            posture=posture,
            height_now=height_now,
            vest=vest,
            body=body,
        )

    def _obstacle_state(self, ob: ObstacleSpec, t: float) -> ObstacleState | None:
        if t < ob.appear_s or (ob.vanish_s is not None and t >= ob.vanish_s):
            return None
        kind = OBSTACLE_KINDS[ob.kind]
        length, width, height = ob.size if ob.size is not None else kind.size
        if ob.height_m is not None:
            height = ob.height_m
        yaw = math.radians(ob.yaw_deg)
        n, e = ob.position
        vel = (0.0, 0.0)
        if ob.waypoints:
            w = np.asarray(ob.waypoints, dtype=float)
            n = float(np.interp(t, w[:, 0], w[:, 1]))
            e = float(np.interp(t, w[:, 0], w[:, 2]))
            k = int(np.searchsorted(w[:, 0], t, side="right"))
            if 0 < k < len(w):
                dt = w[k, 0] - w[k - 1, 0]
                vel = ((w[k, 1] - w[k - 1, 1]) / dt, (w[k, 2] - w[k - 1, 2]) / dt)
                if math.hypot(*vel) > 1e-6:
                    yaw = math.atan2(vel[1], vel[0])
        vest = None
        if ob.hi_vis_vest:
            top = height - self.spec.vip.vest_top_below_head_m
            vest = (max(0.02, top - self.spec.vip.vest_height_m), top)
        bgr = tuple(ob.bgr) if ob.bgr is not None else kind.bgr
        body = Body(
            object_id=ob.id, kind=ob.kind, class_name=kind.class_name, is_vip=False,
            center=(float(n), float(e)), yaw=yaw, length=float(length), width=float(width),
            height=float(height), shape=kind.shape, bgr=bgr, reflective=kind.reflective,  # type: ignore[arg-type]
            vest=vest, vest_width=self.spec.vip.vest_width_m if vest else 0.0, true_height=float(height),
        )
        return ObstacleState(ob.id, ob.kind, (float(n), float(e), 0.0), (vel[0], vel[1], 0.0), yaw, body)

    def at(self, t: float) -> WorldState:
        """Every pose at time t (s), world NED. Pure: the same t gives the same state."""
        t = float(t)
        if not math.isfinite(t):
            raise ScenarioError(f"world time must be finite, got {t}")
        obstacles = tuple(s for s in (self._obstacle_state(o, t) for o in self.spec.obstacles) if s is not None)
        return WorldState(t, self._vip_state(t), obstacles, self.lighting_at(t))

    def step(self, t: float) -> WorldState:
        """`at(t)`, remembered as the current state (`state`)."""
        self._state = self.at(t)
        return self._state

    @property
    def state(self) -> WorldState:
        if self._state is None:
            self._state = self.at(0.0)
        return self._state
