"""`perception.realtime`: the real pipeline in real time, worker thread + depth thread, on this CPU.

A 30 FPS camera is simulated by handing the same 1280x720 frame (with fresh timestamps) to
`Perception.submit` every 1/30 s; the control loop polls `latest()` every 2 ms, as the mission
loop does. Measured per run:

- vip_hz: fresh VIP estimates (a new frame with VIP measurements) per second;
- obstacle_hz: fresh estimates holding at least one obstacle per second;
- overhead: per processed frame, the worker's time minus the detector's inference (the depth
  network runs in its own thread and is not on the worker's path);
- depth_age: age of the depth map each estimate used.

The runs are repeated (`--repeat`) and each stage's median is over the runs' medians/rates, with
the spread (min..max) in the notes: the CPU is shared, one run is not a measurement.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from neo_flight.benchmarks import StageResult

__all__ = ["realtime_stages", "run_realtime", "VIP_HZ_TARGET", "OBSTACLE_HZ_TARGET"]

VIP_HZ_TARGET, OBSTACLE_HZ_TARGET = 10.0, 5.0
_FPS = 30.0


def run_realtime(det: Any, depth: Any, img: np.ndarray, intr: Any, cal: Any, seconds: float) -> dict[str, Any]:
    """One real-time run; rates (Hz) and per-frame samples (s)."""
    from neo_flight.app.wiring import make_perception
    from neo_flight.config import FlightConfig
    from neo_flight.types import Frame

    cfg = FlightConfig()
    cfg = dataclasses.replace(cfg, models=dataclasses.replace(cfg.models, depth_thread=True))
    p = make_perception(cfg, detector=det, depth_model=depth, intrinsics=intr, calibration=cal)
    seen, vip_t, obs_t, overhead, ages = -1, [], [], [], []
    try:
        t_start = time.monotonic()
        next_frame, i = t_start, 0
        while True:
            now = time.monotonic()
            if now - t_start >= seconds:
                break
            if now >= next_frame:
                p.submit(Frame(img, now, i))
                i += 1
                next_frame += 1.0 / _FPS
            s = p.latest()
            if s is not None and s.frame_index != seen:
                seen = s.frame_index
                if s.t - t_start > 1.0:  # after warm-up: the depth thread's first map
                    if s.vip_measurements:
                        vip_t.append(now)
                    if s.obstacles:
                        obs_t.append(now)
                    tm = s.timings
                    work = sum(v for k, v in tm.items() if "." not in k)
                    overhead.append(work - tm.get("detector.inference", 0.0) - tm.get("depth.inference", 0.0))
                    if s.depth_age_s is not None:
                        ages.append(s.depth_age_s)
            time.sleep(0.002)
    finally:
        p.close()
    span = seconds - 1.0
    return {"vip_hz": len(vip_t) / span, "obstacle_hz": len(obs_t) / span, "overhead": np.array(overhead),
            "ages": np.array(ages), "frames": i, "dropped": p.dropped_frames,
            "vip_gap_p95": float(np.percentile(np.diff(vip_t), 95)) if len(vip_t) > 2 else float("nan"),
            "depth_runs": p.depth_schedule.runs if p.depth_schedule else 0}


def _spread(vals: list[float]) -> str:
    return f"{min(vals):.3g}..{max(vals):.3g}"


def realtime_stages(args: Any, det: Any, depth: Any, img: np.ndarray, intr: Any, cal: Any) -> list[StageResult]:
    seconds = float(getattr(args, "seconds", None) or 10.0)
    runs = [run_realtime(det, depth, img, intr, cal, seconds) for _ in range(max(1, int(getattr(args, "repeat", 3))))]
    vip = [r["vip_hz"] for r in runs]
    obs = [r["obstacle_hz"] for r in runs]
    ovh = [float(np.median(r["overhead"])) if r["overhead"].size else float("nan") for r in runs]
    age = [float(np.median(r["ages"])) if r["ages"].size else float("nan") for r in runs]
    depth_hz = [r["depth_runs"] / seconds for r in runs]
    all_ovh = np.concatenate([r["overhead"] for r in runs]) if any(r["overhead"].size for r in runs) else np.zeros(1)
    q1, q3, p99 = np.percentile(all_ovh, [25, 75, 99])
    notes = {"runs": len(runs), "seconds": seconds, "vip_hz": float(np.median(vip)), "vip_hz_spread": _spread(vip),
             "vip_target_hz": VIP_HZ_TARGET, "obstacle_hz": float(np.median(obs)), "obstacle_hz_spread": _spread(obs),
             "obstacle_target_hz": OBSTACLE_HZ_TARGET, "depth_hz": float(np.median(depth_hz)),
             "depth_age_s": float(np.median(age)), "vip_gap_p95_s": float(np.median([r["vip_gap_p95"] for r in runs])),
             "dropped_frames": int(sum(r["dropped"] for r in runs)),
             "overhead_spread_ms": _spread([v * 1e3 for v in ovh])}
    return [StageResult("perception.realtime", int(all_ovh.size), float(np.median(ovh)), float(p99), float(q1),
                        float(q3), float(all_ovh.min()), notes)]
