"""Config sections for time: how the airframe responds (`vehicle`) and how late perception may be (`perception`).

The stopping envelope (controllers/envelope.py) reads both. Defaults for `vehicle` are the real
ArduCopter SITL firmware's measured response (the real-autopilot issue's comparison table, speedup 1):

* a 1 m/s body-velocity step reaches 63 % after 0.83 s -> `velocity_tau_s = 0.83` (the definition of a
  first-order time constant);
* a stop from 1 m/s after a zero setpoint falls below 0.1 m/s after 1.19 s. A first-order lag of 0.83 s
  would need tau * ln(10) = 1.91 s, so the firmware brakes harder than the lag alone, close to constant
  deceleration (sim_sitl/vehicle_tuning.py reproduces it with a 0.8 m/s^2 limit): dv = 0.9 m/s in
  T = 1.19 s is a sustained dv / T = 0.76 m/s^2 -> `max_decel_mps2 = 0.76`. The envelope's model brakes at
  this limit above the knee v = a * tau, so it must be the deceleration the vehicle SUSTAINS, not a peak:
  the 1.5 m/s^2 peak of a triangular profile (the earlier default) made S_stop(1.4 m/s) 1.17 m where the
  firmware-tuned vehicle needs about 1.27 m, and `dead_stop` at latency 0.4 s came within 1.96 m of the
  VIP. With 0.76 the model stops slower and longer than the firmware at every speed (0.92 m from 1 m/s
  against 0.74 m measured), i.e. on the safe side.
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
    max_decel_mps2: float = F(0.76, lo=0.0, lo_open=True, hi=20.0,
                              doc="m/s^2: sustained braking (ArduCopter stop 1 -> 0.1 m/s in 1.19 s: 0.9/1.19)")


@dataclass(frozen=True)
class PerceptionConfig:
    """How old a perception result may be when a decision is taken on it."""

    max_latency_s: float = F(0.5, lo=0.0, lo_open=True, hi=5.0,
                             doc="s: older estimates are not acted on (hold + cue, as when coasting)")
