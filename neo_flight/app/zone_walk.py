"""The VIP's walk the mission gives the hazard zones (safety/zones.py moves its tracks by it between captures)."""
from __future__ import annotations

import math

from neo_flight.types import Telemetry, VipTrack

__all__ = ["zone_walk_speed"]


def zone_walk_speed(track: VipTrack | None, telemetry: Telemetry | None, following: bool = True) -> float | None:
    """The VIP's ground speed the hazard zones move their tracks by: the filter's `ground_speed` while
    following and tracking the VIP on live telemetry, else None (not known).

    Why each condition: coasting, the speed is the filter's guess; without telemetry the drone's own speed is
    held from the last sample while the autopilot may have stopped, so the VIP's speed formed from it errs by
    the drone's; in the take-off the climb moves every distance reading and the speed of a VIP standing still
    swings by +-0.9 m/s (`link_loss` seed 11: "bicycle ahead right, five metres" for one 6.3 m away)."""
    if not following or track is None or track.status != "tracking" or telemetry is None or not telemetry.link_ok:
        return None
    u = track.ground_speed
    return float(u) if isinstance(u, (int, float)) and math.isfinite(u) else None
