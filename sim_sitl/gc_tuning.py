"""The cyclic garbage collector during a simulator run (`neo-flight sim`, a campaign's run): the objects alive
when it starts frozen, young ones collected less often.

A flight allocates tens of small objects a frame (dataclasses, dicts, boxes) and frees almost all of them by
reference counting; the cyclic collector still walks every tracked object at each full collection, and by the
time the loop starts the process holds hundreds of thousands of long-lived ones (numpy, OpenCV, SciPy, pymavlink,
the world and the models). Measured on a `default` run (2-core machine): 0.46 s of collections, ~5 % of its wall
time; 0.08 s with this. `gc.freeze()` moves the objects that exist when the run starts out of the collector's
sight for the run (`gc.unfreeze()` gives them back after), and a larger first-generation threshold collects
the short-lived ones in fewer, larger passes. No result depends on when a collection runs (nothing in the
flight loop has a finaliser that acts on the flight).
"""
from __future__ import annotations

import gc
from contextlib import contextmanager
from typing import Iterator

__all__ = ["steady_gc", "FLIGHT_GC_THRESHOLD0"]

#: First-generation threshold during a flight (CPython's default is 700 allocations).
FLIGHT_GC_THRESHOLD0 = 20_000


@contextmanager
def steady_gc() -> Iterator[None]:
    """Inside: the objects alive on entry (after a full collection) are frozen and generation 0 is collected every
    `FLIGHT_GC_THRESHOLD0` allocations; on exit the thresholds and the frozen objects are given back."""
    old = gc.get_threshold()
    gc.collect()  # ~20 ms: garbage left by an earlier run in this process (a Ray worker's) is not frozen with it
    gc.freeze()
    gc.set_threshold(max(old[0], FLIGHT_GC_THRESHOLD0), *old[1:])
    try:
        yield
    finally:
        gc.set_threshold(*old)
        gc.unfreeze()
