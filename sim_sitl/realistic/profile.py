"""Pick the simulated perception for an error profile: "ideal" (sim_sitl.sim_perception alone) or
"realistic" (its models wrapped by the fitted error processes of this package)."""
from __future__ import annotations

from typing import Any

from neo_flight.errors import ScenarioError
from sim_sitl.sim_perception import PerceptionParams, SimDepthModel, SimDetector

__all__ = ["ERROR_PROFILES", "make_sim_perception"]

ERROR_PROFILES = ("realistic", "ideal")


def make_sim_perception(params: PerceptionParams, seed: int, errors: str | None = None) -> tuple[Any, Any]:
    """(detector, depth model) for `errors` (default: the scenario's `perception.errors`)."""
    profile = errors or params.errors
    if profile not in ERROR_PROFILES:
        raise ScenarioError(f"--errors must be one of {', '.join(ERROR_PROFILES)}, got {profile!r}")
    if profile == "ideal":
        return SimDetector(params.detector, seed=seed), SimDepthModel(params.depth, seed=seed)
    from sim_sitl.realistic.depth_errors import RealisticDepthModel
    from sim_sitl.realistic.detector_errors import RealisticDetector

    return RealisticDetector(params.detector, seed=seed), RealisticDepthModel(params.depth, seed=seed)
