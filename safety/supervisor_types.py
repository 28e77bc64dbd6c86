"""The supervisor's vocabulary: its states and actions, the `Decision` and `StateTransition` it reports, and the
per-update context its rules read (safety/supervisor.py re-exports the public names)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from neo_flight.types import Hazard, Telemetry, VipTrack

__all__ = ["STATES", "ACTIONS", "TAKEOFF_HYSTERESIS_M", "Decision", "StateTransition"]

STATES = ("preflight", "takeoff", "acquire", "follow", "hold", "land", "landed", "emergency")
ACTIONS = ("none", "arm_takeoff", "follow", "hold", "land", "disarm", "release", "backoff")
#: Preflight -> takeoff needs the VIP this much beyond d_min; takeoff aborts only below d_min itself,
#: so a VIP standing near 2 m does not make takeoff and preflight (and their cues) flap.
TAKEOFF_HYSTERESIS_M = 0.2
#: Causes that are failsafes: logged as warnings.
_FAILSAFES = {
    "vip_coasting", "vip_stale", "vip_lost", "identity_ambiguous", "link_lost", "geofence", "battery_low",
    "operator_stop", "acquire_timeout", "pilot_override", "disarmed", "takeoff_failed", "too_close",
}


@dataclass(frozen=True)
class Decision:
    """What the supervisor decided at time t, and why."""

    state: str
    previous_state: str
    changed: bool
    action: str
    reason: str
    t: float

    @property
    def cause(self) -> str:
        """The reason's cause code (text before the first ':')."""
        return self.reason.split(":", 1)[0]


@dataclass(frozen=True)
class StateTransition:
    """One state change, with its reason and time."""

    t: float
    previous_state: str
    state: str
    reason: str

    @property
    def cause(self) -> str:
        return self.reason.split(":", 1)[0]


@dataclass(frozen=True)
class _Ctx:
    t: float
    track: VipTrack | None
    tel: Telemetry | None
    hazards: Sequence[Hazard]
    ambiguous: bool
    home: Sequence[float]
    link_silent: float
    outside: str
    #: Age of the newest estimate when it is too old to act on (None: fresh enough).
    stale_age: float | None = None


def _horizontal_speed(tel: Telemetry | None) -> float | None:
    if tel is None:
        return None
    try:
        s = math.hypot(tel.velocity[0], tel.velocity[1])
    except (TypeError, IndexError):
        return None
    return s if math.isfinite(s) else None


def _mode_key(mode: str) -> str:
    """Mode names compared case-blind, with PX4's "AUTO.LAND" and "AUTO_LAND" the same."""
    return str(mode).strip().upper().replace(".", "_")
