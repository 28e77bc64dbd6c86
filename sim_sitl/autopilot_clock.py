"""A `Clock` that follows an external autopilot's own clock (its messages' time_boot_ms).

An external run (`neo-flight sim --vehicle external`) must see the world, the camera frames, the scenario
timeline and the mission's timers on the autopilot's time: SITL's `--speedup N` runs it N times faster
than the wall clock, and a SITL starved of CPU runs slower. Between the autopilot's messages the clock
extrapolates at the measured rate (autopilot seconds per wall second), so it keeps running, and the
link's heartbeat watchdog keeps working, if the autopilot goes silent. It never runs backwards: when a
sample is behind the extrapolation the clock holds until the autopilot catches up. An autopilot reboot
(its time restarting) continues the clock from where it was.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

__all__ = ["AutopilotClock"]


class AutopilotClock:
    """Seconds of the autopilot's clock; before its first message, wall seconds since construction."""

    def __init__(self, source: Callable[[], float | None], wall: Callable[[], float] = time.monotonic,
                 rate_window_s: float = 1.0) -> None:
        self._source = source
        self._wall = wall
        self._lock = threading.Lock()
        self._w0 = wall()
        self._sample: float | None = None  # the latest autopilot time seen, s
        self._sample_wall = self._w0
        self._offset = 0.0  # clock = autopilot time + offset (changes only at a reboot)
        self._rate = 1.0
        self._rate_ref: tuple[float, float] | None = None  # (autopilot s, wall s) of the rate window start
        self._rate_window_s = float(rate_window_s)
        self._rate_windows = 0
        self._last = 0.0

    @property
    def rate(self) -> float:
        """Autopilot seconds per wall second, measured (the effective speedup)."""
        return self._rate

    def _update(self, w: float) -> None:
        s = self._source()
        if s is None or s == self._sample:
            return
        if self._sample is None:
            self._offset = 0.0 if s >= self._last else self._last - s
        elif s < self._sample - 1.0:  # the autopilot restarted: continue from here
            self._offset = self._last - s
            self._rate_ref = None
        self._sample, self._sample_wall = s, w
        if self._rate_ref is None:
            self._rate_ref = (s, w)
        elif w - self._rate_ref[1] >= self._rate_window_s:
            inst = (s - self._rate_ref[0]) / (w - self._rate_ref[1])
            mixed = inst if self._rate_windows == 0 else 0.7 * self._rate + 0.3 * inst
            self._rate = min(max(mixed, 0.05), 100.0)
            self._rate_windows += 1
            self._rate_ref = (s, w)

    def now(self) -> float:
        with self._lock:
            w = self._wall()
            self._update(w)
            if self._sample is None:
                t = w - self._w0
            else:
                t = self._sample + self._offset + (w - self._sample_wall) * self._rate
            self._last = max(self._last, t)
            return self._last

    def sleep(self, seconds: float) -> None:
        """Wait `seconds` of the autopilot's clock."""
        if seconds <= 0:
            return
        target = self.now() + seconds
        while True:
            left = target - self.now()
            if left <= 0:
                return
            time.sleep(min(max(left / max(self._rate, 0.05), 0.0005), 0.01))
