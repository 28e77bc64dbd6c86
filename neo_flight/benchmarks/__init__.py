"""Benchmark stages for `neo-flight bench`: each module's `stages(args)` yields `StageResult`s."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["StageResult", "time_stage"]


@dataclass(frozen=True)
class StageResult:
    """Timings of one stage, seconds."""

    name: str
    n: int
    median: float
    p99: float
    q1: float
    q3: float
    minimum: float
    #: Free-form extra numbers (ratios, targets) to print beside the timings.
    notes: dict[str, float | str] = field(default_factory=dict)

    def line(self) -> str:
        ms = 1e3
        extra = "  ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.notes.items())
        return (
            f"{self.name:<40s} n={self.n:<6d} median={self.median*ms:8.3f} ms  p99={self.p99*ms:8.3f} ms  "
            f"IQR=[{self.q1*ms:.3f}, {self.q3*ms:.3f}] ms  {extra}"
        ).rstrip()


def time_stage(name: str, fn: Callable[[], object], n: int = 200, warmup: int = 10,
               notes: dict[str, float | str] | None = None) -> StageResult:
    """Time `fn` n times after `warmup` calls; median, p99 and quartiles."""
    for _ in range(warmup):
        fn()
    samples = np.empty(n)
    clock = time.perf_counter
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    q1, med, q3, p99 = np.percentile(samples, [25, 50, 75, 99])
    return StageResult(name, n, float(med), float(p99), float(q1), float(q3), float(samples.min()), dict(notes or {}))
