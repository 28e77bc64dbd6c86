"""A network whose output holds NaN or inf is a perception failure, not "nothing detected".

`check_finite_output` counts such outputs on the model object (`nonfinite_outputs`), warns once, and raises
`PerceptionError`: the mission counts the frame as a perception error, the filter sees no VIP, and the
supervisor's VIP-lost failsafe holds and then lands (safety/supervisor.py), exactly as for a dead camera.
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from neo_flight.errors import PerceptionError

__all__ = ["check_finite_output"]

log = logging.getLogger(__name__)


def check_finite_output(model: Any, out: np.ndarray) -> None:
    """Raise `PerceptionError` (after counting, warning on the first) when `out` holds NaN or inf."""
    finite = np.isfinite(out)
    if finite.all():
        return
    model.nonfinite_outputs = getattr(model, "nonfinite_outputs", 0) + 1
    bad = int(finite.size - np.count_nonzero(finite))
    name = getattr(model, "path", type(model).__name__)
    if model.nonfinite_outputs == 1:
        log.warning("%s: output holds %d NaN/inf values; every such frame is a perception failure "
                    "(check the model export and its input normalisation)", name, bad)
    raise PerceptionError(f"{name}: network output holds {bad} NaN/inf values (frame {model.nonfinite_outputs} "
                          f"so far): treated as a perception failure")
