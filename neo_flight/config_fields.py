"""`F`: a dataclass field carrying its validation metadata (range, choices, doc) for the typed-YAML loader.

Lives apart from config.py so config sections defined in other modules (config_timing.py) can use it
without an import cycle; `neo_flight.config` re-exports it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Any

__all__ = ["F"]


def _rng(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
         choices: tuple | None = None, doc: str = "") -> dict:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "choices": choices, "doc": doc}


def F(default: Any = dataclasses.MISSING, *, factory: Any = None, **kw: Any) -> Any:
    """A dataclass field with validation metadata (range, choices)."""
    meta = _rng(**kw)
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)
