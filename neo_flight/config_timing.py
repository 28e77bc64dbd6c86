"""Config sections for time: how the airframe responds (`vehicle`) and how late perception may be (`perception`).

The stopping envelope (controllers/envelope.py) reads both. Defaults for `vehicle` are the real
ArduCopter SITL firmware's measured response (the real-autopilot issue's comparison table, speedup 1):

* a 1 m/s body-velocity step reaches 63 % after 0.83 s -> `velocity_tau_s = 0.83` (the definition of a
  first-order time constant; 0.74-0.80 s in later runs, so 0.83 is the slow end);
* `max_decel_mps2` is what makes the model's S_stop(v) (equation 2 there) bound the firmware's measured stop at
  every speed the controller flies. `neo-flight sitl compare` stops the firmware from 0.3 to 2.0 m/s
  (sim_sitl/vehicle_tuning.py has the sweep): 0.31 m from 0.5 m/s, 0.74 m from 1.0, 1.14 m from 1.4, 1.79 m
  from 2.0. Its S/v rises from 0.55 to 0.89 s (a dead time, then firm braking), a shape no single (tau, a)
  reproduces. With tau 0.83 s the model bounds every measured stop for a up to 1.4 m/s^2 (at 1.4 it is 3.6 %
  over the firmware at 1.6 m/s and 1.3 % over the simulated airframe at 2 m/s). 1.2 m/s^2 keeps it at least
  8 % over the firmware and 9.8 % over the simulated airframe from 0.3 to 2.0 m/s, for 3 cm more room at a
  1.3 m/s walk than 1.4 would need -> `max_decel_mps2 = 1.2`. `tests/test_envelope_vehicle.py` checks the
  bound against the simulated airframe, and `tests/test_sitl_compare.py` against the firmware, measured live.
  The earlier 0.76 (1 -> 0.1 m/s in 1.19 s as a constant deceleration) put S_stop(1.3 m/s) at 1.37 m where the
  firmware needs about 1.04 m: following a 1.3 m/s walk needed 4.04 m at 0.4 s reaction, outside the band;
  it needs 3.79 m with 1.2. The 1.5 before that (the peak of a triangular profile) was flown against a
  simulated airframe that braked at 0.8 m/s^2, weaker than the firmware above 1 m/s, and broke the rule there.
"""
from __future__ import annotations

from dataclasses import dataclass

from neo_flight.config_fields import F

__all__ = ["VehicleConfig", "PerceptionConfig", "airframe_warning", "PX4_SIH_VEHICLE"]


@dataclass(frozen=True)
class VehicleConfig:
    """The airframe's horizontal velocity response, as the autopilot's velocity loop gives it."""

    velocity_tau_s: float = F(0.83, lo=0.0, lo_open=True, hi=5.0,
                              doc="s: time to 63 % of a velocity step (real ArduCopter SITL: 0.83 s)")
    max_decel_mps2: float = F(1.2, lo=0.0, lo_open=True, hi=20.0,
                              doc="m/s^2: braking limit of the S_stop model, set so that it bounds the real "
                                  "ArduCopter's measured stops from 0.3 to 2 m/s with >= 8 % to spare")


#: The `vehicle` section for PX4 v1.16 SIH at its default gains (README, "PX4 SIH"). PX4's velocity loop carries
#: SIH's linear drag on its integrator (MPC_XY_VEL_I_ACC 0.4 against SIH_KDV 1 N/(m/s) on 1 kg), so after a zero
#: setpoint from steady flight the integrator keeps pushing while it unwinds: measured on SIH after 20 s at
#: speed, to < 0.02 m/s, 1.39 m from 0.77 m/s and 2.87 m from 1.19 m/s (S/v 1.8-2.4 s); the simulated PX4
#: airframe (sim_sitl/vehicle_tuning.PX4_SIH_PARAMS) 1.91 m from 0.80 and 2.90 m from 1.20. A lag of 2.7 s
#: bounds both with >= 10 % to spare up to 2 m/s (tests/test_envelope_vehicle.py); 1.2 m/s^2 keeps it a lag there.
PX4_SIH_VEHICLE = VehicleConfig(velocity_tau_s=2.7, max_decel_mps2=1.2)


def airframe_warning(vehicle: VehicleConfig, autopilot: str | None) -> str | None:
    """What to tell the operator when `vehicle` is still the ArduCopter default but the autopilot is another
    MAVLink one (the stopping envelope then models the wrong airframe); None when there is nothing to say."""
    if autopilot in (None, "ardupilot") or vehicle != VehicleConfig():
        return None
    return (f"vehicle.velocity_tau_s {vehicle.velocity_tau_s} s and vehicle.max_decel_mps2 {vehicle.max_decel_mps2} "
            f"m/s^2 are the real ArduCopter's measured response, but this autopilot is {autopilot}: the stopping "
            f"envelope may then allow more speed than the airframe can stop from. Measure it with `neo-flight sitl "
            f"compare URL --autopilot {autopilot}` and set both (PX4 v1.16 SIH at its default gains: "
            f"{PX4_SIH_VEHICLE.velocity_tau_s} s and {PX4_SIH_VEHICLE.max_decel_mps2} m/s^2, README)")


@dataclass(frozen=True)
class PerceptionConfig:
    """How old a perception result may be when a decision is taken on it."""

    max_latency_s: float = F(0.5, lo=0.0, lo_open=True, hi=5.0,
                             doc="s: older estimates are not acted on (hold + cue, as when coasting)")
