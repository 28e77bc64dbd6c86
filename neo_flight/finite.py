"""`finite_number`: one checked conversion of an input to a finite float (leaf module)."""
from __future__ import annotations

import math

from neo_flight.errors import InvalidInputError

__all__ = ["finite_number"]


def finite_number(name: str, value: float) -> float:
    """`value` as a finite float, or `InvalidInputError` naming `name`."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {value!r}")
    return v
