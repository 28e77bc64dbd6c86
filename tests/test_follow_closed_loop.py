"""Closed loop: VipFilter + FollowController against a kinematic drone and a walking VIP.

The drone is a point with yaw whose velocity follows the body-FRD command through a
first-order lag; the VIP walks a gently curving path at 0.5-1.4 m/s with stops and speed
changes. Measurements are the true horizontal distance plus 10 cm noise from three sources,
seen with two frames of latency.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pytest

from controllers import FollowController, VipFilter
from neo_flight.config import CameraConfig, FollowConfig
from neo_flight.geometry import camera_vfov_rad
from neo_flight.types import Telemetry, VipMeasurement

DT = 1.0 / 30.0
VFOV = camera_vfov_rad(CameraConfig())
#: (duration s, speed m/s): stops, slow, brisk, changes.
WALK = [(2, 0.0), (6, 0.5), (5, 1.0), (3, 0.0), (8, 1.4), (4, 0.8), (2, 0.0), (6, 1.2), (3, 0.6), (4, 0.0), (5, 1.4)]


def _schedule(t: float, segments: list[tuple[float, float]]) -> float:
    acc = 0.0
    for dur, v in segments:
        if t < acc + dur:
            return v
        acc += dur
    return 0.0


@dataclass
class Result:
    t: np.ndarray
    d: np.ndarray
    h: np.ndarray  # h' = drone height - VIP height
    h_line: np.ndarray  # the controller's target h' at the true distance
    reasons: list[str] = field(default_factory=list)


def fly(follow: FollowConfig | None = None, *, seed: int = 0, segments=WALK, vip_accel: float = 1.0,
        box_scale=lambda t: 1.0, noise: float = 0.10, tau: float = 0.15, latency_frames: int = 2) -> Result:
    """Run the loop for the length of `segments`; `box_scale(t)` multiplies the box sources (bending)."""
    rng = np.random.default_rng(seed)
    ctrl = FollowController(follow, vfov_rad=VFOV)
    filt = VipFilter()
    vip_h = ctrl.config.vip_height_m
    vip = np.array([3.0, 0.0])  # world x north, y east (m)
    heading, speed = 0.0, 0.0
    drone, vel, yaw, alt, vz_up = np.zeros(2), np.zeros(2), 0.0, 1.0, 0.0
    pending: deque = deque()
    out_t, out_d, out_h, out_line, reasons = [], [], [], [], []
    duration = sum(s[0] for s in segments)
    for k in range(int(duration / DT)):
        t = k * DT
        # VIP: speed towards the schedule within a human acceleration, slowly curving path.
        want = _schedule(t, segments)
        speed += float(np.clip(want - speed, -vip_accel * DT, vip_accel * DT))
        heading += 0.05 * math.sin(0.2 * t) * DT
        vip = vip + speed * DT * np.array([math.cos(heading), math.sin(heading)])
        rel = vip - drone
        d = float(np.hypot(*rel))
        bearing = (math.atan2(rel[1], rel[0]) - yaw + math.pi) % (2 * math.pi) - math.pi
        scale = box_scale(t)
        pending.append([
            VipMeasurement(t, d * scale + rng.normal(0, noise), "regression", bearing + rng.normal(0, 0.01)),
            VipMeasurement(t, d + rng.normal(0, noise), "neo", bearing + rng.normal(0, 0.01)),
            VipMeasurement(t, d * scale + rng.normal(0, noise), "geometric", bearing + rng.normal(0, 0.01)),
        ])
        if len(pending) > latency_frames:
            ms = pending.popleft()
            track = filt.update_measurements(ms[0].t, ms)
        else:
            track = filt.track(t)
        tel = Telemetry(t, True, "GUIDED", (drone[0], drone[1], -alt), alt, (vel[0], vel[1], -vz_up),
                        (0.0, 0.0, yaw), 90.0, 0.0, True)
        cmd = ctrl.update(track, track.bearing, tel)
        # Drone: body FRD command -> world, first-order velocity response.
        c, s = math.cos(yaw), math.sin(yaw)
        want_v = np.array([cmd.vx * c - cmd.vy * s, cmd.vx * s + cmd.vy * c])
        a = DT / tau
        vel = vel + a * (want_v - vel)
        vz_up += a * (-cmd.vz - vz_up)
        drone = drone + vel * DT
        alt += vz_up * DT
        yaw += cmd.yaw_rate * DT
        out_t.append(t)
        out_d.append(d)
        out_h.append(alt - vip_h)
        out_line.append(ctrl.target_offset(d))
        reasons.append(cmd.reason)
    return Result(np.array(out_t), np.array(out_d), np.array(out_h), np.array(out_line), reasons)


SETTLE_S = 5.0


@pytest.mark.parametrize("follow", [None, FollowConfig(h_near=-0.5, h_far=0.3)], ids=["default-line", "sloped-line"])
@pytest.mark.parametrize("seed", [0, 1])
def test_walking_vip_stays_in_band_and_on_line(follow, seed, record_property):
    r = fly(follow, seed=seed)
    cfg = follow or FollowConfig()
    after = r.t > SETTLE_S
    h_rms = float(np.sqrt(np.mean((r.h[after] - r.h_line[after]) ** 2)))
    record_property("d_range", (float(r.d[after].min()), float(r.d[after].max())))
    record_property("h_rms_m", h_rms)
    print(f"d in [{r.d[after].min():.2f}, {r.d[after].max():.2f}] m, min overall {r.d.min():.2f} m, "
          f"h' RMS {h_rms:.3f} m")
    assert r.d[after].min() >= 2.0 and r.d[after].max() <= 4.0
    assert r.d.min() >= cfg.d_min  # no overshoot below d_min, settling included
    assert h_rms < 0.15
    # The loop really followed: it spent most of the walk in "follow".
    assert sum(x.startswith("follow") for x in r.reasons) > 0.9 * len(r.reasons)


def test_sudden_stop_from_brisk_walk_never_below_d_min():
    segments = [(8, 1.4), (6, 0.0), (6, 1.4), (5, 0.0)]
    for seed in (0, 1, 2):
        r = fly(seed=seed, segments=segments, vip_accel=1e6)  # the VIP stops dead
        assert r.d.min() >= 2.0, f"seed {seed}: {r.d.min():.3f} m"


def test_bent_vip_box_sources_too_far_nearest_keeps_d_min():
    """While stopped the VIP bends: box sources read 1.5x too far, Neo stays right."""
    segments = [(6, 1.0), (10, 0.0), (4, 0.8)]

    def bend(t: float) -> float:
        return 1.0 + 0.5 * float(np.clip((t - 7.0) / 1.5, 0.0, 1.0)) * (t < 14.0)

    r = fly(seed=3, segments=segments, box_scale=bend)
    assert r.d.min() >= 2.0, f"{r.d.min():.3f} m"
