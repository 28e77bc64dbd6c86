"""`perception.pipeline_overhead_cpu`: the pipeline's own work per frame, without the networks' inference.

The detector and the depth network are replaced by replays that run their real preprocessing
and postprocessing on the output their real inference gave for the same frame; `Perception.process`
then does everything but inference. Timed as this thread's CPU time (`time.thread_time`), which
other processes on a shared CPU barely disturb, with the whole process's CPU time (OpenCV's worker
threads included), the wall time and the 1-minute load average beside it.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from neo_flight.benchmarks import StageResult

__all__ = ["overhead_stages"]


class _Replay:
    """A detector or depth model whose inference is its recorded output for the bench frame."""

    def __init__(self, model: Any, img: np.ndarray, kind: str) -> None:
        self.model, self.kind = model, kind
        blob, _ = model.preprocess(img)
        run = model.infer if kind == "detector" else model.infer_blob
        self.out = np.array(run(blob), copy=True)
        self.last_timings = {"inference": 0.0}

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["model"], name)

    def _run(self, frame: Any) -> Any:
        blob, meta = self.model.preprocess(frame)
        return self.model.postprocess(self.out, meta)

    def detect(self, frame: Any) -> Any:
        return self._run(frame)

    def infer(self, frame: Any) -> Any:
        return self._run(frame)


def overhead_stages(det: Any, depth: Any, img: np.ndarray, intr: Any, cal: Any, n: int, target_ms: float,
                    config: Any = None) -> list[StageResult]:
    from neo_flight.app.wiring import make_perception
    from neo_flight.config import FlightConfig
    from neo_flight.types import Frame

    base = getattr(det, "detector", det)  # a TiledDetector replays its whole-frame pass only
    p = make_perception(config or FlightConfig(), detector=_Replay(base, img, "detector"),
                        depth_model=_Replay(depth, img, "depth"), intrinsics=intr, calibration=cal)
    for i in range(5):
        p.process(Frame(img, i / 30.0, i))
    cpu, proc, wall = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        f = Frame(img, (i + 5) / 30.0, i + 5)
        c0, p0, w0 = time.thread_time(), time.process_time(), time.perf_counter()
        scene = p.process(f)
        cpu[i], proc[i], wall[i] = time.thread_time() - c0, time.process_time() - p0, time.perf_counter() - w0
    q1, med, q3, p99 = np.percentile(cpu, [25, 50, 75, 99])
    notes = {"target_ms": target_ms, "meets_target": "yes" if med * 1e3 <= target_ms else "no",
             "wall_median_ms": float(np.median(wall) * 1e3),
             # every thread of the process: OpenCV's own worker threads too, which thread time leaves out
             "process_cpu_median_ms": round(float(np.median(proc) * 1e3), 3),
             "load_1min": round(os.getloadavg()[0], 2), "obstacles": len(scene.obstacles),
             "vip_sources": len(scene.vip_measurements), "clock": "thread CPU time"}
    return [StageResult("perception.pipeline_overhead_cpu", n, float(med), float(p99), float(q1), float(q3),
                        float(cpu.min()), notes)]
