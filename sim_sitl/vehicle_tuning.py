"""The simulated MAVLink vehicle's response: tuned to the real ArduCopter firmware, and PX4 SIH's from its parameters.

Measured with `neo-flight sitl compare` on ArduCopter SITL (../shared/sitl in the test material, ArduPilot
master 2025-07-21, `--model +`, copter.parm defaults) at speedup 1 on the project's 2-core machine (measured
autopilot speedup 0.99), 2026-12-24, autopilot clock. Firmware figures: take-off to 1.8 m 5.26 s; LAND to
disarmed 6.96 s; last setpoint (GUID_TIMEOUT 3 s) to < 0.05 m/s 4.44 s; and the stop sweep, a step from
hover to v, 3 s at v, then zero setpoints:

    v, m/s                         0.3   0.5   0.8   1.0   1.2   1.4   1.6   1.8   2.0
    step to v, time to 63 %, s     0.66  0.68  0.72  0.76  0.78  0.82  0.84  0.86  0.90
    stop, time to < 0.1 m/s, s     0.60  0.82  1.08  1.20  1.32  1.44  1.56  1.72  1.82
    stop, distance, m              0.17  0.31  0.56  0.74  0.93  1.14  1.35  1.58  1.79

The firmware's stop is neither exponential (S/v would be constant) nor constant deceleration (S would grow as
v^2): S/v rises from 0.55 s to 0.89 s, which is a dead time followed by firm braking (ArduCopter shapes its
velocity target with a jerk limit before the acceleration limit acts). The point-mass model reproduces it with
a response delay, a short lag and an acceleration limit, fitted over the sweep (grid search, largest relative
error): response_delay_s 0.35 s, velocity_tau_s 0.30 s, max_accel_h 1.8 m/s^2 give stop distances within
-5 % .. +6 % of the firmware's from 0.5 to 2.0 m/s (+12 % at 0.3 m/s, 2 cm), stop times within -9 % .. +13 %
and step times within -8 % .. +18 %. The README's comparison table has both columns. The earlier tuning
(lag 0.30 s, 0.8 m/s^2, no delay) matched only the 1 m/s stop: from 2 m/s it needed 2.5 m where the firmware
needs 1.8 m, and from 0.5 m/s 0.19 m where the firmware needs 0.31 m.
"""
from __future__ import annotations

import math

from sim_sitl.dynamics import VehicleParams, with_params

__all__ = ["ARDUCOPTER_SITL_PARAMS", "ARDUCOPTER_LAND_DISARM_S", "PX4_SIH_PARAMS", "PX4_SIH_LAND_DISARM_S",
           "airframe", "AIRFRAMES", "AUTOPILOT_AIRFRAMES", "with_response"]

#: Dynamics of the ArduCopter-like flavour (see the module docstring for where each number comes from).
ARDUCOPTER_SITL_PARAMS: VehicleParams = with_params(
    VehicleParams(),
    response_delay_s=0.35,  # with the lag and the limit: the firmware's stop sweep (module docstring)
    velocity_tau_s=0.30,
    max_accel_h=1.8,
    takeoff_speed=0.35,    # 1.8 m in about 5.2 s (firmware 5.26 s; ArduCopter spools up, then climbs softly)
    land_speed=0.5,        # ArduCopter's LAND_SPEED default, 50 cm/s
)
#: Seconds from touchdown to the disarm in LAND (ArduCopter's land detector, then disarm): 6.3 s in all
#: from 1.8 m with the 3.6 s descent at 0.5 m/s.
ARDUCOPTER_LAND_DISARM_S = 2.0

