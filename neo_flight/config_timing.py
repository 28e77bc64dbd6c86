"""Config sections for time: how the airframe responds (`vehicle`) and how late perception may be (`perception`).

The stopping envelope (controllers/envelope.py) reads both. Defaults for `vehicle` are the real
ArduCopter SITL firmware's measured response (the real-autopilot issue's comparison table, speedup 1):

* a 1 m/s body-velocity step reaches 63 % after 0.83 s -> `velocity_tau_s = 0.83` (the definition of a
  first-order time constant);
* a stop from 1 m/s after a zero setpoint falls below 0.1 m/s after 1.19 s. A first-order lag of 0.83 s
  would need tau * ln(10) = 1.91 s, so the firmware brakes harder than the lag alone: on a jerk-limited
  (triangular) deceleration profile, dv = 0.9 m/s in T = 1.19 s peaks at 2 * dv / T = 1.5 m/s^2
  -> `max_decel_mps2 = 1.5`. The lag model with these two numbers stops SLOWER and LONGER than the
  firmware (0.83 m from 1 m/s against about 0.6 m for the measured profile), i.e. on the safe side.
"""
from __future__ import annotations

from dataclasses import dataclass

from neo_flight.config_fields import F

__all__ = ["VehicleConfig", "PerceptionConfig"]


@dataclass(frozen=True)
class VehicleConfig:
    """The airframe's horizontal velocity response, as the autopilot's velocity loop gives it."""

    velocity_tau_s: float = F(0.83, lo=0.0, lo_open=True, hi=5.0,
                              doc="s: time to 63 % of a velocity step (real ArduCopter SITL: 0.83 s)")
    max_decel_mps2: float = F(1.5, lo=0.0, lo_open=True, hi=20.0,
                              doc="m/s^2: braking limit (ArduCopter stop 1 -> 0.1 m/s in 1.19 s: 2*0.9/1.19)")


@dataclass(frozen=True)
class PerceptionConfig:
    """How old a perception result may be when a decision is taken on it."""

    max_latency_s: float = F(0.5, lo=0.0, lo_open=True, hi=5.0,
                             doc="s: older estimates are not acted on (hold + cue, as when coasting)")
