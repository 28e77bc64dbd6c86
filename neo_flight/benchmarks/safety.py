"""`neo-flight bench` stage: one frame of safety = zones + cues + supervisor (+ guard) for 20 obstacles."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from neo_flight.benchmarks import StageResult, time_stage
from neo_flight.types import Box, Detection, ObjectEstimate, Telemetry, VelocityCommand, VipTrack

__all__ = ["stages", "TARGET_MEDIAN_S", "N_OBSTACLES"]

#: Issue 5: zones + cues + supervisor for 20 obstacles, median per frame.
TARGET_MEDIAN_S = 0.3e-3
N_OBSTACLES = 20


def _frames(n_frames: int = 64, seed: int = 0):
    """Pre-built frames: a VIP 3 m ahead and 20 jittering obstacles, two estimators each (neo, geometric)."""
    rng = np.random.default_rng(seed)
    classes = ("car", "bicycle", "person", "scooter", "bench")
    base = [(rng.uniform(-4, 4), rng.uniform(3.0, 10.0), classes[i % len(classes)]) for i in range(N_OBSTACLES)]
    boxes = [Box(20 + 40 * i, 100, 50 + 40 * i, 200) for i in range(N_OBSTACLES)]
    vip_det = Detection(Box(400, 200, 460, 400), "person", 0.9, is_vip=True)
    frames = []
    for _ in range(n_frames):
        vip = ObjectEstimate(vip_det, "neo", 3.0, 0.0, (rng.normal(0, 0.05), 0.5, 3.0 + rng.normal(0, 0.1)))
        obs = []
        for (x, z, cls), box in zip(base, boxes):
            det = Detection(box, cls, 0.8)
            for method in ("neo", "geometric"):
                xx, zz = x + rng.normal(0, 0.15), z + rng.normal(0, 0.15)
                obs.append(ObjectEstimate(det, method, math.hypot(xx, zz), math.atan2(xx, zz), (xx, 0.5, zz)))
        frames.append((vip, obs))
    return frames


def stages(args: Any = None) -> list[StageResult]:
    """Time the safety chain per frame (`args.n` samples when given)."""
    from safety.cues import CuePolicy
    from safety.supervisor import Supervisor
    from safety.zones import HazardZones

    n = int(getattr(args, "n", None) or 2000)
    frames = _frames()
    zones, policy, sup = HazardZones(), CuePolicy(), Supervisor()
    sup._state = "follow"  # benchmark the flying path, not preflight
    state = {"k": 0}
    dt = 1.0 / 30.0

    def frame() -> object:
        k = state["k"] = state["k"] + 1
        t = k * dt
        vip, obs = frames[k % len(frames)]
        upd = zones.update(t, vip, obs)
        policy.on_zones(t, upd)
        track = VipTrack(t, 3.0, 0.0, 0.01, "tracking", 0.0, nearest=2.9, bearing=0.02)
        tel = Telemetry(t, True, "GUIDED", (1.0, 0.0, -1.5), 1.5, (0.8, 0.0, 0.0), (0.0, 0.0, 0.0), 90.0, 0.1, True)
        d = sup.update(t, track=track, telemetry=tel, hazards=upd.hazards)
        if d.changed:
            policy.on_state(t, d.state, d.reason)
        cue = policy.next(t)
        return sup.guard(VelocityCommand(0.6, 0.1, 0.0, 0.05, t=t), d.state, track), cue

    notes: dict[str, float | str] = {
        "what": f"zones+cues+supervisor+guard, {N_OBSTACLES} obstacles x 2 estimators",
        "target_ms": TARGET_MEDIAN_S * 1e3,
    }
    res = time_stage("safety.frame", frame, n=n, warmup=50, notes=notes)
    res.notes["within_target"] = "yes" if res.median <= TARGET_MEDIAN_S else "NO"
    res.notes["hazards"] = float(len(zones.current()))

    z2 = HazardZones()
    st2 = {"k": 0}

    def zones_only() -> object:
        k = st2["k"] = st2["k"] + 1
        vip, obs = frames[k % len(frames)]
        return z2.update(k * dt, vip, obs)

    res2 = time_stage("safety.zones", zones_only, n=n, warmup=50, notes={"what": f"{N_OBSTACLES} obstacles"})
    return [res, res2]