# PX4 v1.16 SITL with its SIH quadrotor (../shared/sitl/px4, airframe 10040 sihsim_quadx): not fitted, built
# from the firmware's own parameters, read from the running firmware with `param show` on 2026-12-24:
#   MPC_XY_VEL_P_ACC 1.8, MPC_XY_VEL_I_ACC 0.4, MPC_XY_VEL_D_ACC 0.2 (PX4's velocity PID, PositionControl:
#   acc = P e + I int(e) - D dv/dt), SIH_KDV 1.0 N/(m/s) and SIH_MASS 1.0 kg (SIH's linear drag, 1/s),
#   MPC_TILTMAX_AIR 45 deg, MPC_LAND_SPEED 0.7 m/s, COM_OF_LOSS_T 1 s (the flavour's offboard-loss timeout).
# Against drag the P term alone settles at P / (P + drag) = 0.64 of a step, then the integrator creeps on
# (slow pole 0.15 1/s): so PX4 SIH reaches 63 % late and a stop from speed creeps for seconds. What the
# model then gives, with `neo-flight sitl compare` on PX4 SIH for reference (three fresh boots at speedup 1,
# 2026-12-24: two by the helper of that day, one here):
#
#   figure                                  model           PX4 SIH (runs)
#   1 m/s step, time to 63 %, s             0.97            1.02 / 0.86 / 0.86 (sweep: 1.00 / 1.02 / 0.94)
#   speed after a 3 s step, of the target   0.79            0.83 - 0.87
#   stop from 1 m/s, to < 0.1 m/s, s        1.99            1.88 / 2.34 / 2.24
#   stop from 0.5 / 1.4 / 2 m/s, to < 0.1   0.91 / 3.6 / 5.9  1.16 / 4.52 / 5.04
#
# The take-off is the one row set from the measurement instead: PX4 climbs at MPC_TKO_SPEED 1.5 m/s, but its
# reported altitude reaches 1.8 m only 9.8 - 13.4 s after NAV_TAKEOFF on SIH (its altitude estimate crawls);
# the mission sees that altitude, so the flavour climbs at 0.16 m/s (1.8 m in 11.3 s).
PX4_SIH_PARAMS: VehicleParams = with_params(
    VehicleParams(),
    velocity_tau_s=1.0 / 1.8,   # 1 / MPC_XY_VEL_P_ACC
    velocity_i_gain=0.4,        # MPC_XY_VEL_I_ACC
    velocity_d_gain=0.2,        # MPC_XY_VEL_D_ACC
    drag_per_s=1.0,             # SIH_KDV / SIH_MASS
    max_tilt_rad=math.radians(45.0),  # MPC_TILTMAX_AIR
    max_accel_h=9.81,           # bounded by the tilt only (offboard velocity setpoints are not jerk-limited)
    takeoff_speed=0.16,         # the reported altitude's climb on SIH (comment above)
    land_speed=0.7,             # MPC_LAND_SPEED
)
#: Touchdown to disarm in AUTO.LAND: SIH's LAND to disarmed from 1.8 m is 3.5 s (2.6 s of it the descent).
PX4_SIH_LAND_DISARM_S = 0.9

#: The simulated vehicle's airframes by name (`neo-flight sitl mavlink --airframe`): (params, land-to-disarm s);
#: "generic" is the quicker default airframe of `MavlinkVehicle`.
AIRFRAMES: dict[str, tuple[VehicleParams, float] | None] = {
    "arducopter": (ARDUCOPTER_SITL_PARAMS, ARDUCOPTER_LAND_DISARM_S),
    "px4-sih": (PX4_SIH_PARAMS, PX4_SIH_LAND_DISARM_S),
    "generic": None,
}
#: The airframe measured for each flavour of the simulated vehicle (`MavlinkVehicle(autopilot=...)`).
AUTOPILOT_AIRFRAMES = {"ardupilot": "arducopter", "px4": "px4-sih"}


def airframe(name: str) -> dict:
    """`MavlinkVehicle` keyword arguments of the airframe `name` (AIRFRAMES; {} = the generic default);
    an autopilot flavour's name (AUTOPILOT_AIRFRAMES) gives the airframe measured for it."""
    name = AUTOPILOT_AIRFRAMES.get(name, name)
    try:
        entry = AIRFRAMES[name]
    except KeyError:
        raise ValueError(f"unknown airframe {name!r}; choose one of {sorted(AIRFRAMES)}") from None
    return {} if entry is None else {"params": entry[0], "land_disarm_s": entry[1]}


def with_response(params: VehicleParams, velocity_tau_s: float | None) -> VehicleParams:
    """The airframe a scenario flies: `params` as tuned, or, where the scenario names a response
    (`drone.velocity_tau_s`), a first-order lag of that time constant with no dead time and the airframe's
    acceleration limit (the named response replaces the tuned one, dead time included)."""
    if velocity_tau_s is None:
        return params
    return with_params(params, velocity_tau_s=float(velocity_tau_s), response_delay_s=0.0)
