"""The simulated MAVLink vehicle's response, tuned to the real ArduCopter firmware.

Measured with `neo-flight sitl compare` on ArduCopter SITL (../shared/sitl in the test material, ArduPilot
master 2025-07-21, `--model +`, copter.parm defaults) at speedup 1 on the project's 2-core machine, shared
with other jobs (measured autopilot speedup 0.98), 2026-12-15. Firmware figures (autopilot clock):
take-off to 1.8 m 5.40 s; 1 m/s body step to 63 % 0.80 s; stop from 1 m/s to < 0.1 m/s 1.20 s over
0.74 m; last setpoint to < 0.05 m/s 4.40 s; LAND to disarmed 6.30 s. The README's comparison table gives
the simulated vehicle's figures with these parameters beside them.

The point-mass model reproduces the firmware's accel-limited velocity loop with a short lag and a low
horizontal acceleration limit (the firmware's stop is close to constant deceleration, not exponential):
velocity_tau_s 0.30 s with max_accel_h 0.8 m/s^2 gives 0.79 s to 63 % and a 1.21 s stop over 0.65 m.
"""
from __future__ import annotations

from sim_sitl.dynamics import VehicleParams, with_params

__all__ = ["ARDUCOPTER_SITL_PARAMS", "ARDUCOPTER_LAND_DISARM_S"]

#: Dynamics of the ArduCopter-like flavour (see the module docstring for where each number comes from).
ARDUCOPTER_SITL_PARAMS: VehicleParams = with_params(
    VehicleParams(),
    velocity_tau_s=0.30,   # with max_accel_h: 0.79 s to 63 % (firmware 0.80 s)
    max_accel_h=0.8,       # stop 1 -> 0.1 m/s in 1.21 s over 0.65 m (firmware 1.20 s, 0.74 m)
    takeoff_speed=0.35,    # 1.8 m in about 5.2 s (firmware 5.40 s; ArduCopter spools up, then climbs softly)
    land_speed=0.5,        # ArduCopter's LAND_SPEED default, 50 cm/s
)
#: Seconds from touchdown to the disarm in LAND (ArduCopter's land detector, then disarm): 6.3 s in all
#: from 1.8 m with the 3.6 s descent at 0.5 m/s.
ARDUCOPTER_LAND_DISARM_S = 2.0
