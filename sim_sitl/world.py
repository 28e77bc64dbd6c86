"""The simulated world: a VIP walking a scripted path, obstacles of true sizes, lighting over time.

Frame: world NED (north, east, down), metres, origin on the ground where the scenario puts it; the
ground is the plane down = 0. Yaw/heading is the NED yaw (0 = north, positive clockwise seen from
above). Everything is deterministic: `World(spec, seed)` precomputes the VIP trajectory once (the
only randomness, a small gait speed fluctuation, comes from the seed) and `at(t)` is a pure lookup.
The specs live in `world_spec`, the per-instant states in `world_state`; this module re-exports both.
"""
from __future__ import annotations

import math

import numpy as np

from neo_flight.errors import ScenarioError
from sim_sitl.world_spec import (LEG_KINDS, OBSTACLE_KINDS, POSTURES, SCENES, LightingKey, ObstacleKind,
                                 ObstacleSpec, PathLeg, SceneLook, VipSpec, WorldSpec, world_spec_problems)
from sim_sitl.world_state import Body, LightingState, ObstacleState, VipState, WorldState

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
    "world_spec_problems",
]

#: Integration step of the precomputed VIP trajectory, s.
_DT = 0.02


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
