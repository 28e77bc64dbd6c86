"""Sources of time: the `Clock` protocol, real (monotonic) time and lockstep simulated time (leaf module)."""
from __future__ import annotations

import time
from typing import Protocol

from neo_flight.errors import InvalidInputError

__all__ = ["Clock", "MonotonicClock", "SimClock"]


class Clock(Protocol):
    """Source of time: real or simulated."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    """Real time from `time.monotonic`."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Simulated time: advances only when told to (lockstep)."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._t += seconds

    def advance(self, seconds: float) -> float:
        if seconds < 0:
            raise InvalidInputError(f"cannot move simulated time backwards by {seconds} s")
        self._t += seconds
        return self._t

    def set(self, t: float) -> None:
        if t < self._t:
            raise InvalidInputError(f"cannot move simulated time back from {self._t} to {t}")
        self._t = float(t)
