"""Perception delay in lockstep: the SceneEstimate of a frame captured at t reaches the mission at t + latency.

Real flight runs perception in a worker (`models.worker: true`): every decision sees a result one
pipeline delay old. In lockstep the pipeline runs inline, so without this the delay is exactly 0.
`DelayedPerception` wraps the simulator's `Perception`: each frame is processed at once (the
numbers do not depend on when), queued with its delivery time t + latency on the simulated clock,
and handed to the mission at the first step at or after that time, never earlier. Latency per frame
is drawn from N(latency_s, latency_jitter_s^2), clipped at 0; a single worker delivers in order,
so a frame is never delivered before the one captured before it. When several results are due at one
step the newest is handed over (as a worker's `latest()` does) and the older ones count as dropped.
With latency_s = latency_jitter_s = 0 every result is delivered in its own step, as before.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import numpy as np

from neo_flight.types import Frame, SceneEstimate

__all__ = ["DelayedPerception", "LatencyDraw"]


class LatencyDraw:
    """Per-frame latencies, s: N(mean, jitter^2) clipped at 0, from a seeded generator."""

    def __init__(self, mean_s: float, jitter_s: float = 0.0, seed: int = 0) -> None:
        if not (math.isfinite(mean_s) and mean_s >= 0.0 and math.isfinite(jitter_s) and jitter_s >= 0.0):
            raise ValueError(f"latency mean and jitter must be finite and >= 0, got {mean_s!r}, {jitter_s!r}")
        self.mean_s = float(mean_s)
        self.jitter_s = float(jitter_s)
        self._rng = np.random.default_rng(seed)

    def __call__(self) -> float:
        if self.jitter_s == 0.0:
            return self.mean_s
        return max(0.0, self.mean_s + self.jitter_s * float(self._rng.standard_normal()))


class DelayedPerception:
    """Wraps a lockstep `Perception`: `process(frame)` returns the newest result now due, or None."""

    def __init__(self, inner: Any, clock: Any, draw: LatencyDraw) -> None:
        self.inner = inner
        self.clock = clock
        self.draw = draw
        self._queue: deque[tuple[float, SceneEstimate]] = deque()
        self._last_delivery = -math.inf
        self.delivered = 0
        self.dropped = 0

    def process(self, frame: Frame) -> SceneEstimate | None:
        scene = self.inner.process(frame)
        if scene is not None:
            due = max(frame.t + self.draw(), self._last_delivery)
            self._last_delivery = due
            self._queue.append((due, dataclasses.replace(scene, latency=due - frame.t)))
        return self._due(self.clock.now())

    def _due(self, now: float) -> SceneEstimate | None:
        out = None
        while self._queue and self._queue[0][0] <= now + 1e-9:
            if out is not None:
                self.dropped += 1
            out = self._queue.popleft()[1]
        if out is not None:
            self.delivered += 1
        return out

    def __getattr__(self, name: str) -> Any:
        # everything else (close, stats, calibration, ...) is the wrapped pipeline's
        return getattr(self.inner, name)


def with_latency(perception: Any, clock: Any, params: Any, seed: int, mean_override_s: float | None = None) -> Any:
    """`perception` delayed by the scenario's perception.latency_s / latency_jitter_s (mean overridden by
    `neo-flight sim --latency`); the seed is the run's, offset so it draws apart from the perception noise."""
    mean = params.latency_s if mean_override_s is None else float(mean_override_s)
    return DelayedPerception(perception, clock, LatencyDraw(mean, params.latency_jitter_s, seed + 7919))
